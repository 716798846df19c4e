"""A packed set as tensors, and the ensemble batches cut from it.

An ensemble batch gives every member its own rows: an index array [E, B] with a row weight
[E, B] (0 for the filler rows that pad a short batch). The time axis is cut to the longest
sequence in the batch: steps after every sequence's end cannot change any result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from collect.packed import PackedSet


@dataclass
class Batch:
    streams: dict[str, torch.Tensor]  # [E, B, T_batch, dim]
    lengths: torch.Tensor             # [E, B]
    targets: torch.Tensor             # [E, B, S] symbol indices, -1 padded
    weights: torch.Tensor             # [E, B] 1 for real rows, 0 for filler


class TensorCorpus:
    """The streams of ``modalities``, lengths and target sequences of a packed set as tensors."""

    def __init__(self, packed: PackedSet, modalities: tuple[str, ...], targets: np.ndarray):
        packed.require(modalities)
        self.modalities = tuple(modalities)
        self.streams = {m: torch.from_numpy(np.ascontiguousarray(packed.stream(m), dtype=np.float32))
                        for m in self.modalities}
        self.lengths = torch.from_numpy(packed.lengths.astype(np.int64))
        self.targets = torch.from_numpy(targets.astype(np.int64))
        self.n_rows = int(self.lengths.shape[0])

    def batch(self, index: np.ndarray, weights: np.ndarray) -> Batch:
        """Rows ``index`` [E, B] (weights [E, B]) as one ensemble batch."""
        idx = torch.from_numpy(np.asarray(index, dtype=np.int64))
        lengths = self.lengths[idx]
        steps = int(lengths.max())
        streams = {m: s[idx, :steps] for m, s in self.streams.items()}
        return Batch(streams, lengths, self.targets[idx],
                     torch.from_numpy(np.asarray(weights, dtype=np.float32)))


def pad_rows(row_sets: list[np.ndarray], width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stack per-member row lists into [E, width] index and weight arrays (filler weight 0)."""
    width = max(len(r) for r in row_sets) if width is None else width
    index = np.zeros((len(row_sets), width), dtype=np.int64)
    weights = np.zeros((len(row_sets), width), dtype=np.float32)
    for e, rows in enumerate(row_sets):
        n = len(rows)
        if n:
            index[e, :n] = rows
            index[e, n:] = rows[0]
            weights[e, :n] = 1.0
    return index, weights


def epoch_batches(train_rows: list[np.ndarray], seeds: list[int], epoch: int,
                  batch_size: int) -> list[list[np.ndarray | None]]:
    """Per step, each member's batch rows (None when the member has no batch left).

    Member ``e`` shuffles its training rows with ``default_rng([seeds[e], epoch])``, so the
    order depends only on its seed and the epoch (an interrupted run resumes identically).
    """
    per_member = []
    for rows, seed in zip(train_rows, seeds):
        order = np.random.default_rng([int(seed), int(epoch)]).permutation(rows)
        per_member.append([order[i:i + batch_size] for i in range(0, len(order), batch_size)])
    steps = max(len(b) for b in per_member)
    return [[b[j] if j < len(b) else None for b in per_member] for j in range(steps)]
