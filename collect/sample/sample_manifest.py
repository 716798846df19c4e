"""A sample's ``manifest.json``: its metadata (as meta.json holds it) plus ``format_version``
and the sha256 of every other file of the folder, written last."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Mapping

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import MANIFEST_FILE

MANIFEST_VERSION = 1


def sha256_file(path: Path | str, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def file_checksums(sample_dir: Path | str) -> dict[str, str]:
    """sha256 of every file in a sample folder (relative posix paths, sorted), except the
    manifest itself and hidden temporary files."""
    sample_dir = Path(sample_dir)
    out = {}
    for path in sorted(p for p in sample_dir.rglob("*") if p.is_file()):
        rel = path.relative_to(sample_dir).as_posix()
        if rel == MANIFEST_FILE or any(part.startswith(".") for part in Path(rel).parts):
            continue
        out[rel] = sha256_file(path)
    return out


def write_manifest(sample_dir: Path | str, metadata: Mapping) -> Path:
    """Write manifest.json: format_version, the metadata, and `files` (file_checksums).
    Call it last, after every other file of the sample is written."""
    sample_dir = Path(sample_dir)
    meta = {k: v for k, v in dict(metadata).items() if k not in ("files", "format_version")}
    doc = {"format_version": MANIFEST_VERSION, **meta, "files": file_checksums(sample_dir)}
    return atomic.write_text(sample_dir / MANIFEST_FILE, json.dumps(doc, indent=1, sort_keys=False) + "\n")


def read_manifest(sample_dir: Path | str) -> dict:
    path = Path(sample_dir) / MANIFEST_FILE
    try:
        doc = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise EmilFormatError(f"cannot read {path}: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("files"), dict):
        raise EmilFormatError(f"{path}: expected an object with a 'files' mapping")
    return doc


def refresh_manifest(sample_dir: Path | str) -> Path:
    """Recompute the checksums of a sample whose files changed (e.g. `vi` added)."""
    return write_manifest(sample_dir, read_manifest(sample_dir))
