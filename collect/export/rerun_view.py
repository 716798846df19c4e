"""A Rerun recording of one sample folder (``python -m collect view``; needs the ``viz`` extra).

Everything is on the sample's own clock: timeline ``time`` holds the simulated isotime stamps
of the files (the wav's name for the audio, the synced CSVs' ``isotime`` for the frames), and
timeline ``frame`` the camera frame index of the per-frame streams. Entities:

    cameras/left, cameras/right      the eye videos, one JPEG per frame (Rerun's video decoder
                                     does not read the corpus's mp4v, so the frames are re-encoded)
    cameras/right/object_box         the ground-truth box (right_cam_boxes.csv); no box in frames
                                     where the object is not visible
    cameras/teacher                  the caregiver's view (teacher_cam_vision_full.mp4, when present)
    motors/position/<motor>          the 10 motors' positions (degrees), right_cam_synced_data.csv
    motors/current/<motor>           their currents (mA or the hand board's units)
    touch/x, touch/y, touch/z, touch/count   the fingertip sensor as synced to the frames
    audio/wav                        the wav file itself (an AssetAudio: plays in an audio view)
    audio/waveform/left, .../right   min and max of each WAVEFORM_BIN samples (2 ms at 48 kHz)
    audio/spectrogram                log-mel spectrogram (SPEC_MELS bands) of the last SPEC_WINDOW_S
                                     seconds, one grey image every SPEC_EVERY_S seconds
    sample/label, sample/outcome, sample/phases   static text: label, words, phonemes, object;
                                     the episode's outcome; its phases (the sample's manifest)
"""
from __future__ import annotations

import json
from contextlib import ExitStack
from pathlib import Path

import cv2
import librosa
import numpy as np

from collect import atomic, layout
from collect.errors import EmilFormatError
from collect.extras import require
from collect.layout import TEACHER_VIDEO
from collect.sample import motor_columns, reader, sim_clock, synced_csv, video_file, wav_file
from collect.sample.boxes_file import read_boxes
from collect.sample.preprocess import mono

APP_ID = "nico_emil_sim"
TIMELINE = "time"
FRAME_TIMELINE = "frame"
JPEG_QUALITY = 90
WAVEFORM_BIN = 96
SPEC_MELS = 64
SPEC_HOP_S = 0.02
SPEC_WINDOW_S = 2.0
SPEC_EVERY_S = 0.1
CHANNELS = ("left", "right")
TOUCH_AXES = ("x", "y", "z")
TEXT_ENTITIES = ("sample/label", "sample/outcome", "sample/phases")


def default_output(sample: reader.EmilSample) -> Path:
    """`<action>_<number>.rrd` in the current folder."""
    return Path(f"{sample.manifest['action']}_{sample.manifest['sample_number']}.rrd")


def stamps_ns(isotimes: list[str]) -> np.ndarray:
    """isotime stamps as datetime64[ns] (the values of timeline TIMELINE)."""
    return np.array([np.datetime64(sim_clock.parse_isotime(s), "ns") for s in isotimes])


def _seconds_ns(seconds: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype("timedelta64[ns]")


def _blueprint(teacher: bool):
    import rerun.blueprint as rrb  # the viz extra, checked by require()

    eyes = [rrb.Spatial2DView(origin="cameras/right", name="right eye + box"),
            rrb.Spatial2DView(origin="cameras/left", name="left eye")]
    if teacher:
        eyes.append(rrb.Spatial2DView(origin="cameras/teacher", name="teacher"))
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(*eyes),
        rrb.Vertical(rrb.TimeSeriesView(origin="motors/position", name="positions (deg)"),
                     rrb.TimeSeriesView(origin="motors/current", name="currents"),
                     rrb.TimeSeriesView(origin="touch", name="touch")),
        rrb.Vertical(rrb.AudioView(origin="audio/wav", name="audio"),
                     rrb.TimeSeriesView(origin="audio/waveform", name="waveform"),
                     rrb.Spatial2DView(origin="audio/spectrogram", name="spectrogram"),
                     rrb.Tabs(*(rrb.TextDocumentView(origin=e, name=e.split("/")[1]) for e in TEXT_ENTITIES))),
        column_shares=[2, 2, 2]), collapse_panels=True)


def _indexes(rr, times: np.ndarray, frames: bool = True) -> list:
    idx = [rr.TimeColumn(TIMELINE, timestamp=times)]
    if frames:
        idx.append(rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(len(times))))
    return idx


def _frame_times(times: np.ndarray, n: int) -> np.ndarray:
    """Stamps of n frames: the CSV's where it has them, then on at FPS."""
    extra = times[0] + _seconds_ns(np.arange(len(times), n) / sim_clock.FPS)
    return np.concatenate([times[:n], extra])


def _log_video(rr, rec, entity: str, path: Path, times: np.ndarray) -> int:
    k = 0
    for batch in video_file.iter_video_batches(path, 64):
        blobs = []
        for frame in batch:
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if not ok:
                raise EmilFormatError(f"OpenCV cannot encode frame {k} of {path} as JPEG")
            blobs.append(buf.tobytes())
        t = _frame_times(times, k + len(blobs))[k:]
        idx = [rr.TimeColumn(TIMELINE, timestamp=t), rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(k, k + len(t)))]
        rec.send_columns(entity, idx, rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))
        k += len(blobs)
    return k


def _log_boxes(rr, rec, sample: reader.EmilSample, times: np.ndarray) -> None:
    boxes = read_boxes(sample.path)
    n = min(len(boxes), len(times))
    boxes = boxes[:n]
    visible = (boxes[:, 4] > 0) & (boxes[:, 7] == 0)
    mins, maxs = boxes[visible, 0:2].astype(np.float64), boxes[visible, 2:4].astype(np.float64)
    cols = rr.Boxes2D.columns(centers=(mins + maxs) / 2, half_sizes=(maxs - mins) / 2,
                              labels=[sample.manifest["object_name"]] * int(visible.sum()))
    rec.send_columns("cameras/right/object_box", _indexes(rr, times[:n]),
                     [c.partition(visible.astype(np.int64)) for c in cols])


def _log_motors_and_touch(rr, rec, data: synced_csv.SyncedData, times: np.ndarray) -> None:
    idx = _indexes(rr, times)
    for kind, values in (("position", data.positions), ("current", data.currents)):
        for i, motor in enumerate(motor_columns.MOTORS):
            rec.send_columns(f"motors/{kind}/{motor}", idx, rr.Scalars.columns(scalars=values[:, i]))
    for i, axis in enumerate(TOUCH_AXES):
        rec.send_columns(f"touch/{axis}", idx, rr.Scalars.columns(scalars=data.touch_xyz[:, i]))
    rec.send_columns("touch/count", idx, rr.Scalars.columns(scalars=data.touch_count.astype(np.float64)))


def waveform_envelope(audio: np.ndarray, bin_size: int = WAVEFORM_BIN) -> np.ndarray:
    """Per channel, min and max of each `bin_size` samples: float32 [bins, channels, 2]."""
    n = audio.shape[0]
    bins = -(-n // bin_size)
    padded = np.concatenate([audio, np.repeat(audio[-1:], bins * bin_size - n, axis=0)])
    blocks = padded.reshape(bins, bin_size, audio.shape[1])
    return np.stack([blocks.min(axis=1), blocks.max(axis=1)], axis=-1).astype(np.float32)


def spectrogram_frames(audio: np.ndarray, sample_rate: int) -> tuple[np.ndarray, np.ndarray]:
    """The spectrogram stream: (start seconds [K], uint8 images [K, SPEC_MELS, window]) where
    image k shows the SPEC_WINDOW_S seconds before its time, low frequencies at the bottom."""
    hop = int(round(SPEC_HOP_S * sample_rate))
    mel = librosa.feature.melspectrogram(y=mono(audio), sr=sample_rate, n_fft=4 * hop, hop_length=hop,
                                         n_mels=SPEC_MELS)
    db = librosa.power_to_db(mel, ref=max(float(mel.max()), 1e-12), top_db=80.0)
    grey = np.round((db + 80.0) * (255.0 / 80.0)).clip(0, 255).astype(np.uint8)[::-1]
    width, every = int(round(SPEC_WINDOW_S / SPEC_HOP_S)), int(round(SPEC_EVERY_S / SPEC_HOP_S))
    padded = np.concatenate([np.zeros((SPEC_MELS, width), np.uint8), grey], axis=1)
    ends = np.arange(every, grey.shape[1] + 1, every)
    images = np.stack([padded[:, e:e + width] for e in ends])
    return ends * SPEC_HOP_S, images


def _log_audio(rr, rec, wav: Path) -> None:
    audio, sr = wav_file.read_wav(wav)
    start = np.datetime64(sim_clock.parse_isotime(wav_file.wav_start_isotime(wav)), "ns")
    rec.set_time(TIMELINE, timestamp=start)
    rec.log("audio/wav", rr.AssetAudio(contents=wav.read_bytes(), media_type="audio/wav"))
    env = waveform_envelope(audio)
    times = start + _seconds_ns(np.arange(len(env)) * WAVEFORM_BIN / sr)
    for c, name in enumerate(CHANNELS[:audio.shape[1]]):
        entity = f"audio/waveform/{name}"
        rec.log(entity, rr.SeriesLines(names=["min", "max"]), static=True)
        rec.send_columns(entity, _indexes(rr, times, frames=False),
                         rr.Scalars.columns(scalars=env[:, c].ravel()).partition(np.full(len(env), 2)))
    at, images = spectrogram_frames(audio, sr)
    for t, image in zip(at, images):
        rec.set_time(TIMELINE, timestamp=start + _seconds_ns(t))
        rec.log("audio/spectrogram", rr.Image(image))


def _log_text(rr, rec, manifest: dict) -> None:
    obj = manifest.get("object") or {}
    label = "\n".join([
        f"# {manifest['label']}", "",
        f"- sample: {manifest['action']}/{manifest['sample_number']}, trial {manifest.get('trial')}, "
        f"seed {manifest.get('seed')}",
        f"- words: {' | '.join(manifest['words'])}",
        f"- phonemes: {' '.join(manifest['phonemes'])}",
        f"- object: {manifest['object_name']} ({obj.get('category', '?')}, {obj.get('color_word', '?')}, "
        f"{obj.get('mass', '?')} kg)"])
    outcome = "```json\n" + json.dumps(manifest.get("outcome"), indent=1) + "\n```"
    phases = "\n".join(f"{k + 1}. {p}" for k, p in enumerate(manifest.get("phases") or [])) or "(none recorded)"
    for entity, text in zip(TEXT_ENTITIES, (label, outcome, phases)):
        rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=True)


def record_sample(sample_dir: Path | str, out: Path | str | None = None, spawn: bool = False) -> Path | None:
    """Write the Rerun recording of a sample folder to `out` (default `default_output`),
    atomically, or stream it to a spawned viewer (`spawn`). Returns the file written.
    Raises EmilFormatError for a folder that is not a sample, MissingExtra without rerun-sdk."""
    rr = require("rerun", "rerun-sdk", "viz")
    sample = reader.read_sample(sample_dir)
    teacher = (sample.path / TEACHER_VIDEO).is_file()
    rec = rr.RecordingStream(APP_ID, recording_id=sample.sample_id)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    with ExitStack() as stack:
        if spawn:
            rec.spawn(default_blueprint=_blueprint(teacher))
        else:
            out = Path(out) if out is not None else default_output(sample)
            rec.save(stack.enter_context(atomic.atomic_file(out)), default_blueprint=_blueprint(teacher))
        rec.send_recording_name(f"{sample.sample_id} {sample.manifest['label']}")
        _log_text(rr, rec, sample.manifest)
        for cam in layout.EYES:
            _log_video(rr, rec, f"cameras/{cam}", sample.path / layout.video_name(cam),
                       stamps_ns(sample.cameras[cam].isotime))
        right_times = stamps_ns(sample.cameras["right"].isotime)
        if teacher:
            _log_video(rr, rec, "cameras/teacher", sample.path / TEACHER_VIDEO, right_times)
        _log_boxes(rr, rec, sample, right_times)
        _log_motors_and_touch(rr, rec, sample.cameras["right"], right_times)
        _log_audio(rr, rec, sample.wav)
        rec.flush()
        rec.disconnect()
    return out
