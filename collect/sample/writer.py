"""Turn one in-memory ``nico_sim`` Recording into a complete EMIL sample folder: the one
writer of samples (the corpus run and the tests both use `write_recording`).

Files written (inside ``atomic.atomic_dir``: a temporary folder renamed when everything is
there; the manifest last; names from ``collect.layout``):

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
the corpus's settings: ``collect.vision.views``) are cached under ``<corpus>/.collect/fc6/<settings
key>/`` for the corpus-wide PCA (``collect.vision.fc6_cache``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, is_dataclass
from pathlib import Path

import cv2
import numpy as np

from collect import atomic
from collect.errors import EmilFormatError
from collect.language import label_text, label_words, phonemes
from collect.layout import BOXES_FILE, EYES, META_FILE, PNG_FOLDERS, TEACHER_VIDEO, sample_dir, video_name
from collect.provenance import code_fingerprint, software_version
from collect.sample.boxes_file import boxes_csv
from collect.sample.features_file import write_features
from collect.sample.preprocess import sample_features
from collect.sample.sample_manifest import write_manifest
from collect.sample.settings import SampleJob, SampleSettings
from collect.sample.sim_clock import FPS, frame_isotimes, isotime, sample_clock_offset_s
from collect.sample.synced_csv import SyncedData, write_camera_csvs
from collect.sample.video_file import crop_frames, write_video
from collect.sample.wav_file import write_wav
from collect.vision.fc6_cache import cache_fc6
from nico_sim.objects import object_spec


def synced_rows(recording, start_offset_s: float) -> SyncedData:
    """The synced CSV rows of a recording whose first frame is at `start_offset_s`."""
    ep = recording.episode
    n = ep.n_frames
    frame_stamps = frame_isotimes(start_offset_s, n)
    touch_stamps = [isotime(start_offset_s + float(t)) if int(c) > 0 else ""
                    for t, c in zip(ep.touch_time, ep.touch_count)]
    return SyncedData(ep.position_deg, ep.current, frame_stamps, touch_stamps, ep.touch_count, ep.touch)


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
    spec = object_spec(object_name)
    doc = _plain(spec)
    doc["size_m"] = spec.size
    return doc


def sample_meta(job: SampleJob, recording, settings: SampleSettings) -> dict:
    """meta.json of one sample (deterministic: no wall-clock values)."""
    ep = recording.episode
    words = label_words(job.action, job.object_name)
    return {
        "sample_number": job.sample_number, "action": job.action, "object_name": job.object_name,
        "trial": job.trial, "seed": job.seed, "corpus_seed": settings.corpus_seed,
        "label": label_text(words), "words": words, "phonemes": phonemes(words),
        "object": object_properties(job.object_name),
        "outcome": _plain(ep.outcome.as_dict()),
        "placement": _plain(ep.placement),
        "phases": list(ep.phases),
        "n_frames": int(ep.n_frames), "duration_s": ep.n_frames / FPS,
        "audio_lead_s": float(recording.audio_lead_s),
        "renderer": settings.renderer, "resolution": [settings.width, settings.height],
        "camera": _plain(recording.camera_record),
        "table_crops": {k: list(v) for k, v in recording.table_crops.items()},
        "teacher_camera": recording.teacher is not None,
        "software_version": software_version(), "code_fingerprint": code_fingerprint(),
        **({"variation": _plain(recording.variation)} if getattr(recording, "variation", None) else {}),
    }


def _write_pngs(folder: Path, frames: np.ndarray) -> None:
    folder.mkdir()
    for k, frame in enumerate(frames):
        if not cv2.imwrite(str(folder / f"picture-{k + 1}.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)):
            raise EmilFormatError(f"OpenCV cannot write {folder / f'picture-{k + 1}.png'}")


def write_recording(corpus: Path | str, job: SampleJob, recording, settings: SampleSettings,
                    fc6_model=None) -> Path:
    """Write the sample folder of `job` from `recording` and, with `fc6_model`, cache the
    right-eye fc6 features (``settings.vision`` names the cache). The corpus's database is written by the finishing steps
    (``collect.plan.finishing``), from the complete folders. Returns the sample folder."""
    corpus = Path(corpus)
    offset = sample_clock_offset_s(job.sample_number)
    wav_stamp = isotime(offset)
    rows = synced_rows(recording, offset + float(recording.audio_lead_s))
    meta = sample_meta(job, recording, settings)
    meta["timecode"] = wav_stamp
    videos = {"left": recording.left, "right": recording.right}
    final = sample_dir(corpus, job.action, job.sample_number)
    if recording.audio is None:
        raise ValueError(f"sample {job.sample_id}: the recording has no audio (record with audio=True)")
    # replace: a folder there is this same seeded sample, put there by a worker that died
    # after its rename (its retry) or by an orphan of a killed run
    with atomic.atomic_dir(final, replace=True) as tmp:
        for cam in EYES:
            write_camera_csvs(tmp, cam, rows)
            write_video(tmp / video_name(cam, "full"), videos[cam])
            crop = recording.table_crops[cam]
            write_video(tmp / video_name(cam, "table"), np.ascontiguousarray(crop_frames(videos[cam], crop)))
        if recording.teacher is not None:
            write_video(tmp / TEACHER_VIDEO, recording.teacher)
        write_wav(tmp, recording.audio, wav_stamp)
        atomic.write_bytes(tmp / BOXES_FILE, boxes_csv(recording.boxes))
        if settings.png_frames:
            for cam, folder in PNG_FOLDERS.items():
                _write_pngs(tmp / folder, videos[cam])
        write_features(tmp, sample_features(tmp))
        atomic.write_text(tmp / META_FILE, json.dumps(meta, indent=1) + "\n")
        if fc6_model is not None:
            cache_fc6(corpus, job.action, job.sample_number, tmp, fc6_model, settings.vision)
        write_manifest(tmp, meta)
    return final
