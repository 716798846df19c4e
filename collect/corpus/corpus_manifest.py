"""The corpus's ``manifest.json``, written last by the finishing steps: settings, seed,
vocabulary, phoneme inventory, software version, the samples, and checksums (each sample's
manifest.json, which lists its files, and the corpus files; packed sets by content, since
their zip headers carry a write time). Deterministic: no wall-clock values."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from collect import atomic
from collect.language import PHONEME_INVENTORY
from collect.layout import (
    CORPUS_MANIFEST,
    DB_FILE,
    MANIFEST_FILE,
    PACKED_DIR,
    VISION_PCA_FILE,
    list_sample_dirs,
    packed_path,
)
from collect.provenance import software_version
from collect.sample.sample_manifest import read_manifest, sha256_file
from collect.vision.views import VisionSettings

MANIFEST_FORMAT = 1


def packed_content_sha256(path: Path) -> str:
    """sha256 over a packed set's array names, dtypes, shapes and bytes (sorted by name)."""
    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as z:
        for name in sorted(z.files):
            a = z[name]
            h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def corpus_checksums(corpus: Path) -> dict[str, str]:
    out = {}
    for d in list_sample_dirs(corpus):
        rel = d.relative_to(corpus).as_posix()
        out[f"{rel}/{MANIFEST_FILE}"] = sha256_file(d / MANIFEST_FILE)
    for name in (DB_FILE, VISION_PCA_FILE):
        if (corpus / name).is_file():
            out[name] = sha256_file(corpus / name)
    for teacher in (False, True):
        p = packed_path(corpus, teacher)
        if p.is_file():
            out[f"{PACKED_DIR}/{p.name}"] = "content:" + packed_content_sha256(p)
    return out


def write_corpus_manifest(corpus: Path | str, settings: dict, vocabulary: list[str],
                          vision: VisionSettings | None, missing: list[str] = ()) -> Path:
    """Write <corpus>/manifest.json (deterministic: no wall-clock values). `missing`: planned
    samples that failed in this run (the corpus is then incomplete; a rerun retries them)."""
    corpus = Path(corpus)
    samples = []
    for d in list_sample_dirs(corpus):
        m = read_manifest(d)
        samples.append({"id": f"{m['action']}/{m['sample_number']}", "object_name": m["object_name"],
                        "action": m["action"], "trial": m.get("trial"), "seed": m.get("seed"),
                        "label": m["label"], "n_frames": m.get("n_frames"),
                        "success": (m.get("outcome") or {}).get("success")})
    doc = {
        "format_version": MANIFEST_FORMAT, "kind": "nico-emil-sim corpus",
        "software_version": software_version(), "seed": settings["seed"], "settings": settings,
        "vision_weights": vision.weights if vision else None,
        "vision_view": vision.view if vision else None,
        "vision_precision": vision.precision if vision else None, "vocabulary": list(vocabulary),
        "phoneme_inventory": list(PHONEME_INVENTORY), "n_samples": len(samples),
        "missing_samples": list(missing), "samples": samples,
        "files": corpus_checksums(corpus),
    }
    return atomic.write_text(corpus / CORPUS_MANIFEST, json.dumps(doc, indent=1) + "\n")


def read_corpus_manifest(corpus: Path | str) -> dict | None:
    path = Path(corpus) / CORPUS_MANIFEST
    if not path.is_file():
        return None
    return json.loads(path.read_text("utf-8"))
