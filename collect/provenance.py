"""What identifies the software that recorded a sample: the installed version and a
fingerprint of the sources (the manifests carry both; `info` shows a mix)."""
from __future__ import annotations

import hashlib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import nico_sim


def software_version() -> str:
    """The installed nico-emil-sim version."""
    try:
        return version("nico-emil-sim")
    except PackageNotFoundError:
        return "unknown"


_FINGERPRINT: list[str] = []


def code_fingerprint() -> str:
    """sha256 (16 hex) of the simulation's and collector's sources and the robot assets:
    samples recorded by different code carry different fingerprints (`info` shows a mix)."""
    if not _FINGERPRINT:
        h = hashlib.sha256()
        roots = [Path(nico_sim.__file__).parent, Path(__file__).parent, Path(nico_sim.__file__).parent.parent / "assets"]
        for root in roots:
            for p in sorted(root.rglob("*")):
                if p.is_file() and p.suffix in (".py", ".toml", ".urdf", ".json", ".txt") and "__pycache__" not in p.parts:
                    h.update(p.relative_to(root.parent).as_posix().encode())
                    h.update(p.read_bytes())
        _FINGERPRINT.append(h.hexdigest()[:16])
    return _FINGERPRINT[0]
