"""The EMIL on-disk layout: synced CSVs and their _norm twins, wav, videos, the sample
database, per-sample features and manifest, and the atomic sample folder.

One sample lives in ``<corpus>/<action>/<sample_number>/``::

    <isotime>.wav                      stereo 48 kHz 16-bit PCM, starts before the video
    left_cam_synced_data.csv           one row per left-camera frame (CSV_COLUMNS)
    right_cam_synced_data.csv          one row per right-camera frame
    left_cam_synced_data_norm.csv      the same, motor columns normalised to [0, 1]
    right_cam_synced_data_norm.csv
    {left,right}_cam_vision_full.mp4   the eye videos, 30 fps (mp4v)
    {left,right}_cam_vision_table.mp4  optional: cropped to the table (`table_crop`)
    features.npz                       optional: preprocessed streams (FEATURE_DIMS)
    manifest.json                      metadata and the sha256 of every other file

and ``<corpus>/multimodal_experiment.db`` lists the complete samples.

Normalisation (the _norm twins and the model's sensorimotor stream): a position maps
[lo, hi] of its motor's motor-side angle limits (POSITION_LIMITS_DEG) to [0, 1]; a current
maps [lo, hi] of its motor type's CURRENT_LIMITS to [0, 1]; both are clipped to [0, 1].
Currents are in the motors' own units: mA for the Dynamixel MX-64 (0..1000 covers the
loads of a child-sized arm), raw present-load units for the SR-SEED56 (0..280).

Clock: isotimes are ISO-8601 stamps (microseconds, no zone) on a simulated clock: the fixed
CORPUS_EPOCH plus an offset in seconds (`isotime`), e.g. `sample_clock_offset_s` for a
sample's start. Identical inputs give identical stamps.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import shutil
import sqlite3
import zipfile
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import numpy as np

from collect.language import label_text, label_words, phonemes
from nico_sim import motors as _motors

# --------------------------------------------------------------------------------------
# Motors, limits, columns
# --------------------------------------------------------------------------------------

# The motor facts live with the robot (nico_sim.motors, numpy only); these are EMIL's names for them.
MOTORS: tuple[str, ...] = _motors.EMIL_MOTORS
ARM_MOTORS: tuple[str, ...] = _motors.MODEL_MOTORS   # the 8 right arm/hand motors the model uses
HEAD_MOTORS: tuple[str, ...] = MOTORS[len(ARM_MOTORS):]

MX64 = _motors.MX64
SR_SEED56 = _motors.SR_SEED56
MOTOR_TYPES: dict[str, str] = {m: _motors.MOTORS[m].servo for m in MOTORS}
# Motor-side angle limits (degrees) used by EMIL's _norm.csv.
POSITION_LIMITS_DEG: dict[str, tuple[float, float]] = {m: _motors.MOTOR_DEG_LIMITS[m] for m in MOTORS}
# Current normalisation range per motor type, in the motor's own units.
CURRENT_LIMITS: dict[str, tuple[float, float]] = {MX64: (0.0, 1000.0), SR_SEED56: (0.0, 280.0)}

POSITION_COLUMNS: tuple[str, ...] = tuple(f"{m}_pos" for m in MOTORS)
CURRENT_COLUMNS: tuple[str, ...] = tuple(f"{m}_cur" for m in MOTORS)
META_COLUMNS: tuple[str, ...] = (
    "isotime", "touch_isotime", "touch_count", "touch_x", "touch_y", "touch_z",
)
CSV_COLUMNS: tuple[str, ...] = POSITION_COLUMNS + CURRENT_COLUMNS + META_COLUMNS

CAMERAS: tuple[str, ...] = ("left", "right")
VIDEO_VIEWS: tuple[str, ...] = ("full", "table")
FPS = 30.0
WAV_SAMPLE_RATE = 48000
WAV_CHANNELS = 2
DB_FILE = "multimodal_experiment.db"
MANIFEST_FILE = "manifest.json"
FEATURES_FILE = "features.npz"
MANIFEST_VERSION = 1
TMP_PREFIX = ".tmp-"

# features.npz: key -> feature dimension; all share the row count T (right-camera rows).
FEATURE_DIMS: dict[str, int] = {
    "mfcc": 13, "sm": 16, "sm_smooth3": 16, "sm_smooth5": 16, "sm_smooth7": 16,
    "sm_smooth9": 16, "vi": 19,
}
REQUIRED_FEATURE_KEYS: tuple[str, ...] = (
    "mfcc", "sm", "sm_smooth3", "sm_smooth5", "sm_smooth7", "sm_smooth9",
)
OPTIONAL_FEATURE_KEYS: tuple[str, ...] = ("vi",)  # added after the corpus-level PCA


class EmilFormatError(ValueError):
    """A file of the EMIL layout is missing or malformed (the message names the file)."""


def synced_csv_name(camera: str, norm: bool = False) -> str:
    """`left_cam_synced_data.csv`, or its `_norm.csv` twin."""
    _check_camera(camera)
    return f"{camera}_cam_synced_data{'_norm' if norm else ''}.csv"


def video_name(camera: str, view: str = "full") -> str:
    """`{left,right}_cam_vision_{full,table}.mp4`."""
    _check_camera(camera)
    if view not in VIDEO_VIEWS:
        raise ValueError(f"unknown video view {view!r}: allowed are {', '.join(VIDEO_VIEWS)}")
    return f"{camera}_cam_vision_{view}.mp4"


def _check_camera(camera: str) -> None:
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}: allowed are {', '.join(CAMERAS)}")


def _limits(motors: Sequence[str], table: Mapping[str, tuple[float, float]],
            key=lambda m: m) -> tuple[np.ndarray, np.ndarray]:
    unknown = [m for m in motors if m not in MOTOR_TYPES]
    if unknown:
        raise ValueError(f"unknown motors {unknown}: allowed are {', '.join(MOTORS)}")
    lo = np.array([table[key(m)][0] for m in motors], dtype=np.float64)
    hi = np.array([table[key(m)][1] for m in motors], dtype=np.float64)
    return lo, hi


def _normalise(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] != lo.shape[0]:
        raise ValueError(f"expected {lo.shape[0]} motor columns, got shape {values.shape}")
    return np.clip((values - lo) / (hi - lo), 0.0, 1.0)


def normalise_positions(positions_deg: np.ndarray, motors: Sequence[str] = MOTORS) -> np.ndarray:
    """Positions [..., len(motors)] in degrees -> [0, 1] by POSITION_LIMITS_DEG, clipped."""
    return _normalise(positions_deg, *_limits(motors, POSITION_LIMITS_DEG))


def normalise_currents(currents: np.ndarray, motors: Sequence[str] = MOTORS) -> np.ndarray:
    """Currents [..., len(motors)] -> [0, 1] by CURRENT_LIMITS of each motor's type, clipped."""
    return _normalise(currents, *_limits(motors, CURRENT_LIMITS, key=MOTOR_TYPES.__getitem__))


# --------------------------------------------------------------------------------------
# Simulated clock
# --------------------------------------------------------------------------------------

CORPUS_EPOCH = datetime(2018, 1, 8, 9, 0, 0)
SAMPLE_SPACING_S = 60.0  # clock distance between consecutive samples (a sample lasts < 30 s)


def isotime(offset_s: float, epoch: datetime = CORPUS_EPOCH) -> str:
    """ISO-8601 stamp of `epoch + offset_s`, rounded to whole microseconds."""
    return (epoch + timedelta(microseconds=round(offset_s * 1e6))).isoformat(
        timespec="microseconds")


def parse_isotime(stamp: str) -> datetime:
    """Parse a stamp written by `isotime` (any ISO-8601 form datetime accepts)."""
    try:
        return datetime.fromisoformat(stamp)
    except (TypeError, ValueError):
        raise EmilFormatError(f"bad isotime {stamp!r}: expected ISO-8601 like "
                              f"'2018-01-08T09:00:00.000000'") from None


def seconds_between(start: str, end: str) -> float:
    """Seconds from stamp `start` to stamp `end`."""
    return (parse_isotime(end) - parse_isotime(start)).total_seconds()


def sample_clock_offset_s(sample_number: int, spacing_s: float = SAMPLE_SPACING_S) -> float:
    """Clock offset of a sample's start: sample_number * spacing_s."""
    if sample_number < 0:
        raise ValueError(f"sample number must be >= 0, got {sample_number}")
    return sample_number * spacing_s


def frame_isotimes(start_offset_s: float, n_frames: int, fps: float = FPS,
                   epoch: datetime = CORPUS_EPOCH) -> list[str]:
    """Stamps of `n_frames` frames at `fps` starting at `start_offset_s`."""
    return [isotime(start_offset_s + k / fps, epoch) for k in range(n_frames)]


# --------------------------------------------------------------------------------------
# Synced CSVs
# --------------------------------------------------------------------------------------

@dataclass
class SyncedData:
    """The rows of one camera's synced CSV: one row per camera frame.

    positions: [T, 10] degrees (or [0, 1] in a _norm twin), MOTORS order;
    currents:  [T, 10] motor units (or [0, 1]); isotime: T stamps of the frames;
    touch_isotime: T stamps of the touch reading attached to the row ('' when none);
    touch_count: [T] readings so far; touch_xyz: [T, 3] the 3-axis touch sensor.
    """

    positions: np.ndarray
    currents: np.ndarray
    isotime: list[str]
    touch_isotime: list[str]
    touch_count: np.ndarray
    touch_xyz: np.ndarray

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.currents = np.asarray(self.currents, dtype=np.float64)
        self.touch_count = np.asarray(self.touch_count, dtype=np.int64)
        self.touch_xyz = np.asarray(self.touch_xyz, dtype=np.float64)
        self.isotime = list(self.isotime)
        self.touch_isotime = list(self.touch_isotime)
        t = self.positions.shape[0] if self.positions.ndim == 2 else -1
        shapes = {
            "positions": (self.positions.shape, (t, len(MOTORS))),
            "currents": (self.currents.shape, (t, len(MOTORS))),
            "touch_count": (self.touch_count.shape, (t,)),
            "touch_xyz": (self.touch_xyz.shape, (t, 3)),
            "isotime": ((len(self.isotime),), (t,)),
            "touch_isotime": ((len(self.touch_isotime),), (t,)),
        }
        bad = {k: got for k, (got, want) in shapes.items() if got != want}
        if t < 0 or bad:
            raise ValueError(f"inconsistent synced data shapes {bad or self.positions.shape}: "
                             f"expected T rows of 10 positions, 10 currents, 3 touch axes")

    @property
    def n_rows(self) -> int:
        return int(self.positions.shape[0])

    def normalised(self) -> "SyncedData":
        """The _norm twin: motor columns normalised, the other columns unchanged."""
        return SyncedData(normalise_positions(self.positions), normalise_currents(self.currents),
                          self.isotime, self.touch_isotime, self.touch_count, self.touch_xyz)


def write_synced_csv(path: Path | str, data: SyncedData, decimals: int = 6) -> Path:
    """Write one synced CSV (header CSV_COLUMNS), atomically."""
    path = Path(path)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    fmt = f"{{:.{decimals}f}}".format
    for i in range(data.n_rows):
        writer.writerow(
            [fmt(v) for v in data.positions[i]] + [fmt(v) for v in data.currents[i]]
            + [data.isotime[i], data.touch_isotime[i], str(int(data.touch_count[i]))]
            + [fmt(v) for v in data.touch_xyz[i]])
    _atomic_write_bytes(path, buf.getvalue().encode("utf-8"))
    return path


def read_synced_csv(path: Path | str) -> SyncedData:
    """Read a synced CSV (raw or _norm); raises EmilFormatError naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise EmilFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        got = rows[0] if rows else []
        raise EmilFormatError(f"{path}: bad header {got[:3]}...: expected the {len(CSV_COLUMNS)} "
                              f"columns {CSV_COLUMNS[0]}, ..., {CSV_COLUMNS[-1]}")
    n_motor = len(MOTORS)
    pos, cur, iso, tiso, tcount, txyz = [], [], [], [], [], []
    for lineno, row in enumerate(rows[1:], 2):
        if len(row) != len(CSV_COLUMNS):
            raise EmilFormatError(f"{path}:{lineno}: {len(row)} fields, expected {len(CSV_COLUMNS)}")
        try:
            pos.append([float(v) for v in row[:n_motor]])
            cur.append([float(v) for v in row[n_motor:2 * n_motor]])
            iso.append(row[2 * n_motor])
            tiso.append(row[2 * n_motor + 1])
            tcount.append(int(row[2 * n_motor + 2]))
            txyz.append([float(v) for v in row[2 * n_motor + 3:]])
        except ValueError as exc:
            raise EmilFormatError(f"{path}:{lineno}: {exc}") from None
    empty = np.zeros((0, n_motor))
    return SyncedData(np.array(pos) if pos else empty, np.array(cur) if cur else empty,
                      iso, tiso, np.array(tcount, dtype=np.int64),
                      np.array(txyz) if txyz else np.zeros((0, 3)))


def write_camera_csvs(sample_dir: Path | str, camera: str, data: SyncedData) -> tuple[Path, Path]:
    """Write a camera's synced CSV and its _norm twin; returns both paths."""
    sample_dir = Path(sample_dir)
    raw = write_synced_csv(sample_dir / synced_csv_name(camera), data)
    norm = write_synced_csv(sample_dir / synced_csv_name(camera, norm=True), data.normalised(),
                            decimals=8)
    return raw, norm


# --------------------------------------------------------------------------------------
# Audio
# --------------------------------------------------------------------------------------

def wav_name(start_isotime: str) -> str:
    """`<isotime>.wav`: the wav is named by the stamp of its first sample."""
    parse_isotime(start_isotime)
    return f"{start_isotime}.wav"


def write_wav(sample_dir: Path | str, audio: np.ndarray, start_isotime: str,
              sample_rate: int = WAV_SAMPLE_RATE) -> Path:
    """Write stereo audio [n, 2] (float in [-1, 1], clipped; or int16) as 16-bit PCM."""
    import soundfile as sf

    audio = np.asarray(audio)
    if audio.ndim != 2 or audio.shape[1] != WAV_CHANNELS:
        raise ValueError(f"audio must be stereo [n, 2], got shape {audio.shape}")
    if audio.dtype.kind == "f":
        if not np.isfinite(audio).all():
            raise ValueError("audio contains NaN or infinite samples")
        audio = np.clip(audio, -1.0, 1.0)
    elif audio.dtype != np.int16:
        raise ValueError(f"audio dtype {audio.dtype} not supported: use float or int16")
    path = Path(sample_dir) / wav_name(start_isotime)
    tmp = path.with_name(f"{TMP_PREFIX}{os.getpid()}-{path.name}")
    try:
        sf.write(tmp, audio, sample_rate, subtype="PCM_16", format="WAV")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def find_wav(sample_dir: Path | str) -> Path:
    """The sample's single `<isotime>.wav`."""
    sample_dir = Path(sample_dir)
    wavs = sorted(p for p in sample_dir.glob("*.wav") if not p.name.startswith("."))
    if len(wavs) != 1:
        raise EmilFormatError(f"{sample_dir}: expected exactly one <isotime>.wav, found {len(wavs)}")
    return wavs[0]


def read_wav(path: Path | str) -> tuple[np.ndarray, int]:
    """Audio as float32 [n, channels] in [-1, 1], and its sample rate."""
    import soundfile as sf

    try:
        audio, sr = sf.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise EmilFormatError(f"cannot read wav {path}: {exc}") from None
    return audio, int(sr)


@dataclass(frozen=True)
class WavInfo:
    frames: int
    sample_rate: int
    channels: int
    subtype: str

    @property
    def duration_s(self) -> float:
        return self.frames / self.sample_rate


def wav_info(path: Path | str) -> WavInfo:
    """Length, rate, channels and encoding of a wav without reading its samples."""
    import soundfile as sf

    try:
        info = sf.info(str(path))
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise EmilFormatError(f"cannot read wav {path}: {exc}") from None
    return WavInfo(int(info.frames), int(info.samplerate), int(info.channels), str(info.subtype))


def wav_start_isotime(path: Path | str) -> str:
    """The stamp a wav is named by (its first sample's time)."""
    stem = Path(path).stem
    parse_isotime(stem)
    return stem


def audio_offset_s(sample_dir: Path | str, camera: str = "right") -> float:
    """Seconds by which the wav starts before the camera's first frame (>= 0 in EMIL)."""
    sample_dir = Path(sample_dir)
    data = read_synced_csv(sample_dir / synced_csv_name(camera))
    if data.n_rows == 0:
        raise EmilFormatError(f"{sample_dir / synced_csv_name(camera)}: no rows")
    return seconds_between(wav_start_isotime(find_wav(sample_dir)), data.isotime[0])


# --------------------------------------------------------------------------------------
# Videos
# --------------------------------------------------------------------------------------

def write_video(path: Path | str, frames: np.ndarray, fps: float = FPS) -> Path:
    """Write RGB frames uint8 [N, H, W, 3] as an mp4v video, atomically; checks the file
    opens and reads back N frames. H and W must be even (mp4v drops an odd last row)."""
    import cv2

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be uint8 [N>0, H, W, 3] RGB, got {frames.dtype} {frames.shape}")
    n, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise ValueError(f"frame size {w}x{h} must have even width and height for mp4v")
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{os.getpid()}-{path.name}")
    try:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise EmilFormatError(f"OpenCV cannot open an mp4v writer for {path}")
        try:
            for frame in frames:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
        got = count_video_frames(tmp)
        if got != n:
            raise EmilFormatError(f"{path}: wrote {n} frames but {got} read back")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _open_capture(path: Path | str):
    import cv2

    if not Path(path).is_file():
        raise EmilFormatError(f"video {path} does not exist")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise EmilFormatError(f"OpenCV cannot open video {path}")
    return cap


def count_video_frames(path: Path | str) -> int:
    """Number of frames a video decodes to (counted, not taken from the header)."""
    cap = _open_capture(path)
    try:
        n = 0
        while cap.grab():
            n += 1
        return n
    finally:
        cap.release()


def read_video(path: Path | str, max_frames: int | None = None) -> np.ndarray:
    """Decoded frames as RGB uint8 [N, H, W, 3] (at most `max_frames`)."""
    import cv2

    cap = _open_capture(path)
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
    import cv2

    cap = _open_capture(path)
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


def table_crop(frame: np.ndarray, box: Sequence[int]) -> np.ndarray:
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


# --------------------------------------------------------------------------------------
# Sample database
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SampleRow:
    sample_number: int
    object_name: str
    action: str
    timecode: str


def db_path(corpus: Path | str) -> Path:
    return Path(corpus) / DB_FILE


def connect_db(corpus: Path | str) -> sqlite3.Connection:
    """Open (creating if needed) the corpus's multimodal_experiment.db."""
    conn = sqlite3.connect(db_path(corpus))
    conn.execute(
        "CREATE TABLE IF NOT EXISTS sample (sample_number INTEGER NOT NULL, "
        "object_name TEXT NOT NULL, action TEXT NOT NULL, timecode TEXT NOT NULL, "
        "UNIQUE (action, sample_number))")
    return conn


def insert_sample(corpus: Path | str, row: SampleRow) -> bool:
    """Record a complete sample; True if inserted, False if the same row was already there.
    The key is (action, sample_number); a different row under the same key is an error."""
    with closing(connect_db(corpus)) as conn, conn:
        existing = conn.execute(
            "SELECT sample_number, object_name, action, timecode FROM sample "
            "WHERE action = ? AND sample_number = ?", (row.action, row.sample_number)).fetchone()
        if existing is not None:
            if SampleRow(*existing) != row:
                raise ValueError(f"sample {row.action}/{row.sample_number} is already in "
                                 f"{DB_FILE} as {SampleRow(*existing)}, not {row}")
            return False
        conn.execute("INSERT INTO sample VALUES (?, ?, ?, ?)",
                     (row.sample_number, row.object_name, row.action, row.timecode))
        return True


def read_samples(corpus: Path | str) -> list[SampleRow]:
    """All rows of the sample table, by sample_number then action; [] without a db."""
    if not db_path(corpus).is_file():
        return []
    with closing(sqlite3.connect(db_path(corpus))) as conn:
        try:
            rows = conn.execute("SELECT sample_number, object_name, action, timecode FROM sample "
                                "ORDER BY sample_number, action").fetchall()
        except sqlite3.DatabaseError as exc:
            raise EmilFormatError(f"{db_path(corpus)}: {exc}") from None
    return [SampleRow(int(r[0]), r[1], r[2], r[3]) for r in rows]


def count_samples(corpus: Path | str) -> int:
    return len(read_samples(corpus))


# --------------------------------------------------------------------------------------
# Sample folders
# --------------------------------------------------------------------------------------

def sample_dir(corpus: Path | str, action: str, sample_number: int) -> Path:
    if sample_number < 0:
        raise ValueError(f"sample number must be >= 0, got {sample_number}")
    return Path(corpus) / action / str(int(sample_number))


def list_sample_dirs(corpus: Path | str) -> list[Path]:
    """Complete sample folders `<corpus>/<action>/<number>/`, by action then number
    ([] for a corpus folder that does not exist yet)."""
    corpus = Path(corpus)
    if not corpus.is_dir():
        return []
    out = []
    for action_dir in sorted(p for p in corpus.iterdir() if p.is_dir() and not p.name.startswith(".")):
        numbered = [p for p in action_dir.iterdir() if p.is_dir() and p.name.isdigit()]
        out.extend(sorted(numbered, key=lambda p: int(p.name)))
    return out


@contextmanager
def atomic_sample_dir(corpus: Path | str, action: str, sample_number: int) -> Iterator[Path]:
    """Write a sample into `<corpus>/<action>/.tmp-<n>-<pid>/`, renamed to
    `<corpus>/<action>/<n>/` when the block succeeds and removed when it raises.
    Insert the db row after the block (only complete samples are listed)."""
    final = sample_dir(corpus, action, sample_number)
    if final.exists():
        raise FileExistsError(f"sample folder {final} already exists")
    tmp = final.parent / f"{TMP_PREFIX}{int(sample_number)}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        yield tmp
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


_TMP_DIR_RE = re.compile(r"^\.tmp-(\d+)-(\d+)$")  # .tmp-<sample_number>-<pid>


def _pid_alive(pid: int) -> bool:
    """Whether a process runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def stale_tmp_dirs(corpus: Path | str) -> list[Path]:
    """Temporary sample folders left by a process that no longer runs (or by this one)."""
    corpus = Path(corpus)
    if not corpus.is_dir():
        return []
    out = []
    for tmp in sorted(corpus.glob(f"*/{TMP_PREFIX}*")):
        match = _TMP_DIR_RE.match(tmp.name)
        if tmp.is_dir() and match:
            pid = int(match.group(2))
            if pid == os.getpid() or not _pid_alive(pid):
                out.append(tmp)
    return out


def clean_stale_tmp(corpus: Path | str) -> list[Path]:
    """Remove stale temporary sample folders (call when resuming, before writing);
    returns the removed paths."""
    removed = stale_tmp_dirs(corpus)
    for tmp in removed:
        shutil.rmtree(tmp, ignore_errors=True)
    return removed


# --------------------------------------------------------------------------------------
# Files written atomically; deterministic npz
# --------------------------------------------------------------------------------------

def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{TMP_PREFIX}{os.getpid()}-{path.name}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_npz(path: Path | str, arrays: Mapping[str, np.ndarray]) -> Path:
    """An uncompressed .npz (np.load reads it) whose bytes depend only on the arrays
    (fixed zip timestamps, sorted keys), written atomically."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arrays[key]),
                                          allow_pickle=False)
    path = Path(path)
    _atomic_write_bytes(path, buf.getvalue())
    return path


# --------------------------------------------------------------------------------------
# Per-sample features
# --------------------------------------------------------------------------------------

def check_features(arrays: Mapping[str, np.ndarray]) -> int:
    """Validate a features mapping (known keys, [T, dim] float, finite, one T); returns T."""
    unknown = sorted(set(arrays) - set(FEATURE_DIMS))
    missing = [k for k in REQUIRED_FEATURE_KEYS if k not in arrays]
    if unknown or missing:
        raise ValueError(f"features keys: unknown {unknown}, missing {missing}; allowed are "
                         f"{', '.join(FEATURE_DIMS)}")
    lengths = set()
    for key, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.ndim != 2 or arr.shape[1] != FEATURE_DIMS[key] or arr.dtype.kind != "f":
            raise ValueError(f"feature {key!r} must be float [T, {FEATURE_DIMS[key]}], "
                             f"got {arr.dtype} {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"feature {key!r} contains NaN or infinite values")
        lengths.add(arr.shape[0])
    if len(lengths) != 1:
        raise ValueError(f"features have different row counts {sorted(lengths)}")
    return lengths.pop()


def write_features(sample_dir: Path | str, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write `features.npz` (float32, keys of FEATURE_DIMS) after checking it."""
    check_features(arrays)
    return write_npz(Path(sample_dir) / FEATURES_FILE,
                     {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()})


def read_features(sample_dir: Path | str) -> dict[str, np.ndarray]:
    path = Path(sample_dir) / FEATURES_FILE
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise EmilFormatError(f"cannot read {path}: {exc}") from None


# --------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------

def sha256_file(path: Path | str, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def file_checksums(sample_dir: Path | str) -> dict[str, str]:
    """sha256 of every file in a sample folder (relative posix paths, sorted), except the
    manifest itself and hidden temporary files."""
    sample_dir = Path(sample_dir)
    out = {}
    for path in sorted(p for p in sample_dir.rglob("*") if p.is_file()):
        rel = path.relative_to(sample_dir).as_posix()
        if rel == MANIFEST_FILE or any(part.startswith(".") for part in Path(rel).parts):
            continue
        out[rel] = sha256_file(path)
    return out


def sample_metadata(sample_number: int, action: str, object_name: str, **extra) -> dict:
    """Manifest metadata of a sample: its address, label words, text and phonemes, plus
    whatever the collector adds (seed, trial, object properties, ...; JSON-serialisable)."""
    words = label_words(action, object_name)
    return {"sample_number": int(sample_number), "action": action, "object_name": object_name,
            "label": label_text(words), "words": words, "phonemes": phonemes(words), **extra}


def write_manifest(sample_dir: Path | str, metadata: Mapping) -> Path:
    """Write manifest.json: format_version, the metadata, and `files` (file_checksums).
    Call it last, after every other file of the sample is written."""
    sample_dir = Path(sample_dir)
    meta = {k: v for k, v in dict(metadata).items() if k not in ("files", "format_version")}
    doc = {"format_version": MANIFEST_VERSION, **meta, "files": file_checksums(sample_dir)}
    path = sample_dir / MANIFEST_FILE
    _atomic_write_bytes(path, (json.dumps(doc, indent=1, sort_keys=False) + "\n").encode("utf-8"))
    return path


def read_manifest(sample_dir: Path | str) -> dict:
    path = Path(sample_dir) / MANIFEST_FILE
    try:
        doc = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise EmilFormatError(f"cannot read {path}: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("files"), dict):
        raise EmilFormatError(f"{path}: expected an object with a 'files' mapping")
    return doc


def refresh_manifest(sample_dir: Path | str) -> Path:
    """Recompute the checksums of a sample whose files changed (e.g. `vi` added)."""
    return write_manifest(sample_dir, read_manifest(sample_dir))


# --------------------------------------------------------------------------------------
# Whole sample
# --------------------------------------------------------------------------------------

@dataclass
class EmilSample:
    """A sample folder read back: manifest, both cameras' synced data and the wav path."""

    path: Path
    manifest: dict
    cameras: dict[str, SyncedData] = field(default_factory=dict)
    wav: Path | None = None

    @property
    def sample_id(self) -> str:
        return f"{self.manifest['action']}/{self.manifest['sample_number']}"


def read_sample(path: Path | str) -> EmilSample:
    """Read a sample folder's manifest, synced CSVs (raw) and locate its wav."""
    path = Path(path)
    return EmilSample(path, read_manifest(path),
                      {c: read_synced_csv(path / synced_csv_name(c)) for c in CAMERAS},
                      find_wav(path))


def write_sample(corpus: Path | str, sample_number: int, action: str, object_name: str,
                 cameras: Mapping[str, SyncedData], audio: np.ndarray, audio_start_isotime: str,
                 videos: Mapping[str, np.ndarray], table_box: Sequence[int] | None = None,
                 features: Mapping[str, np.ndarray] | None = None,
                 metadata: Mapping | None = None, sample_rate: int = WAV_SAMPLE_RATE,
                 fps: float = FPS) -> Path:
    """Write one complete sample atomically and record it in the db.

    cameras/videos: {'left': ..., 'right': ...} synced rows and RGB frames [N, H, W, 3];
    audio [n, 2] starting at `audio_start_isotime` (also the db timecode); table_box adds the
    `*_table.mp4` crops; features (see FEATURE_DIMS) become features.npz; metadata is added
    to the manifest (seed, trial, ...). Returns the final sample folder."""
    if set(cameras) != set(CAMERAS) or set(videos) != set(CAMERAS):
        raise ValueError(f"cameras and videos need exactly the keys {CAMERAS}, got "
                         f"{sorted(cameras)} and {sorted(videos)}")
    meta = sample_metadata(sample_number, action, object_name,
                           timecode=audio_start_isotime, **dict(metadata or {}))
    with atomic_sample_dir(corpus, action, sample_number) as tmp:
        for cam in CAMERAS:
            write_camera_csvs(tmp, cam, cameras[cam])
            write_video(tmp / video_name(cam, "full"), videos[cam], fps)
            if table_box is not None:
                write_video(tmp / video_name(cam, "table"),
                            np.ascontiguousarray(table_crop(videos[cam], table_box)), fps)
        write_wav(tmp, audio, audio_start_isotime, sample_rate)
        if features is not None:
            write_features(tmp, features)
        write_manifest(tmp, meta)
    insert_sample(corpus, SampleRow(int(sample_number), object_name, action, audio_start_isotime))
    return sample_dir(corpus, action, sample_number)
