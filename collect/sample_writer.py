"""Turn one in-memory ``nico_sim`` Recording into a complete EMIL sample folder.

Files written (inside ``emil_files.atomic_sample_dir``: a temporary folder renamed when
everything is there; the manifest last):

    <isotime>.wav                       stereo 48 kHz 16-bit, starts audio_lead_s before frame 0
    {left,right}_cam_synced_data.csv    one row per frame (both eyes see the same readings)
    {left,right}_cam_synced_data_norm.csv
    {left,right}_cam_vision_full.mp4    30 fps
    {left,right}_cam_vision_table.mp4   cropped to each eye's table rectangle
    teacher_cam_vision_full.mp4         the caregiver's view (when recorded)
    right_cam_boxes.csv                 ground-truth box of the object in each right-eye frame
    camera1/picture-N.png, camera2/...  raw left/right frames, N = frame index + 1 (--png-frames)
    features.npz                        mfcc, sm, sm_smooth{3,5,7,9} (vi added corpus-wide)
    meta.json                           object and its properties, action, trial, seed, label,
                                        phonemes, outcome, camera settings, software version
    manifest.json                       the same metadata plus every file's sha256

The streams in features.npz are computed from the files as written (the 16-bit wav and the
6-decimal CSV: ``preprocess.sample_features``), so they can be recomputed from the folder.
The VGG16 fc6 features of the right eye (decoded from the mp4 as written, in the view of
the corpus's settings: ``vision_views``) are cached under ``<corpus>/.collect/fc6/<settings
key>/`` for the corpus-wide PCA.
"""
from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from collect import emil_files as ef
from collect.corpus import STATE_DIR, SampleJob, vision_settings
from collect.language import label_text, label_words, phonemes
from collect.preprocess import sample_features

BOXES_FILE = "right_cam_boxes.csv"
BOX_COLUMNS = ("frame", "x0", "y0", "x1", "y1", "visible_pixels", "occluded", "truncated", "out_of_view")
TEACHER_VIDEO = "teacher_cam_vision_full.mp4"
META_FILE = "meta.json"
PNG_FOLDERS = {"left": "camera1", "right": "camera2"}
FC6_DIR = "fc6"


def software_version() -> str:
    """The installed nico-emil-sim version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nico-emil-sim")
    except PackageNotFoundError:
        return "unknown"


_FINGERPRINT: list[str] = []


def code_fingerprint() -> str:
    """sha256 (16 hex) of the simulation's and collector's sources and the robot assets:
    samples recorded by different code carry different fingerprints (`info` shows a mix)."""
    if not _FINGERPRINT:
        import hashlib

        import nico_sim

        h = hashlib.sha256()
        roots = [Path(nico_sim.__file__).parent, Path(__file__).parent, Path(nico_sim.__file__).parent.parent / "assets"]
        for root in roots:
            for p in sorted(root.rglob("*")):
                if p.is_file() and p.suffix in (".py", ".toml", ".urdf", ".json", ".txt") and "__pycache__" not in p.parts:
                    h.update(p.relative_to(root.parent).as_posix().encode())
                    h.update(p.read_bytes())
        _FINGERPRINT.append(h.hexdigest()[:16])
    return _FINGERPRINT[0]


def fc6_cache_path(corpus: Path | str, vision, action: str, sample_number: int) -> Path:
    """Where the fc6 features of one sample computed with ``vision`` (VisionSettings) live."""
    return Path(corpus) / STATE_DIR / FC6_DIR / vision.key / f"{action}-{int(sample_number)}.npy"


def synced_rows(recording, start_offset_s: float) -> ef.SyncedData:
    """The synced CSV rows of a recording whose first frame is at `start_offset_s`."""
    ep = recording.episode
    n = ep.n_frames
    frame_stamps = ef.frame_isotimes(start_offset_s, n)
    touch_stamps = [ef.isotime(start_offset_s + float(t)) if int(c) > 0 else ""
                    for t, c in zip(ep.touch_time, ep.touch_count)]
    return ef.SyncedData(ep.position_deg, ep.current, frame_stamps, touch_stamps, ep.touch_count, ep.touch)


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
        raise ef.EmilFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not rows or tuple(rows[0]) != BOX_COLUMNS:
        raise ef.EmilFormatError(f"{path}: bad header {rows[0][:3] if rows else []}...: expected "
                                 f"{', '.join(BOX_COLUMNS)}")
    try:
        table = np.array([[int(v) for v in row] for row in rows[1:]], dtype=np.int64).reshape(-1, len(BOX_COLUMNS))
    except ValueError as exc:
        raise ef.EmilFormatError(f"{path}: {exc}") from None
    if not np.array_equal(table[:, 0], np.arange(len(table))):
        raise ef.EmilFormatError(f"{path}: frame column is not 0, 1, 2, ...")
    return table[:, 1:]


def _plain(value):
    if is_dataclass(value):
        return _plain(asdict(value))
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def object_properties(object_name: str) -> dict:
    """The catalog entry of an object as plain data."""
    from nico_sim.objects import object_spec

    spec = object_spec(object_name)
    doc = _plain(spec)
    doc["size_m"] = spec.size
    return doc


def sample_meta(job: SampleJob, recording, settings: dict) -> dict:
    """meta.json of one sample (deterministic: no wall-clock values)."""
    ep = recording.episode
    words = label_words(job.action, job.object_name)
    return {
        "sample_number": job.sample_number, "action": job.action, "object_name": job.object_name,
        "trial": job.trial, "seed": job.seed, "corpus_seed": settings["seed"],
        "label": label_text(words), "words": words, "phonemes": phonemes(words),
        "object": object_properties(job.object_name),
        "outcome": _plain(ep.outcome.as_dict()),
        "placement": _plain(ep.placement),
        "phases": list(ep.phases),
        "n_frames": int(ep.n_frames), "duration_s": ep.n_frames / ef.FPS,
        "audio_lead_s": float(recording.audio_lead_s),
        "renderer": settings["renderer"], "resolution": [settings["width"], settings["height"]],
        "camera": _plain(recording.camera_record),
        "table_crops": {k: list(v) for k, v in recording.table_crops.items()},
        "teacher_camera": recording.teacher is not None,
        "software_version": software_version(), "code_fingerprint": code_fingerprint(),
    }


def _atomic_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{ef.TMP_PREFIX}{os.getpid()}-{path.name}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _write_pngs(folder: Path, frames: np.ndarray) -> None:
    import cv2

    folder.mkdir()
    for k, frame in enumerate(frames):
        if not cv2.imwrite(str(folder / f"picture-{k + 1}.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)):
            raise ef.EmilFormatError(f"OpenCV cannot write {folder / f'picture-{k + 1}.png'}")


def write_recording(corpus: Path | str, job: SampleJob, recording, settings: dict, fc6_model=None) -> Path:
    """Write the sample folder of `job` from `recording` and, with `fc6_model`, cache the
    right-eye fc6 features. The db row is NOT inserted here (the caller does it once the
    folder exists, so the db only lists complete samples). Returns the sample folder."""
    corpus = Path(corpus)
    offset = ef.sample_clock_offset_s(job.sample_number)
    wav_stamp = ef.isotime(offset)
    rows = synced_rows(recording, offset + float(recording.audio_lead_s))
    meta = sample_meta(job, recording, settings)
    meta["timecode"] = wav_stamp
    videos = {"left": recording.left, "right": recording.right}
    with ef.atomic_sample_dir(corpus, job.action, job.sample_number) as tmp:
        for cam in ef.CAMERAS:
            ef.write_camera_csvs(tmp, cam, rows)
            ef.write_video(tmp / ef.video_name(cam, "full"), videos[cam])
            crop = recording.table_crops[cam]
            ef.write_video(tmp / ef.video_name(cam, "table"),
                           np.ascontiguousarray(ef.table_crop(videos[cam], crop)))
        if recording.teacher is not None:
            ef.write_video(tmp / TEACHER_VIDEO, recording.teacher)
        if recording.audio is None:
            raise ValueError(f"sample {job.sample_id}: the recording has no audio (record with audio=True)")
        ef.write_wav(tmp, recording.audio, wav_stamp)
        _atomic_bytes(tmp / BOXES_FILE, boxes_csv(recording.boxes))
        if settings.get("png_frames"):
            for cam, folder in PNG_FOLDERS.items():
                _write_pngs(tmp / folder, videos[cam])
        ef.write_features(tmp, sample_features(tmp))
        _atomic_bytes(tmp / META_FILE, (json.dumps(meta, indent=1) + "\n").encode("utf-8"))
        if fc6_model is not None:
            cache_fc6(corpus, job.action, job.sample_number, tmp, fc6_model, vision_settings(settings))
        ef.write_manifest(tmp, meta)
    return ef.sample_dir(corpus, job.action, job.sample_number)


def cache_fc6(corpus: Path | str, action: str, sample_number: int, folder: Path, model, vision) -> Path:
    """fc6 of a sample folder's right eye (``vision``: VisionSettings), stored float16 in the
    corpus's fc6 cache."""
    from collect.vision_views import sample_fc6

    feats = sample_fc6(model, folder, vision)
    path = fc6_cache_path(corpus, vision, action, sample_number)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{ef.TMP_PREFIX}{os.getpid()}-{path.name}")
    with open(tmp, "wb") as fh:
        np.save(fh, feats)
    os.replace(tmp, path)
    return path
