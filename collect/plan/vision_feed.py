"""The corpus PCA's covariance, accumulated while the samples record.

The vision step (``vision_step``) adds every sample's fc6 block to one ``PCAAccumulator``
in sample-folder order (action, then number) after the recording: ~0.2 s of float64
``dsyrk`` per sample, most of the finishing steps of a default corpus, while the workers'
cores idle. ``FC6Feed`` does the same additions in the run's own process as the samples
complete: the runner submits the jobs in folder order and offers each finished sample; the
feed adds the longest run of consecutive folders whose fc6 is cached, in folder order, so
its accumulator is the one the vision step would build over those folders, bit for bit
(same blocks, same order, same process and BLAS thread count). The vision step then
starts from it (``fed_prefix``) and adds only what the feed did not (samples that failed,
lacked a cached fc6, or came after them).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from collect.layout import fc6_cache_path
from collect.vision.vgg_features import FC6_DIM, PCAAccumulator


def folder_key(action: str, sample_number: int) -> tuple[str, int]:
    """The order of ``layout.list_sample_dirs``: action name, then sample number."""
    return (str(action), int(sample_number))


class FC6Feed:
    """Adds the fc6 blocks of the samples ``order`` names (folder keys, in folder order) to
    a PCAAccumulator as they become available (see the module docstring)."""

    def __init__(self, corpus: Path | str, vision, order: Iterable[tuple[str, int]],
                 ready: Iterable[tuple[str, int]] = ()):
        self.corpus = Path(corpus)
        self.vision = vision
        self.order = sorted(folder_key(*k) for k in order)
        self.accumulator = PCAAccumulator(FC6_DIM)
        self.fed: list[tuple[str, int]] = []
        self._ready: set[tuple[str, int]] = {folder_key(*k) for k in ready}  # added at the next offer
        self.stopped = False  # a ready sample had no cached fc6: nothing after it is added
        self.broken = False  # an addition failed midway: the accumulator is not to be used

    def offer(self, action: str, sample_number: int) -> int:
        """Mark a complete sample folder as ready and add what has become consecutive;
        returns the number of blocks added now (never raises: a failure leaves the work to
        the vision step)."""
        self._ready.add(folder_key(action, sample_number))
        added = 0
        while not (self.stopped or self.broken) and len(self.fed) < len(self.order) \
                and self.order[len(self.fed)] in self._ready:
            key = self.order[len(self.fed)]
            path = fc6_cache_path(self.corpus, self.vision, *key)
            try:
                block = np.load(path) if path.is_file() else None
            except (OSError, ValueError):
                block = None
            if block is None:
                self.stopped = True
                break
            try:
                self.accumulator.update(block)
            except Exception:  # noqa: BLE001 (the vision step redoes it and reports)
                self.broken = True
                break
            self.fed.append(key)
            added += 1
        return added

    def fed_prefix(self, dirs: list[Path], vision) -> int:
        """How many of the leading sample folders ``dirs`` (in folder order) the accumulator
        holds, in that order and for ``vision``; 0 when it holds anything else."""
        if self.broken or vision != self.vision or len(self.fed) > len(dirs):
            return 0
        if [folder_key(d.parent.name, int(d.name)) for d in dirs[:len(self.fed)]] != self.fed:
            return 0
        return len(self.fed)
