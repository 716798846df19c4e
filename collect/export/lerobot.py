"""A corpus as a LeRobot v3.0 dataset (``python -m collect export --format lerobot``; needs pyarrow
and pandas, from the ``hf`` extra; the ``lerobot`` package is not used): one episode per sample,
one row per right-eye frame (30 fps)::

    OUT/meta/info.json                       codebase_version v3.0, the features, the path templates
    OUT/meta/stats.json                      per feature: min, max, mean, std, count, q01 ... q99
    OUT/meta/tasks.parquet                   task (the sample's label) -> task_index
    OUT/meta/episodes/chunk-000/file-000.parquet   per episode: length, file indices, index ranges,
                                             video and audio timestamps, stats/<feature>/<stat>
    OUT/data/chunk-CCC/file-FFF.parquet      the frames, episodes concatenated
    OUT/videos/<key>/chunk-CCC/file-FFF.mp4  the eye and teacher videos, episodes concatenated
    OUT/audio/<key>/chunk-CCC/file-FFF.flac  the stereo audio (experimental: LeRobot PR #2824's layout)
    OUT/README.md                            the dataset card

What each feature holds is in FEATURE_DOCS (and the card). Decisions, also in the card:
``action`` is the next frame's motor positions (a sample stores no commanded targets); the
packed streams (MFCC, the sensorimotor stream, the vision PCA) are already one row per right-eye
frame; the audio of each episode starts ``start_time_s`` (the corpus's smallest audio lead,
0.5 s) before its first frame; the videos are re-encoded (OpenCV's mp4v, MPEG-4 part 2: the
only fast encoder OpenCV has here) and a video whose frame count differs from its CSV rows stops
the export (EmilFormatError). Written into a temporary folder beside OUT, renamed when complete.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import soundfile as sf

from collect import atomic, layout
from collect.corpus.corpus_manifest import read_corpus_manifest
from collect.corpus.info import corpus_info, format_info
from collect.corpus.packing import sample_rows
from collect.errors import EmilFormatError
from collect.export import hugging_face
from collect.export.hugging_face import LICENSE_FILE, ExportError, _stream_settings, check_export
from collect.export.lerobot_stats import CountStats, image_stats, sample_indices, to_json, vector_stats
from collect.extras import require
from collect.plan.corpus_plan import PlanError
from collect.sample import motor_columns, sample_manifest, synced_csv, wav_file
from collect.sample.video_file import iter_video_batches
from nico_sim.rates import FPS as _FPS

FORMAT = "lerobot"
FORMATS: tuple[str, ...] = (*hugging_face.FORMATS, FORMAT)
CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "nico"
FPS = int(round(_FPS))
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's defaults; a file is closed before it would pass them
VIDEO_FILES_SIZE_IN_MB = 200
AUDIO_FILES_SIZE_IN_MB = 100  # PR #2824's default (measured on the uncompressed samples)
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
AUDIO_PATH = "audio/{audio_key}/" + CHUNK_FILE + ".flac"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
TASKS_PATH = "meta/tasks.parquet"
VIDEO_CODEC = ("mp4v", "mpeg4", "yuv420p")  # OpenCV fourcc, FFmpeg codec name, pixel format
AUDIO_KEY = "observation.audio.ears"
AUDIO_FEATURES = "audio_features"  # info.json: the audio feature, kept out of `features` (see export_lerobot)
AUDIO_FORMAT, AUDIO_SUBTYPE, AUDIO_CODEC = "FLAC", "PCM_16", "flac"
VIDEO_SOURCES: dict[str, str] = {  # video feature -> the sample's file
    "observation.images.left_eye": layout.video_name("left"),
    "observation.images.right_eye": layout.video_name("right"),
    "observation.images.teacher": layout.TEACHER_VIDEO,
}
OPTIONAL_VIDEOS = ("observation.images.teacher",)  # kept only when every sample has it

FEATURE_DOCS: dict[str, str] = {
    "observation.state": "[20] the 10 motors' positions (degrees, motor side) then currents (mA; SR-SEED56: raw "
                         "load units), right_cam_synced_data.csv",
    "action": "[10] the next frame's motor positions (no commanded targets are recorded; the last frame repeats "
              "its own)",
    "observation.touch": "[3] the fingertip sensor's reading attached to the frame (touch_x, touch_y, touch_z)",
    "observation.mfcc": "[13] MFCC of the mono mix, 60 ms window centred on the frame's stamp (features.npz mfcc, "
                        "the packed `au`)",
    "observation.sensorimotor": "[16] the 8 arm/hand motors' positions and currents in [0, 1] (the packed `sm`, "
                                "as the corpus's --packed-sm chose)",
    "observation.vision_pca": "[19] VGG16 fc6 of the right eye's view on the corpus PCA (features.npz vi; only "
                              "with visual features)",
    "observation.images.left_eye": "the left eye (left_cam_vision_full.mp4)",
    "observation.images.right_eye": "the right eye (right_cam_vision_full.mp4)",
    "observation.images.teacher": "the caregiver's camera (teacher_cam_vision_full.mp4; only when every sample "
                                  "has it)",
    AUDIO_KEY: "experimental: the stereo 48 kHz ear microphones, FLAC, from start_time_s before the first frame "
               "to the end of the last",
    "timestamp": "frame_index / fps, seconds", "frame_index": "frame in the episode",
    "episode_index": "episode (sample, in the corpus's action/number order)", "index": "frame in the dataset",
    "task_index": "the sample's label in meta/tasks.parquet",
}


class _Fail(EmilFormatError):
    """A corpus that cannot become a LeRobot dataset (one line)."""


@dataclass(frozen=True)
class LeRobotSummary:
    out: Path
    episodes: int
    frames: int
    bytes: int
    seconds: float

    def line(self) -> str:
        return (f"exported {self.episodes} episodes ({self.frames} frames) to {self.out} as a LeRobot "
                f"{CODEBASE_VERSION} dataset ({self.bytes / 1e6:.1f} MB, {self.seconds:.1f} s)")


def check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise ExportError(f"unknown --format {fmt!r}: allowed are {', '.join(FORMATS)}")


def check_lerobot_export(corpus: Path | str, out: Path | str, fmt: str = FORMAT) -> list[Path]:
    """Validate an export's input before any work (the format, then hf's checks of the corpus and
    --out); returns the sample folders."""
    check_format(fmt)
    return check_export(corpus, out)


def _next_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    file += 1
    return (chunk + 1, 0) if file >= chunks_size else (chunk, file)


# --- the frames -------------------------------------------------------------------------------------

@dataclass
class _Columns:
    """The frame features: name -> (dtype, names); the order of the data files' columns."""

    spec: dict[str, tuple[str, list[str] | None]]

    @classmethod
    def make(cls, with_vi: bool) -> "_Columns":
        pos, cur = list(motor_columns.POSITION_COLUMNS), list(motor_columns.CURRENT_COLUMNS)
        arm = motor_columns.ARM_MOTORS
        spec = {
            "index": ("int64", None), "episode_index": ("int64", None), "frame_index": ("int64", None),
            "timestamp": ("float32", None), "task_index": ("int64", None),
            "observation.state": ("float32", pos + cur), "action": ("float32", pos),
            "observation.touch": ("float32", list(motor_columns.CSV_COLUMNS[-3:])),
            "observation.mfcc": ("float32", [f"mfcc_{i}" for i in range(13)]),
            "observation.sensorimotor": ("float32", [f"{m}_pos_norm" for m in arm] + [f"{m}_cur_norm" for m in arm]),
            "observation.vision_pca": ("float32", [f"pc_{i}" for i in range(19)]),
        }
        if not with_vi:
            del spec["observation.vision_pca"]
        return cls(spec)

    def features(self) -> dict[str, dict]:
        return {k: {"dtype": dt, "shape": [len(names) if names else 1], "names": names}
                for k, (dt, names) in self.spec.items()}

    def table(self, pa, arrays: dict[str, np.ndarray]):
        cols = {}
        for k, (dt, names) in self.spec.items():
            a = np.ascontiguousarray(arrays[k], dtype=dt)
            if names is None:
                cols[k] = pa.array(a)
            else:
                cols[k] = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1)), len(names))
        return pa.table(cols)


def _episode_frames(sample_dir: Path, streams: dict, episode: int, task: int, start: int) -> dict[str, np.ndarray]:
    """One episode's frame columns (right_cam_synced_data.csv is the frame clock)."""
    right = synced_csv.read_synced_csv(sample_dir / layout.synced_csv_name("right"))
    left = synced_csv.read_synced_csv(sample_dir / layout.synced_csv_name("left"))
    n = right.n_rows
    if n < 2:
        raise _Fail(f"{sample_dir}: {n} frames in {layout.synced_csv_name('right')}: an episode needs at least 2")
    if left.n_rows != n:
        raise _Fail(f"{sample_dir}: {left.n_rows} rows in {layout.synced_csv_name('left')} but {n} in "
                    f"{layout.synced_csv_name('right')}")
    for key, value in streams.items():
        if len(value) != n:
            raise _Fail(f"{sample_dir}: features.npz stream {key!r} has {len(value)} rows, the CSV {n}")
    frame = np.arange(n, dtype=np.int64)
    cols = {
        "index": start + frame, "episode_index": np.full(n, episode, np.int64), "frame_index": frame,
        "timestamp": (frame / FPS).astype(np.float32), "task_index": np.full(n, task, np.int64),
        "observation.state": np.hstack([right.positions, right.currents]),
        "action": np.vstack([right.positions[1:], right.positions[-1:]]),
        "observation.touch": right.touch_xyz, "observation.mfcc": streams["au"],
        "observation.sensorimotor": streams["sm"],
    }
    if "vi" in streams:
        cols["observation.vision_pca"] = streams["vi"]
    return cols


class _DataFiles:
    """data/chunk-CCC/file-FFF.parquet, one row group per episode; a file is closed before the
    episode that would take it past `limit_mb` (uncompressed bytes)."""

    def __init__(self, pa, pq, root: Path, limit_mb: float, chunks_size: int):
        self.pa, self.pq, self.root, self.limit, self.chunks_size = pa, pq, root, limit_mb * 1e6, chunks_size
        self.index, self.writer, self.bytes, self.paths = (0, 0), None, 0, []

    def add(self, table) -> tuple[int, int]:
        if self.writer is not None and self.bytes + table.nbytes > self.limit:
            self.close()
            self.index = _next_file(*self.index, self.chunks_size)
        if self.writer is None:
            path = self.root / DATA_PATH.format(chunk_index=self.index[0], file_index=self.index[1])
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer, self.bytes = self.pq.ParquetWriter(str(path), table.schema), 0
            self.paths.append(path)
        self.writer.write_table(table)
        self.bytes += table.nbytes
        return self.index

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


# --- videos and audio -------------------------------------------------------------------------------

class _VideoFiles:
    """One video feature's files, episodes concatenated at FPS; a file is closed before the episode
    that would take it past `limit_mb` (estimated from the samples' own mp4 sizes)."""

    def __init__(self, root: Path, key: str, limit_mb: float, chunks_size: int):
        self.root, self.key, self.limit, self.chunks_size = root, key, limit_mb * 1e6, chunks_size
        self.index, self.writer, self.frames, self.bytes, self.shape = (0, 0), None, 0, 0, None
        self.counts = CountStats(3, 0, 255, 255.0)

    def add_episode(self, video: Path, n_rows: int) -> dict:
        """Append a sample's video; returns the episode's videos/<key>/... columns and its stats."""
        size = video.stat().st_size if video.is_file() else 0
        if self.writer is not None and self.bytes + size > self.limit:
            self.close()
            self.index, self.frames, self.bytes = _next_file(*self.index, self.chunks_size), 0, 0
        keep = set(sample_indices(n_rows).tolist())
        counts = CountStats(3, 0, 255, 255.0)
        start, n = self.frames, 0
        try:
            for batch in iter_video_batches(video):
                if self.shape is None:
                    self.shape = batch.shape[1:3]
                if batch.shape[1:3] != self.shape:
                    raise _Fail(f"{video}: frames of {batch.shape[2]}x{batch.shape[1]} pixels, but earlier episodes' "
                                f"{self.shape[1]}x{self.shape[0]}: a LeRobot video feature has one size")
                for frame in batch:
                    if n in keep:
                        counts.add(frame, 1)
                    if n < n_rows:
                        self._write(frame)
                    n += 1
        except EmilFormatError as exc:
            raise _Fail(str(exc)) from None
        if n != n_rows:
            raise _Fail(f"{video}: {n} frames but {n_rows} rows in {layout.synced_csv_name('right')}: a LeRobot "
                        "episode needs one frame per row (python -m collect verify checks this)")
        self.bytes += size
        self.counts.merge(counts)
        prefix = f"videos/{self.key}/"
        return {prefix + "chunk_index": self.index[0], prefix + "file_index": self.index[1],
                prefix + "from_timestamp": start / FPS, prefix + "to_timestamp": self.frames / FPS,
                "stats": image_stats(counts)}

    def _write(self, frame: np.ndarray) -> None:
        if self.writer is None:
            path = self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=self.index[0],
                                                 file_index=self.index[1])
            path.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*VIDEO_CODEC[0]), float(FPS), (w, h))
            if not self.writer.isOpened():
                raise _Fail(f"OpenCV cannot open an {VIDEO_CODEC[0]} writer for {path}")
        self.writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None

    def info(self) -> dict:
        h, w = self.shape
        return {"dtype": "video", "shape": [int(h), int(w), 3], "names": ["height", "width", "channels"],
                "info": {"video.height": int(h), "video.width": int(w), "video.codec": VIDEO_CODEC[1],
                         "video.pix_fmt": VIDEO_CODEC[2], "video.is_depth_map": False, "video.fps": FPS,
                         "video.channels": 3, "has_audio": False}}


class _AudioFiles:
    """The audio feature's files (PR #2824's layout, FLAC): each episode from `lead` samples before
    its first frame to the end of its last frame, episodes concatenated."""

    def __init__(self, root: Path, key: str, lead: int, limit_mb: float, chunks_size: int):
        self.root, self.key, self.lead, self.limit, self.chunks_size = root, key, lead, limit_mb * 1e6, chunks_size
        self.rate, self.channels = wav_file.WAV_SAMPLE_RATE, wav_file.WAV_CHANNELS
        self.per_frame = self.rate // FPS
        self.index, self.file, self.samples = (0, 0), None, 0
        self.counts = CountStats(self.channels, -32768, 32767, 32768.0)

    def add_episode(self, sample_dir: Path, n_rows: int, lead_s: float) -> dict:
        wav = wav_file.find_wav(sample_dir)
        try:
            audio, rate = sf.read(str(wav), dtype="int16", always_2d=True)
        except (RuntimeError, sf.LibsndfileError) as exc:
            raise _Fail(f"cannot read wav {wav}: {exc}") from None
        if rate != self.rate or audio.shape[1] != self.channels:
            raise _Fail(f"{wav}: {audio.shape[1]} channels at {rate} Hz, expected {self.channels} at {self.rate} Hz")
        first = int(round(lead_s * self.rate)) - self.lead  # the wav's sample at the export's episode start
        n = self.lead + n_rows * self.per_frame
        part = np.zeros((n, self.channels), dtype=np.int16)  # silence where the wav does not reach
        src0, src1 = max(first, 0), min(first + n, len(audio))
        if src1 > src0:
            part[src0 - first:src1 - first] = audio[src0:src1]
        if self.file is not None and (self.samples + n) * self.channels * 2 > self.limit:
            self.close()
            self.index = _next_file(*self.index, self.chunks_size)
        if self.file is None:
            path = self.root / AUDIO_PATH.format(audio_key=self.key, chunk_index=self.index[0],
                                                 file_index=self.index[1])
            path.parent.mkdir(parents=True, exist_ok=True)
            self.file = sf.SoundFile(str(path), "w", samplerate=self.rate, channels=self.channels,
                                     format=AUDIO_FORMAT, subtype=AUDIO_SUBTYPE)
            self.samples = 0
        start = self.samples
        self.file.write(part)
        self.samples += n
        counts = CountStats(self.channels, -32768, 32767, 32768.0)
        counts.add(part, n)
        self.counts.merge(counts)
        prefix = f"audio/{self.key}/"
        return {prefix + "chunk_index": self.index[0], prefix + "file_index": self.index[1],
                prefix + "from_timestamp": start / self.rate, prefix + "to_timestamp": self.samples / self.rate,
                "stats": counts.stats()}

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None

    def info(self) -> dict:
        return {"dtype": "audio", "shape": [self.channels], "names": ["channels"],
                "info": {"sample_rate": self.rate, "audio.channels": self.channels, "audio.codec": AUDIO_CODEC,
                         "audio.sample_rate": self.rate, "audio.bit_depth": 16, "audio.channel_layout": "stereo",
                         "has_audio": True, "start_time_s": self.lead / self.rate}}


# --- the whole export -------------------------------------------------------------------------------

@dataclass
class _Plan:
    dirs: list[Path]
    manifests: list[dict]
    sm_key: str
    with_vi: bool
    video_keys: list[str]
    tasks: list[str] = field(default_factory=list)
    task_of: list[int] = field(default_factory=list)
    leads: list[float] = field(default_factory=list)


def _plan(corpus: Path, dirs: list[Path]) -> _Plan:
    sm_key, with_vi = _stream_settings(corpus, dirs)
    videos = [k for k, name in VIDEO_SOURCES.items()
              if k not in OPTIONAL_VIDEOS or all((d / name).is_file() for d in dirs)]
    plan = _Plan(dirs, [sample_manifest.read_manifest(d) for d in dirs], sm_key, with_vi, videos)
    for d, m in zip(dirs, plan.manifests):
        if m["label"] not in plan.tasks:
            plan.tasks.append(m["label"])
        plan.task_of.append(plan.tasks.index(m["label"]))
        plan.leads.append(wav_file.audio_offset_s(d))
    return plan


def _stat_columns(feature: str, stats: dict[str, np.ndarray]) -> dict[str, list]:
    return {f"stats/{feature}/{k}": v for k, v in to_json(stats).items()}


def _write_tasks(pd, tasks: list[str], path: Path) -> None:
    pd.DataFrame({"task_index": np.arange(len(tasks), dtype=np.int64)},
                 index=pd.Index(tasks, name="task")).to_parquet(path)


def dataset_card(corpus: Path, info: dict, plan: _Plan) -> str:
    """README.md of the export: what it holds, how it was made, the licences, what LeRobot cannot do."""
    try:
        summary = format_info(corpus_info(corpus))
    except PlanError:  # sample folders without a corpus's db, settings or manifest
        summary = f"{len(plan.dirs)} sample folders; no corpus manifest, settings or {layout.DB_FILE}"
    settings = (read_corpus_manifest(corpus) or {}).get("settings")
    wordnet = files("collect").joinpath("data", LICENSE_FILE).read_text("utf-8")
    feats = {**info["features"], **info.get(AUDIO_FEATURES, {})}
    rows = "\n".join(f"| `{k}` | {ft['dtype']} {ft['shape']} | {FEATURE_DOCS.get(k, '')} |" for k, ft in feats.items())
    lead = feats[AUDIO_KEY]["info"]["start_time_s"]
    return f"""---
license: other
license_name: mit-and-wordnet
task_categories:
- robotics
tags:
- LeRobot
- NICO
- EMIL
- simulation
configs:
- config_name: default
  data_files: data/*/*.parquet
---
# NICO-EMIL-sim corpus as a LeRobot {CODEBASE_VERSION} dataset

{info['total_episodes']} episodes (one per corpus sample), {info['total_frames']} frames at {FPS} fps,
{info['total_tasks']} tasks (the caregiver's labels, such as "push big yellow die"). Recorded by the
NICO-EMIL-sim simulation (`python -m collect run`, a PyBullet NICO-like robot at a child's table)
and written by `python -m collect export CORPUS --format lerobot --out DIR` without the `lerobot`
package (pyarrow, OpenCV and soundfile).

```python
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/nico-emil-sim", root="DIR")  # DIR: this folder
```

Without `lerobot`: `datasets.load_dataset("parquet", data_files="DIR/data/*/*.parquet", split="train")`.

## Features

| feature | dtype, shape | content |
|---|---|---|
{rows}

Stats (`meta/stats.json`, the episodes' `stats/...` columns) are exact: numpy over every row for
numeric features, exact pixel counts of about n^0.75 evenly spaced frames per episode (LeRobot's
sampling; the frames before re-encoding, as LeRobot computes them) for videos, every sample for audio.

## How the corpus was mapped

- **action**: the recording stores no commanded joint targets, so `action[t]` is the measured
  motor positions of frame t+1 (the last frame repeats its own): a next-state target, not the servo
  commands.
- **Alignment**: a row is a right-eye frame of `right_cam_synced_data.csv`; the left eye's CSV and
  `features.npz` have one row per frame too (the export refuses a sample where they do not). The MFCC
  window is centred on the frame's stamp; the vision PCA is of that frame.
- **Videos** are decoded and re-encoded into one file per chunk with OpenCV's `mp4v` (MPEG-4 part 2,
  yuv420p, one more lossy generation); a video with a different frame count than its CSV stops the export.
- **Audio (experimental)**: `{AUDIO_KEY}` follows LeRobot PR #2824 ("audio and high frequency data"),
  not merged: `audio_path` and `audio_files_size_in_mb` in `info.json`, `audio/...` columns in the
  episodes, its stats in `meta/stats.json`. The feature itself is described under `info.json`'s
  `{AUDIO_FEATURES}`, not `features`: released LeRobot fails to load a dataset with a feature of dtype
  `audio`; to read it with the PR's branch, move that entry into `features`. No AAC encoder was
  available, so the files are FLAC (16-bit, lossless) at the PR's paths with `.flac` instead of `.m4a`. Each episode's audio starts `start_time_s` = {lead} s before its first
  frame (the wav's own lead is trimmed to that) and ends with its last frame.

## What a LeRobot user cannot do with it

- Released `lerobot` does not read the audio (it warns about the unknown `audio_*` fields of
  `info.json`); PR #2824's branch reads it only after the move above, and expects `.m4a`/AAC by default.
- `nico` is not a LeRobot robot: no `lerobot-record`, replay, teleoperation or deployment on hardware,
  and the simulation is not a LeRobot/gym environment, so `lerobot-eval` cannot run policies in it.
- `action` is not the commanded targets (see above); relative-action or delta-timestamp setups get
  the next measured positions.
- The videos are MPEG-4 part 2, not LeRobot's AV1/H.264 defaults: decoding through torchcodec or
  PyAV works; tools that assume AV1 encoding parameters do not apply.
- It is not on the Hub: pushing it needs a `{CODEBASE_VERSION}` tag on the repository.

## The corpus (manifest summary)

```
{summary}
```

Settings:

```json
{json.dumps(settings, indent=1)}
```

## Licences

The recordings are generated by NICO-EMIL-sim (MIT licence). The teacher-data synonyms in the
corpus vocabulary come from WordNet 3.0, under this licence:

```
{wordnet.rstrip()}
```
"""


def _folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def export_lerobot(corpus: Path | str, out: Path | str, progress: Callable[[str], None] | None = None,
                   data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
                   video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
                   audio_files_size_in_mb: float = AUDIO_FILES_SIZE_IN_MB,
                   chunks_size: int = CHUNKS_SIZE, audio_in_features: bool = False) -> LeRobotSummary:
    """Export a corpus into a new folder `out` (see the module docstring). The audio feature is
    described under info.json's AUDIO_FEATURES key, which released LeRobot ignores; with
    `audio_in_features` it is in `features`, as PR #2824 reads it (and released LeRobot fails to load).
    Raises ExportError for bad input, EmilFormatError for a sample that cannot become an episode,
    MissingExtra without pyarrow or pandas."""
    t0 = time.perf_counter()
    corpus, out = Path(corpus), Path(out)
    dirs = check_lerobot_export(corpus, out)
    pa = require("pyarrow", "pyarrow", "hf")
    pq = require("pyarrow.parquet", "pyarrow", "hf")
    pd = require("pandas", "pandas", "hf")
    plan = _plan(corpus, dirs)
    columns = _Columns.make(plan.with_vi)
    lead = max(0, int(round(min(plan.leads) * wav_file.WAV_SAMPLE_RATE)))
    with atomic.atomic_dir(out) as tmp:
        data = _DataFiles(pa, pq, tmp, data_files_size_in_mb, chunks_size)
        videos = {k: _VideoFiles(tmp, k, video_files_size_in_mb, chunks_size) for k in plan.video_keys}
        audio = _AudioFiles(tmp, AUDIO_KEY, lead, audio_files_size_in_mb, chunks_size)
        episodes, frames = [], {k: [] for k in columns.spec}
        try:
            for ep, (d, m) in enumerate(zip(dirs, plan.manifests)):
                streams = sample_rows([d], plan.sm_key, plan.with_vi)[0]["streams"]
                cols = _episode_frames(d, streams, ep, plan.task_of[ep], sum(e["length"] for e in episodes))
                n = len(cols["index"])
                chunk, file = data.add(columns.table(pa, cols))
                record = {"episode_index": ep, "tasks": [m["label"]], "length": n,
                          "data/chunk_index": chunk, "data/file_index": file,
                          "dataset_from_index": int(cols["index"][0]), "dataset_to_index": int(cols["index"][-1]) + 1}
                stats = {}
                for k, v in cols.items():
                    frames[k].append(np.asarray(v, dtype=columns.spec[k][0]))
                    stats[k] = vector_stats(frames[k][-1])
                for k, video in videos.items():
                    got = video.add_episode(d / VIDEO_SOURCES[k], n)
                    stats[k] = got.pop("stats")
                    record.update(got)
                got = audio.add_episode(d, n, plan.leads[ep])
                stats[AUDIO_KEY] = got.pop("stats")
                record.update(got)
                for k, s in stats.items():
                    record.update(_stat_columns(k, s))
                record.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                               "sample_id": f"{m['action']}/{m['sample_number']}"})
                episodes.append(record)
                if progress:
                    progress(f"{ep + 1}/{len(dirs)} {record['sample_id']} ({n} frames)")
        finally:
            data.close()
            audio.close()
            for video in videos.values():
                video.close()
        total = sum(e["length"] for e in episodes)
        features = columns.features()
        features.update({k: v.info() for k, v in videos.items()})
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": len(episodes),
            "total_frames": total, "total_tasks": len(plan.tasks), "chunks_size": chunks_size,
            "data_files_size_in_mb": data_files_size_in_mb, "video_files_size_in_mb": video_files_size_in_mb,
            "audio_files_size_in_mb": audio_files_size_in_mb, "fps": FPS, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH, "audio_path": AUDIO_PATH, "features": features,
        }
        if audio_in_features:
            features[AUDIO_KEY] = audio.info()
        else:  # released LeRobot cannot load a feature of dtype "audio"
            info[AUDIO_FEATURES] = {AUDIO_KEY: audio.info()}
        stats = {k: to_json(vector_stats(np.concatenate(v))) for k, v in frames.items()}
        stats.update({k: to_json(image_stats(v.counts)) for k, v in videos.items()})
        stats[AUDIO_KEY] = to_json(audio.counts.stats())
        meta = tmp / "meta"
        (meta / "episodes").mkdir(parents=True)
        (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n", "utf-8")
        (meta / "stats.json").write_text(json.dumps(stats, indent=4) + "\n", "utf-8")
        _write_tasks(pd, plan.tasks, tmp / TASKS_PATH)
        path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True)
        pq.write_table(pa.Table.from_pylist(episodes), str(path))
        (tmp / "README.md").write_text(dataset_card(corpus, info, plan), "utf-8")
    return LeRobotSummary(out, len(episodes), total, _folder_bytes(out), time.perf_counter() - t0)
