"""Per-step control values turned into per-sample envelopes, and the spans where a source sounds."""

from __future__ import annotations

import numpy as np

__all__ = ["step_ramp", "active_runs"]


def step_ramp(values: np.ndarray, start: int, stop: int, spp: int) -> np.ndarray:
    """Per-sample linear ramps of per-step ``values`` over steps ``[start, stop)``.

    Step ``k`` covers ``spp`` samples and ramps from ``values[k - 1]`` (``values[0]`` before the
    first step) to ``values[k]``, reached at its last sample.
    Returns float32 ``(stop - start, spp)``.
    """
    values = np.asarray(values, dtype=np.float32)
    ends = values[start:stop]
    prev = values[start - 1] if start > 0 else values[start]
    starts = np.empty_like(ends)
    starts[0] = prev
    starts[1:] = ends[:-1]
    frac = np.arange(1, spp + 1, dtype=np.float32) / np.float32(spp)
    return starts[:, None] + (ends - starts)[:, None] * frac[None, :]


def active_runs(nonzero: np.ndarray, merge_gap: int = 24) -> list[tuple[int, int]]:
    """Spans ``[start, stop)`` of steps over which a source whose per-step level is nonzero at
    ``nonzero`` (bool, per step) sounds, including the step that ramps it back to zero. Runs
    closer than ``merge_gap`` steps are merged (fewer, longer array operations)."""
    nonzero = np.asarray(nonzero, dtype=bool)
    sounding = nonzero.copy()
    sounding[1:] |= nonzero[:-1]
    if not sounding.any():
        return []
    edges = np.diff(np.concatenate(([False], sounding, [False])).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    runs: list[tuple[int, int]] = []
    for a, b in zip(starts.tolist(), stops.tolist()):
        if runs and a - runs[-1][1] < merge_gap:
            runs[-1] = (runs[-1][0], b)
        else:
            runs.append((a, b))
    return runs
