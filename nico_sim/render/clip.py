"""A camera's frames of one recording, rendered straight into one array.

``Clip(height, width)`` hands out the next frame's slot (``next_slot``, uint8 [H, W, 3]) for
the renderer to write into, and ``frames()`` is the clip so far, [N, H, W, 3], without the
copy that stacking per-frame images costs. The array is reserved for ``capacity`` frames
up front (at most ``RESERVE_BYTES``; memory the clip never writes is never touched) and
doubles if a clip runs longer.
"""
from __future__ import annotations

import numpy as np

CAPACITY = 1024  # frames reserved: 34 s at 30 fps, longer than any EMIL episode
RESERVE_BYTES = 256 << 20  # but no more than this up front (large images start smaller and grow)


class Clip:
    """Frames of one camera, in place."""

    def __init__(self, height: int, width: int, capacity: int = CAPACITY):
        frame_bytes = 3 * int(height) * int(width)
        n = max(1, min(int(capacity), RESERVE_BYTES // frame_bytes))
        self._buffer = np.empty((n, int(height), int(width), 3), np.uint8)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def next_slot(self) -> np.ndarray:
        """The next frame's slot (C-contiguous uint8 [H, W, 3]); it counts as recorded."""
        if self._n == len(self._buffer):
            grown = np.empty((2 * len(self._buffer), *self._buffer.shape[1:]), np.uint8)
            grown[:self._n] = self._buffer
            self._buffer = grown
        self._n += 1
        return self._buffer[self._n - 1]

    def frames(self) -> np.ndarray:
        """The frames so far, [N, H, W, 3] (a view of the clip's array)."""
        return self._buffer[:self._n]
