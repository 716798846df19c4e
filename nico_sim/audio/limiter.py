"""Output stage: a memoryless soft limiter that keeps every sample strictly inside (-1, 1).

Below ``LIMIT_THRESHOLD`` (-2 dBFS) samples pass unchanged; above it the excess is compressed
smoothly (slope 1 at the threshold) by ``y = T + (1 - T) * tanh((|x| - T) / (1 - T))``, which
approaches but never reaches full scale. Non-finite samples (possible only from absurd input
that overflows) become 0 (NaN) or +-1 (infinity). Source levels are calibrated with headroom so that
ordinary episodes (motors, drops, scrapes) peak well below the threshold; only violent input
(many large simultaneous impacts) is ever shaped.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LIMIT_THRESHOLD", "soft_limit"]

LIMIT_THRESHOLD = float(10.0 ** (-2.0 / 20.0))


def soft_limit(x: np.ndarray, threshold: float = LIMIT_THRESHOLD) -> np.ndarray:
    """Soft-limited float32 copy of ``x``; ``threshold`` in (0, 1)."""
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold={threshold!r}; must be in (0, 1)")
    y = np.array(x, dtype=np.float32, order="C")
    if not np.isfinite(y).all():  # only absurd input overflows; keep the output in range
        y = np.nan_to_num(y, nan=0.0, posinf=1.0, neginf=-1.0)
    mag = np.abs(y)
    over = mag > threshold
    if np.any(over):
        knee = 1.0 - threshold
        shaped = threshold + knee * np.tanh((mag[over] - threshold) / knee)
        y[over] = np.sign(y[over]) * shaped.astype(np.float32)
    return y
