"""The sample's videos: RGB frames as 30 fps mp4v files, written and read back (OpenCV),
and the rectangle crop of frames (the ``*_table.mp4`` views)."""
from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from collect import atomic
from collect.errors import EmilFormatError
from collect.sample.sim_clock import FPS


def write_video(path: Path | str, frames: np.ndarray, fps: float = FPS) -> Path:
    """Write RGB frames uint8 [N, H, W, 3] as an mp4v video, atomically; checks the file
    opens and reads back N frames. H and W must be even (mp4v drops an odd last row)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be uint8 [N>0, H, W, 3] RGB, got {frames.dtype} {frames.shape}")
    n, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise ValueError(f"frame size {w}x{h} must have even width and height for mp4v")
    path = Path(path)
    with atomic.atomic_file(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise EmilFormatError(f"OpenCV cannot open an mp4v writer for {path}")
        try:
            for frame in frames:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
        try:
            got = count_video_frames(tmp)
        except EmilFormatError:
            _raise_if_disk_full(tmp)
            raise
        if got != n:
            _raise_if_disk_full(tmp)
            raise EmilFormatError(f"{path}: wrote {n} frames but {got} read back")
    return path


FULL_BELOW_BYTES = 1 << 20  # a writer that failed with less free than this ran out of space


def _raise_if_disk_full(path: Path) -> None:
    """OpenCV's writer drops a failed write silently (a truncated mp4, no moov atom): where
    the filesystem is (all but) full, say so as the OSError a full disk is."""
    st = os.statvfs(path.parent)
    if st.f_bavail * st.f_frsize < FULL_BELOW_BYTES:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


def open_capture(path: Path | str):
    if not Path(path).is_file():
        raise EmilFormatError(f"video {path} does not exist")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise EmilFormatError(f"OpenCV cannot open video {path}")
    return cap


def count_video_frames(path: Path | str) -> int:
    """Number of frames a video decodes to (counted, not taken from the header)."""
    cap = open_capture(path)
    try:
        n = 0
        while cap.grab():
            n += 1
        return n
    finally:
        cap.release()


def read_video(path: Path | str, max_frames: int | None = None) -> np.ndarray:
    """Decoded frames as RGB uint8 [N, H, W, 3] (at most `max_frames`)."""
    cap = open_capture(path)
    frames = []
    try:
        while max_frames is None or len(frames) < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    if not frames:
        raise EmilFormatError(f"video {path} has no frames")
    return np.stack(frames)


def iter_video_batches(path: Path | str, batch_size: int = 32) -> Iterator[np.ndarray]:
    """Decoded RGB frames in batches uint8 [<=batch_size, H, W, 3], without holding the video."""
    cap = open_capture(path)
    try:
        batch = []
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            batch.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            if len(batch) == batch_size:
                yield np.stack(batch)
                batch = []
        if batch:
            yield np.stack(batch)
    finally:
        cap.release()


def crop_frames(frame: np.ndarray, box: Sequence[int]) -> np.ndarray:
    """Crop frame(s) [..., H, W, C] to box = (x0, y0, x1, y1) pixels, half-open."""
    frame = np.asarray(frame)
    if frame.ndim < 3:
        raise ValueError(f"expected frames [..., H, W, C], got shape {frame.shape}")
    h, w = frame.shape[-3], frame.shape[-2]
    x0, y0, x1, y1 = (int(v) for v in box)
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"bad crop box {tuple(box)}: need 0 <= x0 < x1 <= {w} and "
                         f"0 <= y0 < y1 <= {h}")
    return frame[..., y0:y1, x0:x1, :]
