"""The rules of one sample folder (``verify_sample``; ``collect.corpus.verify`` runs them over a
corpus and adds the corpus rules), and the table of every rule (RULES).

EMIL's own rules (per sample): at least MIN_FRAMES frames; each camera's frame count
equals its CSV row count; the two cameras differ by at most MAX_CAMERA_DIFF frames; the
wav is at least as long as the video and at most MAX_WAV_EXTRA_S longer; every current
within CURRENT_RANGE; every position within POSITION_RANGE_DEG; the change of an arm
position (the 8 r_* motors, ARM_MOTORS) between consecutive rows at most MAX_ARM_STEP_DEG.

Ours: required files present and readable; wav stereo, 48 kHz, 16-bit; isotimes parse,
increase, and the wav starts no later than the first frame; the _norm twins equal the
normalised raw CSVs; features.npz (if present) has the documented keys and dims, finite
values and exactly one row per right-camera CSV row; the manifest's address, label words
and phonemes agree with the action and object name (words pronounceable, phonemes in the
inventory); every file's sha256 matches the manifest and no file is unlisted.
right_cam_boxes.csv has one row per right-camera frame.
Corpus level (``collect.corpus.verify``): db rows and sample folders match one to one; no stale
temporary files or folders; samples with `vi` have the corpus's vision_pca.npz; the corpus
manifest exists and its checksums match; the packed sets hold exactly the corpus's samples.

The video duration used by the wav rule is max(left rows, right rows) / FPS.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from collect import layout
from collect.errors import EmilFormatError
from collect.language import PHONEME_INDEX, VocabularyError, check_vocabulary, label_words, phonemes
from collect.sample import features_file, motor_columns, sample_manifest, sim_clock, synced_csv, video_file, wav_file
from collect.sample.boxes_file import read_boxes

MIN_FRAMES = 100
MAX_CAMERA_DIFF = 3
MAX_WAV_EXTRA_S = 4.0
CURRENT_RANGE = (-10.0, 1000.0)
POSITION_RANGE_DEG = (-180.0, 180.0)
MAX_ARM_STEP_DEG = 10.0
NORM_TOLERANCE = 2e-6  # the _norm CSV is written with 8 decimals from the 6-decimal raw

RULES: dict[str, str] = {
    "missing_file": "a required file is missing",
    "unreadable": "a file cannot be read or parsed",
    "min_frames": f"at least {MIN_FRAMES} frames per camera",
    "camera_csv_rows": "each camera's video frame count equals its CSV row count",
    "camera_pair": f"the two cameras differ by at most {MAX_CAMERA_DIFF} frames",
    "wav_length": f"the wav lasts at least as long as the video, at most {MAX_WAV_EXTRA_S:g} s longer",
    "wav_format": f"the wav is stereo {wav_file.WAV_SAMPLE_RATE} Hz 16-bit PCM",
    "current_range": f"every current within [{CURRENT_RANGE[0]:g}, {CURRENT_RANGE[1]:g}]",
    "position_range": f"every position within [{POSITION_RANGE_DEG[0]:g}, {POSITION_RANGE_DEG[1]:g}] deg",
    "arm_jump": f"arm positions change at most {MAX_ARM_STEP_DEG:g} deg between rows",
    "isotime": "isotimes parse and increase; the wav starts no later than the first frame",
    "norm_twin": "the _norm CSV equals the normalised raw CSV",
    "features": "features.npz has the documented keys, dims and finite values",
    "stream_alignment": "every stream has one row per right-camera CSV row",
    "address": "the folder is <action>/<sample_number> of its manifest",
    "label": "the label words are the action and object words, all pronounceable",
    "phonemes": "the phonemes are the label's phonetic form, all in the inventory",
    "checksum": "every file matches its manifest sha256; no file is unlisted",
    "boxes": "right_cam_boxes.csv has one row per right-camera frame",
    "db": "db rows and sample folders match one to one",
    "stale_tmp": "no temporary files or folders of dead writers",
    "vision_pca": "samples with 'vi' come with the corpus's vision_pca.npz",
    "corpus_manifest": "manifest.json exists (the run finished) and its checksums match",
    "packed": "the packed sets load and hold exactly the corpus's samples",
}

REQUIRED_FILES: tuple[str, ...] = (
    layout.MANIFEST_FILE, layout.BOXES_FILE,
    *(layout.synced_csv_name(c, norm) for c in layout.EYES for norm in (False, True)),
    *(layout.video_name(c, "full") for c in layout.EYES),
)


@dataclass(frozen=True)
class Failure:
    sample: str   # "<action>/<sample_number>", or "" for corpus-level failures
    rule: str     # a key of RULES
    detail: str

    def __str__(self) -> str:
        return f"{self.sample or '<corpus>'}: {self.rule}: {self.detail}"


class _Collector:
    def __init__(self, sample: str):
        self.sample = sample
        self.failures: list[Failure] = []

    def add(self, rule: str, detail: str) -> None:
        assert rule in RULES, rule
        self.failures.append(Failure(self.sample, rule, detail))

    def attempt(self, what: str, fn: Callable):
        """Run a reader; an error becomes an 'unreadable' failure and None."""
        try:
            return fn()
        except (EmilFormatError, ValueError, OSError, KeyError) as exc:
            self.add("unreadable", f"{what}: {exc}")
            return None


def _first_bad(mask: np.ndarray) -> tuple[int, int]:
    row, col = np.argwhere(mask)[0]
    return int(row), int(col)


def _check_values(out: _Collector, camera: str, data: synced_csv.SyncedData) -> None:
    for rule, values, (lo, hi), fmt in (
            ("current_range", data.currents, CURRENT_RANGE, "{motor} current {value:g}"),
            ("position_range", data.positions, POSITION_RANGE_DEG, "{motor} at {value:g} deg")):
        bad = (values < lo) | (values > hi) | ~np.isfinite(values)
        if bad.any():
            r, c = _first_bad(bad)
            what = fmt.format(motor=motor_columns.MOTORS[c], value=values[r, c])
            out.add(rule, f"{camera} row {r}: {what} ({int(bad.sum())} values out of range)")
    arm = data.positions[:, :len(motor_columns.ARM_MOTORS)]
    if len(arm) > 1:
        step = np.abs(np.diff(arm, axis=0))
        jump = step > MAX_ARM_STEP_DEG
        if jump.any():
            r, c = _first_bad(jump)
            out.add("arm_jump", f"{camera} rows {r}->{r + 1}: {motor_columns.ARM_MOTORS[c]} moved "
                                f"{step[r, c]:.3f} deg")


def _check_isotimes(out: _Collector, camera: str, data: synced_csv.SyncedData) -> list | None:
    try:
        stamps = [sim_clock.parse_isotime(s) for s in data.isotime]
    except EmilFormatError as exc:
        out.add("isotime", f"{camera}: {exc}")
        return None
    for i in range(1, len(stamps)):
        if stamps[i] <= stamps[i - 1]:
            out.add("isotime", f"{camera} row {i}: {data.isotime[i]} not after {data.isotime[i - 1]}")
            return None
    return stamps


def _check_norm(out: _Collector, camera: str, raw: synced_csv.SyncedData, norm: synced_csv.SyncedData) -> None:
    if norm.n_rows != raw.n_rows:
        out.add("norm_twin", f"{camera}: {norm.n_rows} rows in the _norm CSV, {raw.n_rows} in the raw")
        return
    want = raw.normalised()
    for name, got, exp in (("positions", norm.positions, want.positions),
                           ("currents", norm.currents, want.currents)):
        diff = np.abs(got - exp)
        if raw.n_rows and (diff > NORM_TOLERANCE).any():
            r, c = _first_bad(diff > NORM_TOLERANCE)
            out.add("norm_twin", f"{camera} row {r}: normalised {motor_columns.MOTORS[c]} {name[:-1]} is "
                                 f"{got[r, c]:.8f}, expected {exp[r, c]:.8f}")
    same_meta = (norm.isotime == raw.isotime and norm.touch_isotime == raw.touch_isotime
                 and np.array_equal(norm.touch_count, raw.touch_count)
                 and np.allclose(norm.touch_xyz, raw.touch_xyz, atol=1e-6))
    if not same_meta:
        out.add("norm_twin", f"{camera}: isotime/touch columns differ from the raw CSV")


def _check_label(out: _Collector, manifest: dict, vocabulary: set[str] | None) -> None:
    try:
        expected = label_words(manifest["action"], manifest["object_name"])
    except (KeyError, ValueError) as exc:
        out.add("label", f"cannot derive the label: {exc}")
        return
    words = manifest.get("words")
    if words != expected:
        out.add("label", f"words {words!r}, expected {expected!r}")
        return
    if manifest.get("label") != " ".join(words):
        out.add("label", f"label text {manifest.get('label')!r} does not match words {words!r}")
    try:
        check_vocabulary(words)
    except VocabularyError as exc:
        out.add("label", str(exc))
        return
    if vocabulary is not None and not set(words) <= vocabulary:
        out.add("label", f"words not in the vocabulary: {sorted(set(words) - vocabulary)}")
    got = manifest.get("phonemes")
    if not isinstance(got, list):
        out.add("phonemes", f"manifest phonemes must be a list of symbols, got {got!r}")
        return
    bad = sorted({str(p) for p in got if p not in PHONEME_INDEX})
    if bad:
        out.add("phonemes", f"symbols not in the 44-symbol inventory: {bad}")
    elif got != phonemes(words):
        out.add("phonemes", f"phonemes {' '.join(got)!r}, expected {' '.join(phonemes(words))!r}")


def _check_checksums(out: _Collector, path: Path, manifest: dict) -> None:
    listed = manifest.get("files", {})
    actual = sample_manifest.file_checksums(path)
    for rel, digest in sorted(listed.items()):
        if rel not in actual:
            out.add("checksum", f"{rel} is listed in the manifest but missing")
        elif actual[rel] != digest:
            out.add("checksum", f"{rel}: sha256 {actual[rel][:12]}... != manifest {str(digest)[:12]}...")
    for rel in sorted(set(actual) - set(listed)):
        out.add("checksum", f"{rel} is not listed in the manifest")


def _check_features(out: _Collector, path: Path, n_rows: int | None) -> bool:
    """Returns whether the sample stores `vi`."""
    arrays = out.attempt(layout.FEATURES_FILE, lambda: features_file.read_features(path))
    if arrays is None:
        return False
    try:
        t = features_file.check_features(arrays)
    except ValueError as exc:
        out.add("features", str(exc))
        return "vi" in arrays
    if n_rows is not None and t != n_rows:
        out.add("stream_alignment", f"features have {t} rows, the right camera CSV {n_rows}")
    return "vi" in arrays


def _sample_name(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


def verify_sample(path: Path | str, decode_videos: bool = True,
                  vocabulary: Iterable[str] | None = None) -> list[Failure]:
    """All rule failures of one sample folder ([] when it is sound). With `decode_videos`
    the video frames are counted by decoding; otherwise the container's count is used.
    With `vocabulary`, label words must also belong to it."""
    path = Path(path)
    out = _Collector(_sample_name(path))
    vocab = set(vocabulary) if vocabulary is not None else None
    if not path.is_dir():
        out.add("missing_file", f"{path} is not a folder")
        return out.failures
    for name in REQUIRED_FILES:
        if not (path / name).is_file():
            out.add("missing_file", name)
    wavs = sorted(path.glob("*.wav"))
    if len(wavs) != 1:
        out.add("missing_file", f"expected exactly one <isotime>.wav, found {len(wavs)}")

    manifest = out.attempt(layout.MANIFEST_FILE, lambda: sample_manifest.read_manifest(path)) \
        if (path / layout.MANIFEST_FILE).is_file() else None
    if manifest is not None:
        want = f"{manifest.get('action')}/{manifest.get('sample_number')}"
        if want != out.sample:
            out.add("address", f"folder {out.sample} holds manifest of {want}")
        _check_label(out, manifest, vocab)
        _check_checksums(out, path, manifest)

    cams: dict[str, synced_csv.SyncedData] = {}
    first_stamp = None
    for cam in layout.EYES:
        raw_path = path / layout.synced_csv_name(cam)
        if not raw_path.is_file():
            continue
        raw = out.attempt(raw_path.name, lambda: synced_csv.read_synced_csv(raw_path))
        if raw is None:
            continue
        cams[cam] = raw
        if raw.n_rows < MIN_FRAMES:
            out.add("min_frames", f"{cam} camera has {raw.n_rows} CSV rows, at least {MIN_FRAMES} needed")
        _check_values(out, cam, raw)
        stamps = _check_isotimes(out, cam, raw)
        if cam == "right" and stamps:
            first_stamp = stamps[0]
        norm_path = path / layout.synced_csv_name(cam, norm=True)
        if norm_path.is_file():
            norm = out.attempt(norm_path.name, lambda: synced_csv.read_synced_csv(norm_path))
            if norm is not None:
                _check_norm(out, cam, raw, norm)
        video = path / layout.video_name(cam, "full")
        views = [video] + [p for p in [path / layout.video_name(cam, "table")] if p.is_file()]
        for v in views:
            if not v.is_file():
                continue
            n = out.attempt(v.name, lambda: _video_frames(v, decode_videos))
            if n is not None and n != raw.n_rows:
                out.add("camera_csv_rows", f"{v.name} has {n} frames, its CSV {raw.n_rows} rows")
    if len(cams) == 2 and abs(cams["left"].n_rows - cams["right"].n_rows) > MAX_CAMERA_DIFF:
        out.add("camera_pair", f"left {cams['left'].n_rows} vs right {cams['right'].n_rows} frames")

    if len(wavs) == 1:
        _check_wav(out, wavs[0], cams, first_stamp)

    right = cams.get("right")
    if (path / layout.FEATURES_FILE).is_file():
        _check_features(out, path, right.n_rows if right is not None else None)
    if (path / layout.BOXES_FILE).is_file() and right is not None:
        boxes = out.attempt(layout.BOXES_FILE, lambda: read_boxes(path))
        if boxes is not None and len(boxes) != right.n_rows:
            out.add("boxes", f"{len(boxes)} box rows, {right.n_rows} right-camera rows")
    return out.failures


def _video_frames(video: Path, decode: bool) -> int:
    if decode:
        return video_file.count_video_frames(video)
    cap = video_file.open_capture(video)
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()


def _check_wav(out: _Collector, wav: Path, cams: dict, first_stamp) -> None:
    info = out.attempt(wav.name, lambda: wav_file.wav_info(wav))
    if info is None:
        return
    if (info.channels, info.sample_rate, info.subtype) != (wav_file.WAV_CHANNELS, wav_file.WAV_SAMPLE_RATE, "PCM_16"):
        out.add("wav_format", f"{wav.name}: {info.channels} channels, {info.sample_rate} Hz, {info.subtype}")
    if cams:
        video_s = max(c.n_rows for c in cams.values()) / sim_clock.FPS
        if info.duration_s < video_s:
            out.add("wav_length", f"wav lasts {info.duration_s:.3f} s, the video {video_s:.3f} s")
        elif info.duration_s > video_s + MAX_WAV_EXTRA_S:
            out.add("wav_length", f"wav lasts {info.duration_s:.3f} s, more than "
                                  f"{MAX_WAV_EXTRA_S:g} s beyond the video's {video_s:.3f} s")
    try:
        start = sim_clock.parse_isotime(wav.stem)
    except EmilFormatError as exc:
        out.add("isotime", f"wav name: {exc}")
        return
    if first_stamp is not None and start > first_stamp:
        out.add("isotime", f"wav starts at {wav.stem}, after the first frame {first_stamp.isoformat()}")
