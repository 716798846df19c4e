"""Corpus-level steps, run after the samples and redone from scratch on every run (each
is idempotent, so a run killed during them is simply finished by the next one):

1. the sample database is rebuilt from the complete sample folders, in sample order
   (so it lists exactly the complete samples and its bytes do not depend on the order in
   which workers finished);
2. vision: the fc6 features of every sample (cached by the workers, or computed here from
   the sample folder the same way, in parallel worker processes) feed one PCA to 19 dims
   over the whole corpus; ``vi`` is written into each features.npz and each sample
   manifest refreshed; ``vision_pca.npz``;
3. the packed training sets (``packing``);
4. ``manifest.json`` at the corpus root: settings, seed, vocabulary, phoneme inventory,
   software version, the samples, and checksums (each sample's manifest.json, which lists
   its files, and the corpus files; packed sets by content, since their zip headers carry
   a write time).
"""
from __future__ import annotations

import hashlib
import json
import os
import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Callable

import numpy as np

from collect import emil_files as ef
from collect.corpus import CORPUS_MANIFEST
from collect.language import PHONEME_INVENTORY
from collect.sample_writer import cache_fc6, fc6_cache_path, software_version
from collect.vision_views import VisionSettings

MANIFEST_FORMAT = 1


def rebuild_db(corpus: Path | str) -> int:
    """Rewrite multimodal_experiment.db from the complete sample folders; returns the rows."""
    corpus = Path(corpus)
    rows = []
    for d in ef.list_sample_dirs(corpus):
        m = ef.read_manifest(d)
        rows.append(ef.SampleRow(int(m["sample_number"]), m["object_name"], m["action"], m["timecode"]))
    rows.sort(key=lambda r: (r.sample_number, r.action))
    tmp = corpus / f"{ef.TMP_PREFIX}{os.getpid()}-{ef.DB_FILE}"
    tmp.unlink(missing_ok=True)
    with closing(sqlite3.connect(tmp)) as conn, conn:
        conn.execute(
            "CREATE TABLE sample (sample_number INTEGER NOT NULL, object_name TEXT NOT NULL, "
            "action TEXT NOT NULL, timecode TEXT NOT NULL, UNIQUE (action, sample_number))")
        conn.executemany("INSERT INTO sample VALUES (?, ?, ?, ?)",
                         [(r.sample_number, r.object_name, r.action, r.timecode) for r in rows])
    os.replace(tmp, ef.db_path(corpus))
    return len(rows)


def write_vi(sample_dir: Path, vi: np.ndarray) -> None:
    """Add (or replace) `vi` in a sample's features.npz and refresh its manifest."""
    if not (sample_dir / ef.FEATURES_FILE).is_file():
        raise ef.EmilFormatError(f"{sample_dir}: no {ef.FEATURES_FILE} to add 'vi' to")
    arrays = ef.read_features(sample_dir)
    t = arrays["sm"].shape[0] if "sm" in arrays else None
    if t is not None and vi.shape[0] != t:
        raise ef.EmilFormatError(f"{sample_dir}: video has {vi.shape[0]} frames but the streams "
                                 f"have {t} rows")
    arrays["vi"] = vi
    ef.write_features(sample_dir, arrays)
    ef.refresh_manifest(sample_dir)


_FC6_WORKER: dict = {}


def _fc6_worker_init(load: Callable) -> None:
    _FC6_WORKER["model"] = load()


def _fc6_job(corpus: str, folder: str, vision: VisionSettings) -> str:
    d = Path(folder)
    return str(cache_fc6(corpus, d.parent.name, int(d.name), d, _FC6_WORKER["model"], vision))


def compute_missing_fc6(corpus: Path, dirs: list[Path], vision: VisionSettings, model_loader: Callable,
                        workers: int = 1, progress: Callable[[str], None] | None = None) -> None:
    """Cache the fc6 features of the samples that lack them, in ``workers`` spawned processes
    (each loads its model with ``model_loader``, a picklable callable)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    missing = [d for d in dirs if not fc6_cache_path(corpus, vision, d.parent.name, int(d.name)).is_file()]
    if not missing:
        return
    if progress:
        progress(f"vision: fc6 of {len(missing)} sample(s) not cached ({vision.key}, {workers} worker(s))")
    if workers <= 1 or len(missing) == 1:
        _fc6_worker_init(model_loader)
        for d in missing:
            _fc6_job(str(corpus), str(d), vision)
        return
    with ProcessPoolExecutor(min(workers, len(missing)), mp_context=get_context("spawn"),
                             initializer=_fc6_worker_init, initargs=(model_loader,)) as pool:
        for _ in pool.map(_fc6_job, [str(corpus)] * len(missing), [str(d) for d in missing],
                          [vision] * len(missing)):
            pass


def vision_step(corpus: Path | str, model_loader: Callable, vision: VisionSettings, workers: int = 1,
                progress: Callable[[str], None] | None = None) -> None:
    """PCA of the corpus's fc6 features and `vi` in every sample (see the module docstring)."""
    from collect.vision_features import FC6_DIM, VI_DIM, PCAAccumulator, save_pca, VISION_PCA_FILE

    corpus = Path(corpus)
    dirs = ef.list_sample_dirs(corpus)
    compute_missing_fc6(corpus, dirs, vision, model_loader, workers, progress)
    acc = PCAAccumulator(FC6_DIM)
    paths = []
    for d in dirs:
        path = fc6_cache_path(corpus, vision, d.parent.name, int(d.name))
        acc.update(np.load(path))
        paths.append(path)
    pca = acc.fit(min(VI_DIM, acc.n))
    for d, path in zip(dirs, paths):
        vi = pca.transform(np.load(path))
        arrays = ef.read_features(d)
        if "vi" in arrays and np.array_equal(arrays["vi"], vi.astype(np.float32)):
            continue
        write_vi(d, vi)
    save_pca(corpus / VISION_PCA_FILE, pca, vision.weights, vision.size)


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
    for d in ef.list_sample_dirs(corpus):
        rel = d.relative_to(corpus).as_posix()
        out[f"{rel}/{ef.MANIFEST_FILE}"] = ef.sha256_file(d / ef.MANIFEST_FILE)
    for name in (ef.DB_FILE, "vision_pca.npz"):
        if (corpus / name).is_file():
            out[name] = ef.sha256_file(corpus / name)
    for p in sorted((corpus / "packed").glob("*.npz")):
        out[f"packed/{p.name}"] = "content:" + packed_content_sha256(p)
    return out


def write_corpus_manifest(corpus: Path | str, settings: dict, vocabulary: list[str],
                          vision: VisionSettings | None, missing: list[str] = ()) -> Path:
    """Write <corpus>/manifest.json (deterministic: no wall-clock values). `missing`: planned
    samples that failed in this run (the corpus is then incomplete; a rerun retries them)."""
    corpus = Path(corpus)
    samples = []
    for d in ef.list_sample_dirs(corpus):
        m = ef.read_manifest(d)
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
    path = corpus / CORPUS_MANIFEST
    tmp = corpus / f"{ef.TMP_PREFIX}{os.getpid()}-{CORPUS_MANIFEST}"
    tmp.write_text(json.dumps(doc, indent=1) + "\n", "utf-8")
    os.replace(tmp, path)
    return path


def read_corpus_manifest(corpus: Path | str) -> dict | None:
    path = Path(corpus) / CORPUS_MANIFEST
    if not path.is_file():
        return None
    return json.loads(path.read_text("utf-8"))
