"""Random sub-sampling into train / validation / test, grouped by ``sample_id``.

All rows sharing a ``sample_id`` (an original pair and its teacher variants) land in the
same part, so no variant of a test sample is ever trained on. The group counts are
``round(0.75 G)`` train and ``round(0.125 G)`` validation, the rest test (each at least 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.errors import ModelError


@dataclass(frozen=True)
class Split:
    """Row indices of the three parts and the seed that drew them."""

    seed: int
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray

    def to_dict(self) -> dict:
        return {"seed": self.seed, "train": self.train.tolist(), "val": self.val.tolist(),
                "test": self.test.tolist()}


def make_split(sample_ids: np.ndarray, seed: int,
               fractions: tuple[float, float, float] = (0.75, 0.125, 0.125)) -> Split:
    """Draw one split of the rows of a packed set with ``seed``."""
    groups, inverse = np.unique(np.asarray(sample_ids).astype(str), return_inverse=True)
    n = len(groups)
    if n < 3:
        raise ModelError(f"need at least 3 distinct samples to split, the corpus has {n}")
    n_train = max(1, int(round(fractions[0] * n)))
    n_val = max(1, int(round(fractions[1] * n)))
    n_train = min(n_train, n - n_val - 1)
    order = np.random.default_rng(seed).permutation(n)
    part = np.empty(n, dtype=np.int8)
    part[order[:n_train]] = 0
    part[order[n_train:n_train + n_val]] = 1
    part[order[n_train + n_val:]] = 2
    rows = part[inverse]
    return Split(seed=int(seed), train=np.flatnonzero(rows == 0), val=np.flatnonzero(rows == 1),
                 test=np.flatnonzero(rows == 2))
