"""`python -m collect export --format lerobot`: the LeRobot v3.0 dataset read back by a small reader of
the layout written here (not the writer's helpers) agrees with the corpus files: frames, episode
ranges, timestamps, videos, audio, stats and tasks; it loads with `datasets`; bad input leaves
nothing behind."""
from __future__ import annotations

import csv
import json
import shutil
from datetime import datetime
from pathlib import Path

import cv2
import datasets
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import soundfile as sf

from collect.cli import main

FPS = 30
STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
VIDEOS = {"observation.images.left_eye": "left_cam_vision_full.mp4",
          "observation.images.right_eye": "right_cam_vision_full.mp4",
          "observation.images.teacher": "teacher_cam_vision_full.mp4"}
AUDIO = "observation.audio.ears"


# --- an independent reader of the v3.0 layout ------------------------------------------------------

class Dataset:
    def __init__(self, root: Path):
        self.root = root
        self.info = json.loads((root / "meta/info.json").read_text())
        self.stats = json.loads((root / "meta/stats.json").read_text())
        self.tasks = pd.read_parquet(root / "meta/tasks.parquet")
        self.episodes = pq.read_table([str(p) for p in sorted(root.glob("meta/episodes/*/*.parquet"))]).to_pylist()
        self.data_files = sorted(root.glob("data/*/*.parquet"))
        self.data = pq.read_table([str(p) for p in self.data_files]).to_pydict()
        self.split = False

    def column(self, key: str, rows=slice(None)) -> np.ndarray:
        return np.asarray(self.data[key][rows], dtype=np.float64)

    def data_file(self, ep: dict) -> Path:
        return self.root / self.info["data_path"].format(chunk_index=ep["data/chunk_index"],
                                                         file_index=ep["data/file_index"])

    def media_file(self, kind: str, key: str, ep: dict) -> Path:
        template = self.info["video_path" if kind == "videos" else "audio_path"]
        name = "video_key" if kind == "videos" else "audio_key"
        return self.root / template.format(**{name: key}, chunk_index=ep[f"{kind}/{key}/chunk_index"],
                                           file_index=ep[f"{kind}/{key}/file_index"])

    def sample_dir(self, corpus: Path, ep: dict) -> Path:
        return corpus / ep["sample_id"]


def csv_rows(path: Path) -> tuple[list[str], np.ndarray, list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r[:20]] for r in rows[1:]]), rows[1:]


def decode(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    cap.release()
    return np.stack(frames)


def numpy_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    x = x.reshape(len(x), -1)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0), "count": [len(x)]}
    out.update({k: np.quantile(x, q, axis=0) for k, q in QUANTILES.items()})
    return out


def stamp(s: str) -> datetime:
    return datetime.strptime(s, "%Y-%m-%dT%H:%M:%S.%f")


# --- exports ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def exported(tiny_corpus, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "dataset"
    assert main(["export", str(tiny_corpus), "--format", "lerobot", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def split_export(tiny_corpus, tmp_path_factory) -> Path:
    """Every episode in its own data, video and audio file (file size limits of a few bytes)."""
    from collect.export.lerobot import export_lerobot

    out = tmp_path_factory.mktemp("lerobot-split") / "dataset"
    export_lerobot(tiny_corpus, out, data_files_size_in_mb=1e-6, video_files_size_in_mb=1e-6,
                   audio_files_size_in_mb=1e-6, chunks_size=1)
    return out


@pytest.fixture(params=["one_file", "file_per_episode"])
def dataset(request, exported, split_export) -> Dataset:
    ds = Dataset(exported if request.param == "one_file" else split_export)
    ds.split = request.param == "file_per_episode"
    return ds


# --- tests -----------------------------------------------------------------------------------------

def test_info_json_describes_a_v30_dataset_of_the_corpus(exported, tiny_corpus):
    ds = Dataset(exported)
    info = ds.info
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "nico" and info["fps"] == FPS
    assert info["total_episodes"] == len(ds.episodes) == 2 and info["splits"] == {"train": "0:2"}
    assert info["total_frames"] == len(ds.data["index"])
    assert info["total_tasks"] == len(ds.tasks) == 2
    assert info["chunks_size"] == 1000 and info["data_files_size_in_mb"] > 0 and info["video_files_size_in_mb"] > 0
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    feats = info["features"]
    for key in ("index", "episode_index", "frame_index", "timestamp", "task_index", "observation.state", "action",
                "observation.touch", "observation.mfcc", "observation.vision_pca", *VIDEOS):
        assert {"dtype", "shape", "names"} <= set(feats[key]), key
    header, _, _ = csv_rows(tiny_corpus / ds.episodes[0]["sample_id"] / "right_cam_synced_data.csv")
    assert feats["observation.state"]["names"] == header[:20] and feats["observation.state"]["shape"] == [20]
    assert feats["action"]["names"] == header[:10]
    assert feats["observation.touch"]["names"] == ["touch_x", "touch_y", "touch_z"]
    for key in VIDEOS:
        ft = feats[key]
        frame = decode(ds.media_file("videos", key, ds.episodes[0]))[0]
        assert ft["dtype"] == "video" and ft["shape"] == [*frame.shape] and ft["names"] == ["height", "width",
                                                                                           "channels"]
        vi = ft["info"]
        assert (vi["video.height"], vi["video.width"], vi["video.channels"]) == frame.shape
        assert vi["video.fps"] == FPS and vi["video.codec"] and vi["video.pix_fmt"] == "yuv420p"
        assert vi["video.is_depth_map"] is False and vi["has_audio"] is False
    # data columns are the features that are not media, with their shapes
    for key, ft in feats.items():
        if ft["dtype"] != "video":
            value = ds.data[key][0]
            assert np.asarray(value).size == ft["shape"][0], key


def test_episode_ranges_timestamps_and_tasks_match_the_files(dataset, tiny_corpus):
    ds = dataset
    index = np.asarray(ds.data["index"])
    assert np.array_equal(index, np.arange(ds.info["total_frames"]))
    assert len(ds.data_files) == (len(ds.episodes) if ds.split else 1)
    for ep in ds.episodes:
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        assert hi - lo == ep["length"]
        rows = pq.read_table(ds.data_file(ep)).to_pydict()
        mine = [i for i, e in enumerate(rows["episode_index"]) if e == ep["episode_index"]]
        assert [rows["index"][i] for i in mine] == list(range(lo, hi))  # the episode's rows are in its file
        frame = np.array([rows["frame_index"][i] for i in mine])
        assert np.array_equal(frame, np.arange(ep["length"]))
        ts = np.array([rows["timestamp"][i] for i in mine])
        assert np.allclose(ts, frame / ds.info["fps"], atol=1e-5)
        sample = ds.sample_dir(tiny_corpus, ep)
        meta = json.loads((sample / "meta.json").read_text())
        _, _, csv_lines = csv_rows(sample / "right_cam_synced_data.csv")
        assert ep["length"] == len(csv_lines) == meta["n_frames"]
        assert ep["tasks"] == [meta["label"]]
        tasks = {int(i): t for t, i in zip(ds.tasks.index, ds.tasks["task_index"])}
        assert {tasks[rows["task_index"][i]] for i in mine} == {meta["label"]}


def test_state_action_touch_and_streams_are_the_samples_rows(exported, tiny_corpus):
    ds = Dataset(exported)
    for ep in ds.episodes:
        rows = slice(ep["dataset_from_index"], ep["dataset_to_index"])
        sample = ds.sample_dir(tiny_corpus, ep)
        _, motors, lines = csv_rows(sample / "right_cam_synced_data.csv")
        state, action = ds.column("observation.state", rows), ds.column("action", rows)
        assert np.allclose(state, motors, rtol=1e-6, atol=1e-4)
        assert np.array_equal(action[:-1], state[1:, :10]) and np.array_equal(action[-1], state[-1, :10])
        touch = np.array([[float(v) for v in line[-3:]] for line in lines])
        assert np.allclose(ds.column("observation.touch", rows), touch, atol=1e-5)
        npz = np.load(sample / "features.npz")
        assert np.array_equal(ds.column("observation.mfcc", rows), npz["mfcc"].astype(np.float64))
        assert np.array_equal(ds.column("observation.vision_pca", rows), npz["vi"].astype(np.float64))
        assert np.array_equal(ds.column("observation.sensorimotor", rows), npz["sm"].astype(np.float64))


def test_videos_hold_each_episodes_frames_at_its_timestamps(dataset, tiny_corpus):
    ds = dataset
    for key, name in VIDEOS.items():
        files: dict[Path, list[dict]] = {}
        for ep in ds.episodes:
            files.setdefault(ds.media_file("videos", key, ep), []).append(ep)
        for path, eps in files.items():
            frames = decode(path)
            assert len(frames) == sum(ep["length"] for ep in eps), path
            start = 0
            for ep in eps:
                lo, hi = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
                assert round(lo * FPS, 6) == start and round((hi - lo) * FPS, 6) == ep["length"]
                mine = frames[start:start + ep["length"]].astype(float)
                source = decode(ds.sample_dir(tiny_corpus, ep) / name).astype(float)
                assert len(source) == ep["length"]
                err = np.abs(mine - source).mean(axis=(1, 2, 3))
                assert err.mean() < 4 and err.max() < 12, (key, err.mean(), err.max())  # one more mp4v generation
                start += ep["length"]


def test_stats_are_numpys_over_the_parquet_columns(dataset):
    ds = dataset
    for key, ft in ds.info["features"].items():
        if ft["dtype"] == "video":
            continue
        got, want = ds.stats[key], numpy_stats(ds.column(key))
        assert set(got) == set(STAT_KEYS), key
        for stat in STAT_KEYS:
            assert np.allclose(got[stat], want[stat], rtol=1e-9, atol=1e-9), (key, stat)
        for ep in ds.episodes:
            part = numpy_stats(ds.column(key, slice(ep["dataset_from_index"], ep["dataset_to_index"])))
            for stat in STAT_KEYS:
                assert np.allclose(ep[f"stats/{key}/{stat}"], part[stat], rtol=1e-9, atol=1e-9), (key, stat)


def test_video_stats_are_per_channel_in_unit_range(dataset):
    ds = dataset
    for key in VIDEOS:
        s = {k: np.asarray(v) for k, v in ds.stats[key].items()}
        assert set(s) == set(STAT_KEYS)
        for stat in STAT_KEYS:
            if stat != "count":
                assert s[stat].shape == (3, 1, 1) and (0 <= s[stat]).all() and (s[stat] <= 1).all(), (key, stat)
        assert (s["min"] <= s["q01"]).all() and (s["q01"] <= s["q50"]).all() and (s["q99"] <= s["max"]).all()
        assert 0 < s["count"][0] <= ds.info["total_frames"]
        pixels = np.concatenate([decode(p) for p in sorted({ds.media_file("videos", key, ep) for ep in ds.episodes})])
        pixels = pixels.reshape(-1, 3) / 255.0
        assert np.allclose(s["mean"].ravel(), pixels.mean(axis=0), atol=0.03), key  # sampled, pre-encoding frames
        assert np.allclose(s["std"].ravel(), pixels.std(axis=0), atol=0.03), key


def test_audio_lines_up_with_the_frames_and_is_the_wav(dataset, tiny_corpus):
    ds = dataset
    audio = ds.info["audio_features"][AUDIO]
    assert audio["dtype"] == "audio" and audio["shape"] == [2]
    rate, lead = audio["info"]["sample_rate"], audio["info"]["start_time_s"]
    assert rate == 48000 and lead >= 0
    assert ds.info["audio_path"].startswith("audio/{audio_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.")
    everything = []
    for ep in ds.episodes:
        samples, got_rate = sf.read(str(ds.media_file("audio", AUDIO, ep)), dtype="int16", always_2d=True)
        lo, hi = ep[f"audio/{AUDIO}/from_timestamp"], ep[f"audio/{AUDIO}/to_timestamp"]
        assert got_rate == rate and round(hi * rate) <= len(samples)
        part = samples[round(lo * rate):round(hi * rate)]
        assert len(part) == round((lead + ep["length"] / FPS) * rate)  # start_time_s before frame 0, to the end
        sample = ds.sample_dir(tiny_corpus, ep)
        wav = next(sample.glob("*.wav"))
        _, _, lines = csv_rows(sample / "right_cam_synced_data.csv")
        wav_lead = (stamp(lines[0][20]) - stamp(wav.stem)).total_seconds()
        source, _ = sf.read(str(wav), dtype="int16", always_2d=True)
        first = round((wav_lead - lead) * rate)
        covered = source[first:first + len(part)]
        assert len(part) - len(covered) <= rate // FPS  # the wav ends at most one frame before the last frame's end
        assert np.array_equal(part[:len(covered)], covered)  # lossless, aligned to the frame clock
        assert not part[len(covered):].any()  # silence where the wav does not reach
        for stat in ("min", "max", "mean", "q50"):
            want = numpy_stats(part / 32768.0)[stat]
            assert np.allclose(ep[f"stats/{AUDIO}/{stat}"], want, atol=1e-9), stat
        everything.append(part)
    assert np.allclose(ds.stats[AUDIO]["mean"], (np.concatenate(everything) / 32768.0).mean(axis=0), atol=1e-9)


def test_parquet_files_load_with_datasets(exported, tmp_path):
    ds = Dataset(exported)
    data = datasets.load_dataset("parquet", data_files=[str(p) for p in ds.data_files], split="train",
                                 cache_dir=str(tmp_path))
    assert len(data) == ds.info["total_frames"]
    row = data[0]
    assert len(row["observation.state"]) == 20 and len(row["action"]) == 10 and row["frame_index"] == 0
    episodes = datasets.load_dataset("parquet", data_files=str(exported / "meta/episodes/*/*.parquet"),
                                     split="train", cache_dir=str(tmp_path))
    assert episodes["length"] == [ep["length"] for ep in ds.episodes]
    assert sum(episodes["length"]) == len(data)


def test_dataset_card_says_what_it_holds_and_its_limits(exported):
    card = (exported / "README.md").read_text()
    assert card.startswith("---\n") and "license:" in card.split("---")[1] and "LeRobot" in card.split("---")[1]
    assert "MIT" in card and "WordNet" in card
    assert "experimental" in card.lower() and "#2824" in card and "FLAC" in card
    assert "cannot" in card and "next frame" in card  # the action decision and the limits are stated


def test_unknown_format_is_one_error_line_and_writes_nothing(tiny_corpus, tmp_path, cli_error):
    out = tmp_path / "out"
    line = cli_error(["export", str(tiny_corpus), "--format", "rlds", "--out", str(out)])
    assert "'rlds'" in line and "hf, lerobot" in line
    assert list(tmp_path.iterdir()) == []


def test_non_empty_out_is_one_error_line_and_is_left_alone(tiny_corpus, tmp_path, cli_error):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    line = cli_error(["export", str(tiny_corpus), "--format", "lerobot", "--out", str(out)])
    assert str(out) in line and "not an empty folder" in line
    assert [p.name for p in out.iterdir()] == ["keep.txt"] and [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_video_shorter_than_its_csv_stops_the_export_and_leaves_nothing(tiny_corpus, tmp_path, cli_error):
    corpus = tmp_path / "corpus"
    shutil.copytree(tiny_corpus, corpus, ignore=shutil.ignore_patterns(".collect"))
    sample = sorted(p for p in corpus.glob("*/*") if p.is_dir())[-1]
    video = sample / "left_cam_vision_full.mp4"
    frames = decode(video)[:10]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), FPS, frames.shape[2:0:-1])
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    out = tmp_path / "out"
    line = cli_error(["export", str(corpus), "--format", "lerobot", "--out", str(out), "--quiet"])
    assert str(video) in line and "10 frames" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corpus"]  # no dataset, no temporary folder
