"""A camera clip: frames written in place, in order, past its reserved length too."""
from __future__ import annotations

import numpy as np

from nico_sim.render.clip import Clip


def test_frames_come_back_in_order_and_the_clip_grows_past_its_capacity():
    clip = Clip(4, 6, capacity=2)
    for i in range(5):
        slot = clip.next_slot()
        assert slot.shape == (4, 6, 3) and slot.flags.c_contiguous
        slot[:] = i
    frames = clip.frames()
    assert len(clip) == 5 and frames.shape == (5, 4, 6, 3) and frames.dtype == np.uint8
    assert frames[:, 0, 0, 0].tolist() == [0, 1, 2, 3, 4]


def test_large_images_reserve_less_up_front():
    assert len(Clip(2048, 2048)._buffer) < 1024 <= len(Clip(144, 192)._buffer)
