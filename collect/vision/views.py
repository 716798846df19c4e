"""What VGG16 sees of a sample, and the settings of the visual features.

Views of the right eye (``VIEWS``), each read back from the sample folder as written:

- ``full``: the whole eye frame (``right_cam_vision_full.mp4``), as the paper did;
- ``table``: EMIL's table crop of the same eye (``right_cam_vision_table.mp4``);
- ``object``: a square around the object that follows it from frame to frame: centred on
  the ground-truth box of ``right_cam_boxes.csv`` (the visible part of the object), side
  ``OBJECT_MARGIN`` times the box's larger side and at least ``OBJECT_MIN_SIDE`` pixels,
  shifted to stay inside the frame; a frame where no pixel of the object is visible reuses
  the nearest frame's box. The box comes from the simulator's segmentation mask: a real
  robot would need an object detector or tracker for this view.

Crops are resized to the VGG input size (cv2 INTER_AREA when shrinking, INTER_LINEAR when
enlarging) before ImageNet normalisation. ``VisionSettings`` holds what the visual features
depend on (weights, view, input size, precision); its ``key`` names the fc6 cache folder, so
features computed with other settings never mix.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from collect import layout
from collect.errors import EmilFormatError
from collect.layout import BOXES_FILE
from collect.sample import video_file
from collect.sample.boxes_file import read_boxes
from collect.vision.vgg_features import FC6_DIM, fc6_features

VIEWS: tuple[str, ...] = ("full", "table", "object")
OBJECT_MARGIN = 1.6
OBJECT_MIN_SIDE = 24


@dataclass(frozen=True)
class VisionSettings:
    """The visual features' settings: weights description (as ``load_fc6_model`` gives it),
    view, VGG input size in pixels and precision ('fp32' or 'bf16')."""

    weights: str
    view: str
    size: int
    precision: str

    @property
    def key(self) -> str:
        """A short name for caches: view, size, precision and a hash of the weights."""
        digest = hashlib.sha256(self.weights.encode()).hexdigest()[:8]
        return f"{self.view}-{self.size}px-{self.precision}-{digest}"

    def as_dict(self) -> dict:
        return {"weights": self.weights, "view": self.view, "size": self.size,
                "precision": self.precision}


def visible_boxes(sample_dir: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """The right-eye boxes [N, 4] (x0, y0, x1, y1, half-open) and whether each is visible [N]."""
    table = read_boxes(sample_dir)
    boxes = table[:, :4]
    visible = (table[:, 7] == 0) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    return boxes, visible


def object_squares(boxes: np.ndarray, visible: np.ndarray, width: int,
                   height: int) -> np.ndarray:
    """Per frame, the square crop (x0, y0, side) that follows the object (see the module
    docstring); the whole-height centre square when the object is never visible."""
    n = len(boxes)
    side_max = min(width, height)
    if not visible.any():
        side = side_max
        return np.tile([(width - side) // 2, (height - side) // 2, side], (n, 1))
    seen = np.flatnonzero(visible)
    nearest = seen[np.clip(np.searchsorted(seen, np.arange(n)), 0, len(seen) - 1)]
    before = seen[np.clip(np.searchsorted(seen, np.arange(n), side="right") - 1, 0, len(seen) - 1)]
    pick = np.where(np.abs(before - np.arange(n)) <= np.abs(nearest - np.arange(n)), before, nearest)
    b = boxes[pick].astype(np.float64)
    cx, cy = (b[:, 0] + b[:, 2]) / 2.0, (b[:, 1] + b[:, 3]) / 2.0
    side = np.clip(np.ceil(OBJECT_MARGIN * np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])),
                   OBJECT_MIN_SIDE, side_max).astype(np.int64)
    x0 = np.clip(np.round(cx - side / 2.0).astype(np.int64), 0, width - side)
    y0 = np.clip(np.round(cy - side / 2.0).astype(np.int64), 0, height - side)
    return np.stack([x0, y0, side], axis=1)


def _resized(frames: np.ndarray, size: int) -> np.ndarray:
    out = np.empty((len(frames), size, size, 3), np.uint8)
    for k, f in enumerate(frames):
        interp = cv2.INTER_AREA if min(f.shape[:2]) >= size else cv2.INTER_LINEAR
        out[k] = cv2.resize(f, (size, size), interpolation=interp)
    return out


def view_batches(sample_dir: Path | str, view: str, size: int,
                 batch_size: int = 32) -> Iterator[np.ndarray]:
    """The right eye's frames as VGG sees them in ``view``: RGB uint8 [<=batch, size, size, 3]."""
    if view not in VIEWS:
        raise ValueError(f"vision view {view!r}: allowed are {', '.join(VIEWS)}")
    sample_dir = Path(sample_dir)
    video = sample_dir / layout.video_name("right", "table" if view == "table" else "full")
    if view != "object":
        for batch in video_file.iter_video_batches(video, batch_size):
            yield _resized(batch, size)
        return
    boxes, visible = visible_boxes(sample_dir)
    squares = None
    start = 0
    for batch in video_file.iter_video_batches(video, batch_size):
        if squares is None:
            squares = object_squares(boxes, visible, batch.shape[2], batch.shape[1])
        if start + len(batch) > len(squares):
            raise EmilFormatError(f"{sample_dir}: {BOXES_FILE} has {len(squares)} rows, the "
                                     f"video more frames")
        crops = [f[y:y + s, x:x + s] for f, (x, y, s) in zip(batch, squares[start:start + len(batch)])]
        start += len(batch)
        yield _resized(crops, size)


def deduplicated_fc6(model, batches: Iterable[np.ndarray], size: int,
                     batch_size: int = 32) -> np.ndarray:
    """fc6 float32 [T, 4096] of the crops in ``batches`` (``view_batches``' batches of
    ``batch_size``, the last one shorter), bit for bit what ``fc6_features`` of each batch
    gives, computing each run of byte-identical consecutive crops once.

    A row's fc6 is a function of its input, the batch size and the kernels the batch size
    selects: conv and GEMM kernels treat the images of a batch independently, and their
    choice depends on shapes, not values. fp32 rows at 64 px came out the same in any
    position of a batch of 32 and in any batch of 4 to 32 rows, but not in batches of 1-3
    (another path). So the crops of the full batches that differ from the crop before them
    are computed in batches of exactly ``batch_size`` (the last padded with repeats of its
    last crop), and the short last batch is computed whole at its own size, as before;
    ``tests/test_vision_dedup.py`` compares the bits."""
    crops = list(batches)
    if not crops:
        return np.zeros((0, FC6_DIM), np.float32)
    tail = crops.pop() if len(crops[-1]) < batch_size else None
    if any(len(b) != batch_size for b in crops):
        raise ValueError(f"batches must hold {batch_size} crops each but the last")
    parts = []
    if crops:
        full = np.concatenate(crops)
        new = np.ones(len(full), bool)
        new[1:] = (full[1:] != full[:-1]).reshape(len(full) - 1, -1).any(axis=1)
        unique = full[new]
        pad = -len(unique) % batch_size
        if pad:
            unique = np.concatenate([unique, np.repeat(unique[-1:], pad, axis=0)])
        feats = fc6_features(model, unique, size, batch_size)
        parts.append(feats[np.cumsum(new) - 1])
    if tail is not None:
        parts.append(fc6_features(model, tail, size, batch_size))
    return np.concatenate(parts)


def sample_fc6(model, sample_dir: Path | str, settings: VisionSettings,
               batch_size: int = 32, dedupe: bool = True) -> np.ndarray:
    """fc6 [T, 4096] (float16, as cached) of one sample folder's right eye in ``settings.view``;
    ``dedupe``: each run of identical consecutive crops computed once (``deduplicated_fc6``,
    the same bits), else every frame."""
    batches = view_batches(sample_dir, settings.view, settings.size, batch_size)
    if dedupe:
        feats = deduplicated_fc6(model, batches, settings.size, batch_size)
    else:
        parts = [fc6_features(model, b, settings.size, batch_size) for b in batches]
        feats = np.concatenate(parts) if parts else np.zeros((0, FC6_DIM), np.float32)
    if not len(feats):
        raise EmilFormatError(f"{sample_dir}: the right-eye video has no frames")
    return feats.astype(np.float16)


def dedupe_share(sample_dir: Path | str, settings: VisionSettings, batch_size: int = 32) -> tuple[int, int]:
    """(frames, fc6 rows computed with ``dedupe``, padding included) of a sample folder."""
    batches = list(view_batches(sample_dir, settings.view, settings.size, batch_size))
    tail = batches.pop() if batches and len(batches[-1]) < batch_size else None
    computed = 0
    if batches:
        full = np.concatenate(batches)
        n_new = 1 + int((full[1:] != full[:-1]).reshape(len(full) - 1, -1).any(axis=1).sum())
        computed = n_new + (-n_new % batch_size)
    n_tail = 0 if tail is None else len(tail)
    return sum(len(b) for b in batches) + n_tail, computed + n_tail
