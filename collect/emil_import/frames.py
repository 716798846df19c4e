"""Each eye's two videos of an imported sample, as the project's corpus holds them
(``{left,right}_cam_vision_{full,table}.mp4``), from what the recorder left.

- converted data: the mp4s of ``convertVision.sh`` are copied as they are; a missing
  ``*_table.mp4`` is cut from the full video with the script's table rectangle;
- raw data: the ``camera1/`` (left) and ``camera2/`` (right) PNG frames are encoded with
  the project's writer (``collect.sample.video_file.write_video``, mp4v, 30 fps), the left
  frames turned by 180 degrees first, as ``convertVision.sh`` turns them (the left eye's
  camera is mounted upside down); the table video is the same rectangle of the turned frames.

The table rectangle is ``convertVision.sh``'s: in a W x H frame the field of view is
``W/1.875 x H/1.40625`` and the table ``1/1.28`` of that, both cut to whole pixels, centred
horizontally and placed 5/6 of the way down; here its sides are also cut to even numbers
(mp4v needs them), and a frame of odd width or height loses its last column or row.
"""
from __future__ import annotations

import shutil
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from collect.errors import EmilFormatError
from collect.layout import PNG_FOLDERS, video_name
from collect.sample.video_file import crop_frames, read_video, write_video


def table_crop(width: int, height: int) -> tuple[int, int, int, int]:
    """convertVision.sh's table rectangle (x0, y0, x1, y1, half-open) in a full frame."""
    fov_w, fov_h = int(Fraction(width) / Fraction("1.875")), int(Fraction(height) / Fraction("1.40625"))
    w, h = int(Fraction(fov_w) / Fraction("1.28")), int(Fraction(fov_h) / Fraction("1.28"))
    x0, y0 = (width - w) // 2, (height - h) // 6 * 5
    w, h = w - w % 2, h - h % 2
    if w < 2 or h < 2:
        raise EmilFormatError(f"frames of {width}x{height} are too small for the table crop")
    return x0, y0, x0 + w, y0 + h


def read_pngs(paths: tuple[Path, ...]) -> np.ndarray:
    """PNG frames as RGB uint8 [N, H, W, 3]; EmilFormatError naming an unreadable or
    differently sized frame."""
    frames = []
    for p in paths:
        image = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if image is None:
            raise EmilFormatError(f"cannot read {p.parent.name}/{p.name}")
        if frames and image.shape != frames[0].shape:
            raise EmilFormatError(f"{p.parent.name}/{p.name} is {image.shape[1]}x{image.shape[0]}, the frames "
                                  f"before it {frames[0].shape[1]}x{frames[0].shape[0]}")
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    return np.stack(frames)


def _even(frames: np.ndarray) -> np.ndarray:
    h, w = frames.shape[1], frames.shape[2]
    return np.ascontiguousarray(frames[:, :h - h % 2, :w - w % 2])


def write_eye_videos(sample, camera: str, out_dir: Path) -> dict:
    """Write ``camera``'s full and table videos of ``sample`` (a ``source.SourceSample``)
    into ``out_dir``; returns what they came from: ``{"from": "mp4" | "mp4, table cut from
    full" | "png", "size": [W, H], "table_crop": [x0, y0, x1, y1]}``."""
    full_out, table_out = out_dir / video_name(camera, "full"), out_dir / video_name(camera, "table")
    full, table = sample.videos.get((camera, "full")), sample.videos.get((camera, "table"))
    if full is not None:
        shutil.copyfile(full, full_out)
        frames = read_video(full_out, max_frames=None if table is None else 1)
        h, w = frames.shape[1], frames.shape[2]
        crop = table_crop(w, h)
        if table is not None:
            shutil.copyfile(table, table_out)
            how = "mp4"
        else:
            write_video(table_out, np.ascontiguousarray(crop_frames(_even(frames), crop)))
            how = "mp4, table cut from full"
        return {"from": how, "size": [w, h], "table_crop": list(crop)}
    pngs = sample.pngs.get(camera, ())
    if not pngs:
        raise EmilFormatError(f"no {video_name(camera, 'full')} and no {PNG_FOLDERS[camera]}/picture-*.png frames")
    frames = read_pngs(pngs)
    if camera == "left":
        frames = frames[:, ::-1, ::-1]
    frames = _even(frames)
    h, w = frames.shape[1], frames.shape[2]
    crop = table_crop(w, h)
    write_video(full_out, frames)
    write_video(table_out, np.ascontiguousarray(crop_frames(frames, crop)))
    return {"from": "png", "size": [w, h], "table_crop": list(crop)}
