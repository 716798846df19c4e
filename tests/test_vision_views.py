"""What VGG16 sees: the object-following crop and the views of a sample folder."""
from __future__ import annotations

import numpy as np
import pytest

from collect.vision import views as vv


def test_object_square_is_centred_on_the_box_with_margin_and_minimum():
    boxes = np.array([[40, 30, 60, 40], [10, 10, 12, 12]])
    squares = vv.object_squares(boxes, np.array([True, True]), width=192, height=144)
    x, y, side = squares[0]
    assert side == int(np.ceil(vv.OBJECT_MARGIN * 20))
    assert abs((x + side / 2) - 50) <= 1 and abs((y + side / 2) - 35) <= 1
    assert squares[1][2] == vv.OBJECT_MIN_SIDE  # a tiny box still gives a usable crop


def test_object_square_stays_inside_the_frame_and_fills_gaps_from_the_nearest_frame():
    boxes = np.array([[0, 0, 10, 10], [-1, -1, -1, -1], [-1, -1, -1, -1], [-1, -1, -1, -1],
                      [180, 130, 192, 144]])
    visible = np.array([True, False, False, False, True])
    squares = vv.object_squares(boxes, visible, width=192, height=144)
    for x, y, side in squares:
        assert 0 <= x and x + side <= 192 and 0 <= y and y + side <= 144
    assert np.array_equal(squares[1], squares[0])  # nearest visible frame: 0
    assert np.array_equal(squares[3], squares[4])  # nearest visible frame: 4
    never = vv.object_squares(boxes, np.zeros(5, bool), width=192, height=144)
    assert (never[:, 2] == 144).all()


def test_views_of_a_sample_folder(tmp_path):
    from collect import layout
    from collect.sample import video_file

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (5, 48, 64, 3), dtype=np.uint8)
    frames[:, 10:20, 30:40] = [255, 0, 0]  # a red object
    video_file.write_video(tmp_path / layout.video_name("right", "full"), frames)
    video_file.write_video(tmp_path / layout.video_name("right", "table"), frames[:, 8:40, 8:56])
    rows = "\n".join(f"{k},30,10,40,20,100,0,0,0" for k in range(5))
    (tmp_path / vv.BOXES_FILE).write_text("frame,x0,y0,x1,y1,visible_pixels,occluded,truncated,out_of_view\n"
                                          + rows + "\n")
    for view in vv.VIEWS:
        batches = list(vv.view_batches(tmp_path, view, 32, batch_size=2))
        assert [len(b) for b in batches] == [2, 2, 1]
        assert batches[0].shape[1:] == (32, 32, 3) and batches[0].dtype == np.uint8
    crop = np.concatenate(list(vv.view_batches(tmp_path, "object", 32)))
    centre = crop[:, 12:20, 12:20].reshape(-1, 3).mean(0)
    assert centre[0] > 200 and centre[1] < 60  # the object fills the crop's centre
    with pytest.raises(ValueError, match="vision view 'side'"):
        next(vv.view_batches(tmp_path, "side", 32))
