"""Atomic file writes and state-dict checkpoints (always read back with ``weights_only=True``)."""
from __future__ import annotations

from pathlib import Path

import torch

from collect.atomic import atomic_file
from model.errors import ModelError


def _atomic(path: Path, write) -> Path:
    """Write through ``write(handle)`` under the corpus's one temp-name scheme (collect.atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp, open(tmp, "wb") as handle:
        write(handle)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temp file and a rename (never half-written)."""
    return _atomic(Path(path), lambda handle: handle.write(text.encode()))


def save_state(path: str | Path, state: dict) -> Path:
    """``torch.save`` a dict of tensors and plain values atomically."""
    return _atomic(Path(path), lambda handle: torch.save(state, handle))


def load_state(path: str | Path) -> dict:
    """Load a checkpoint written by :func:`save_state`, refusing anything but plain data."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise ModelError(f"cannot read checkpoint {path}: {type(exc).__name__}") from None
