"""The statistics of a LeRobot v3.0 export (``meta/stats.json`` and the episodes' ``stats/...``
columns), in LeRobot's shapes: per dimension ``min, max, mean, std, count`` and the quantiles
``q01, q10, q50, q90, q99``.

Unlike LeRobot, which estimates quantiles from 5000-bin histograms and aggregates episode stats
into the dataset's (quantiles as the min or max of the episodes'), every value here is exact:
numeric columns through numpy (``np.quantile``, linear interpolation, population std) over all
rows; pixels and audio samples, which are integers, through exact per-channel value counts,
which give the same numbers as numpy over the same samples. Videos are sampled as LeRobot
samples images (`sample_indices`: about ``n ** 0.75`` evenly spaced frames per episode, at
least 100), audio is counted whole.
"""
from __future__ import annotations

import numpy as np

QUANTILES: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS: tuple[str, ...] = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS: tuple[str, ...] = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)


def sample_indices(n: int, min_samples: int = 100, max_samples: int = 10_000, power: float = 0.75) -> np.ndarray:
    """LeRobot's frames sampled for image stats: about n ** 0.75 evenly spaced indices of 0..n-1
    (all of them below 100 frames)."""
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    k = max(min(min_samples, n), min(int(n ** power), max_samples))
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.int64))


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Exact per-dimension stats of [n] or [n, d] values (float64; a scalar column gives shape [1])."""
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(len(x), -1)
    if len(x) == 0:
        raise ValueError("no values to compute stats of")
    out = {"min": x.min(axis=0), "max": x.max(axis=0), "mean": x.mean(axis=0), "std": x.std(axis=0),
           "count": np.array([len(x)], dtype=np.int64)}
    for key, q in zip(QUANTILE_KEYS, np.quantile(x, QUANTILES, axis=0)):
        out[key] = q
    return out


class CountStats:
    """Exact stats of integer samples per channel from their value counts (values lo..hi, reported
    divided by `scale`): pixels 0..255 / 255, 16-bit audio -32768..32767 / 32768. `count` is the
    number of items (frames for video, samples for audio) given to `add`."""

    def __init__(self, channels: int, lo: int, hi: int, scale: float):
        self.lo, self.scale = lo, float(scale)
        self.counts = np.zeros((channels, hi - lo + 1), dtype=np.int64)
        self.items = 0

    def add(self, values: np.ndarray, items: int) -> None:
        """Count `values` [..., channels] (integers in lo..hi) as `items` more items."""
        v = np.asarray(values).reshape(-1, self.counts.shape[0]).astype(np.int64) - self.lo
        width = self.counts.shape[1]
        for c in range(self.counts.shape[0]):
            self.counts[c] += np.bincount(v[:, c], minlength=width)[:width]
        self.items += int(items)

    def merge(self, other: "CountStats") -> None:
        self.counts += other.counts
        self.items += other.items

    def stats(self) -> dict[str, np.ndarray]:
        """Per channel [channels] (count: [1]); numpy's linear quantiles of the counted values."""
        values = (np.arange(self.counts.shape[1]) + self.lo) / self.scale
        n = self.counts.sum(axis=1)
        if self.items == 0 or (n == 0).any():
            raise ValueError("no values to compute stats of")
        cum = np.cumsum(self.counts, axis=1)
        mean = (self.counts * values).sum(axis=1) / n
        var = (self.counts * (values[None, :] - mean[:, None]) ** 2).sum(axis=1) / n

        def ranked(rank: np.ndarray) -> np.ndarray:  # the value at 0-based rank, per channel
            return np.array([values[np.searchsorted(cum[c], rank[c], side="right")] for c in range(len(n))])

        out = {"min": ranked(np.zeros(len(n))), "max": ranked(n - 1.0), "mean": mean, "std": np.sqrt(var),
               "count": np.array([self.items], dtype=np.int64)}
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            h = (n - 1) * q
            below = np.floor(h)
            lo_v, hi_v = ranked(below), ranked(np.minimum(below + 1, n - 1))
            out[key] = lo_v + (h - below) * (hi_v - lo_v)
        return out


def image_stats(counts: CountStats) -> dict[str, np.ndarray]:
    """A video feature's stats as LeRobot keeps them: per channel in [0, 1], shape [3, 1, 1]."""
    return {k: v if k == "count" else v.reshape(-1, 1, 1) for k, v in counts.stats().items()}


def to_json(stats: dict[str, np.ndarray]) -> dict[str, list]:
    """Stats as JSON lists (nested for [3, 1, 1])."""
    return {k: np.asarray(v).tolist() for k, v in stats.items()}
