"""A sample's ``right_cam_boxes.csv``: the interacted object's ground-truth box in each
right-eye frame (BOX_COLUMNS; booleans 0/1), row k for frame k."""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from collect.errors import EmilFormatError
from collect.layout import BOXES_FILE

BOX_COLUMNS = ("frame", "x0", "y0", "x1", "y1", "visible_pixels", "occluded", "truncated", "out_of_view")


def boxes_csv(boxes) -> bytes:
    """The right-eye ground-truth boxes, one row per frame (BOX_COLUMNS; booleans 0/1)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(BOX_COLUMNS)
    for k, b in enumerate(boxes):
        w.writerow([k, b.x0, b.y0, b.x1, b.y1, b.visible_pixels, int(b.occluded), int(b.truncated),
                    int(b.out_of_view)])
    return buf.getvalue().encode("utf-8")


def read_boxes(sample_dir: Path | str) -> np.ndarray:
    """The ground-truth boxes of a sample folder's right_cam_boxes.csv: int64 [T, 8], the
    columns BOX_COLUMNS[1:] (x0, y0, x1, y1, visible_pixels, occluded, truncated, out_of_view),
    row k for right-eye frame k."""
    path = Path(sample_dir) / BOXES_FILE
    try:
        rows = list(csv.reader(io.StringIO(path.read_text("utf-8"))))
    except OSError as exc:
        raise EmilFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not rows or tuple(rows[0]) != BOX_COLUMNS:
        raise EmilFormatError(f"{path}: bad header {rows[0][:3] if rows else []}...: expected "
                                 f"{', '.join(BOX_COLUMNS)}")
    try:
        table = np.array([[int(v) for v in row] for row in rows[1:]], dtype=np.int64).reshape(-1, len(BOX_COLUMNS))
    except ValueError as exc:
        raise EmilFormatError(f"{path}: {exc}") from None
    if not np.array_equal(table[:, 0], np.arange(len(table))):
        raise EmilFormatError(f"{path}: frame column is not 0, 1, 2, ...")
    return table[:, 1:]
