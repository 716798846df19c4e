"""Input standardisation: every input dimension of every modality shifted and scaled by its
training split's mean and standard deviation, inside the model.

The MFCCs reach the trainer on their own scale (about -520 to +190), the sensorimotor
stream in [0, 1] and the visual features in about +-0.5; the encoders' IO units are tanh
units that hear their input directly (no input weights), so unscaled MFCCs saturate them.
The statistics of ensemble member ``e`` come from member ``e``'s training rows only, over
their real steps (padding after a sequence's end is not counted); no validation or test
row is used. They live in the model as buffers, so they are saved with every checkpoint
and every split's ``model.pt``. A dimension that does not vary in the training rows
(standard deviation below ``MIN_STD``) is only centred.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

INPUT_NORMS: tuple[str, ...] = ("standard", "none")
MIN_STD = 1e-6


def stream_statistics(stream: np.ndarray, lengths: np.ndarray,
                      rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation [d] of ``stream`` [N, T, d] over the real steps of ``rows``
    (float64 accumulation; a constant dimension gets standard deviation 1)."""
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        raise ValueError("input statistics need at least one training row")
    total = np.zeros(stream.shape[-1])
    square = np.zeros(stream.shape[-1])
    count = 0
    for r in rows:
        real = stream[r, :int(lengths[r])].astype(np.float64)
        total += real.sum(0)
        square += (real * real).sum(0)
        count += real.shape[0]
    mean = total / count
    std = np.sqrt(np.maximum(square / count - mean * mean, 0.0))
    std[std < MIN_STD] = 1.0
    return mean, std


def member_statistics(streams: dict[str, np.ndarray], lengths: np.ndarray,
                      row_sets: Sequence[np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per modality, the mean and standard deviation [E, d] of each member's training rows."""
    out = {}
    for m, stream in streams.items():
        pairs = [stream_statistics(stream, lengths, rows) for rows in row_sets]
        out[m] = (np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]))
    return out
