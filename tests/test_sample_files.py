"""The files of a sample and a corpus: CSVs and _norm twins, clock, wav, videos, db, atomic
files and folders, features and manifest (one test section per module)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from collect import atomic, layout
from collect.corpus import sample_db
from collect.errors import EmilFormatError
from collect.sample import (
    features_file,
    motor_columns,
    reader,
    sample_manifest,
    sim_clock,
    synced_csv,
    video_file,
    wav_file,
)


def synced(n: int, start_s: float = 0.0, seed: int = 0) -> synced_csv.SyncedData:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / sim_clock.FPS
    pos = 30 * np.sin(t + np.arange(10)) + rng.normal(0, 0.1, (n, 10))
    cur = 200 + 100 * np.cos(t * (1 + np.arange(10)))
    touch = [sim_clock.isotime(start_s + k / sim_clock.FPS - 0.004) if k % 3 == 0 else "" for k in range(n)]
    return synced_csv.SyncedData(pos, cur, sim_clock.frame_isotimes(start_s, n), touch,
                         np.arange(n) // 3, rng.normal(0, 1, (n, 3)))


# --- motors, columns, normalisation ---------------------------------------------------

def test_motor_order_and_csv_columns_follow_emil():
    assert motor_columns.MOTORS == ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z",
                         "r_wrist_x", "r_indexfingers_x", "r_thumb_x", "head_z", "head_y")
    assert motor_columns.CSV_COLUMNS[:10] == tuple(f"{m}_pos" for m in motor_columns.MOTORS)
    assert motor_columns.CSV_COLUMNS[10:20] == tuple(f"{m}_cur" for m in motor_columns.MOTORS)
    assert motor_columns.CSV_COLUMNS[20:] == ("isotime", "touch_isotime", "touch_count",
                                   "touch_x", "touch_y", "touch_z")
    assert set(motor_columns.MOTOR_TYPES) == set(motor_columns.POSITION_LIMITS_DEG) == set(motor_columns.MOTORS)


def test_positions_normalise_by_motor_side_limits_and_clip():
    lo = np.array([[motor_columns.POSITION_LIMITS_DEG[m][0] for m in motor_columns.MOTORS]])
    hi = np.array([[motor_columns.POSITION_LIMITS_DEG[m][1] for m in motor_columns.MOTORS]])
    out = motor_columns.normalise_positions(np.concatenate([lo, hi, (lo + hi) / 2, lo - 50, hi + 50]))
    np.testing.assert_allclose(out, [[0] * 10, [1] * 10, [0.5] * 10, [0] * 10, [1] * 10])


def test_currents_normalise_by_motor_type():
    cur = np.full((1, 10), 140.0)
    out = motor_columns.normalise_currents(cur)[0]
    for m, v in zip(motor_columns.MOTORS, out):
        lo, hi = motor_columns.CURRENT_LIMITS[motor_columns.MOTOR_TYPES[m]]
        assert v == pytest.approx((140 - lo) / (hi - lo))
    assert motor_columns.normalise_currents(np.array([[-10.0, 5000.0]]), ["r_arm_x", "r_thumb_x"]).tolist() == [[0, 1]]
    with pytest.raises(ValueError, match="unknown motors"):
        motor_columns.normalise_currents(cur[:, :1], ["l_arm_x"])


# --- clock -----------------------------------------------------------------------------

def test_isotimes_are_deterministic_iso_stamps_on_the_corpus_clock():
    stamps = sim_clock.frame_isotimes(sim_clock.sample_clock_offset_s(2), 4)
    assert stamps == sim_clock.frame_isotimes(2 * sim_clock.SAMPLE_SPACING_S, 4)
    assert stamps[0] == (sim_clock.CORPUS_EPOCH.replace(minute=2)).isoformat(timespec="microseconds")
    gaps = [sim_clock.seconds_between(a, b) for a, b in zip(stamps, stamps[1:])]
    assert all(abs(g - 1 / 30) <= 1e-6 for g in gaps)
    with pytest.raises(EmilFormatError, match="bad isotime"):
        sim_clock.parse_isotime("yesterday")


# --- CSVs ------------------------------------------------------------------------------

def test_synced_csv_round_trip(tmp_path):
    data = synced(7, 3.0)
    path = synced_csv.write_synced_csv(tmp_path / "x.csv", data)
    assert path.read_text().splitlines()[0] == ",".join(motor_columns.CSV_COLUMNS)
    back = synced_csv.read_synced_csv(path)
    np.testing.assert_allclose(back.positions, data.positions, atol=1e-6)
    np.testing.assert_allclose(back.currents, data.currents, atol=1e-6)
    np.testing.assert_allclose(back.touch_xyz, data.touch_xyz, atol=1e-6)
    assert back.isotime == data.isotime and back.touch_isotime == data.touch_isotime
    assert back.touch_count.tolist() == data.touch_count.tolist()


def test_camera_csvs_write_a_norm_twin(tmp_path):
    data = synced(5)
    raw, norm = synced_csv.write_camera_csvs(tmp_path, "left", data)
    assert (raw.name, norm.name) == ("left_cam_synced_data.csv", "left_cam_synced_data_norm.csv")
    twin = synced_csv.read_synced_csv(norm)
    np.testing.assert_allclose(twin.positions, motor_columns.normalise_positions(data.positions), atol=1e-7)
    np.testing.assert_allclose(twin.currents, motor_columns.normalise_currents(data.currents), atol=1e-7)
    assert twin.isotime == data.isotime
    assert 0 <= twin.positions.min() and twin.positions.max() <= 1


def test_csv_reader_names_file_and_line_on_bad_input(tmp_path):
    path = synced_csv.write_synced_csv(tmp_path / "x.csv", synced(3))
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split(",")[0], "abc", 1)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(EmilFormatError, match=r"x\.csv:3"):
        synced_csv.read_synced_csv(path)
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(EmilFormatError, match="bad header"):
        synced_csv.read_synced_csv(path)
    with pytest.raises(EmilFormatError, match="cannot read"):
        synced_csv.read_synced_csv(tmp_path / "missing.csv")


def test_synced_data_rejects_inconsistent_shapes():
    d = synced(4)
    with pytest.raises(ValueError, match="inconsistent"):
        synced_csv.SyncedData(d.positions, d.currents[:3], d.isotime, d.touch_isotime, d.touch_count, d.touch_xyz)


# --- wav -------------------------------------------------------------------------------

def test_wav_is_stereo_48k_pcm16_named_by_its_start(tmp_path):
    stamp = sim_clock.isotime(12.5)
    audio = np.stack([np.linspace(-1.5, 1.5, 4800), np.zeros(4800)], axis=1).astype(np.float32)
    path = wav_file.write_wav(tmp_path, audio, stamp)
    assert path.name == f"{stamp}.wav" and wav_file.find_wav(tmp_path) == path
    info = wav_file.wav_info(path)
    assert (info.channels, info.sample_rate, info.subtype, info.frames) == (2, 48000, "PCM_16", 4800)
    back, sr = wav_file.read_wav(path)
    assert sr == 48000 and back.shape == (4800, 2)
    assert back.max() <= 1 and back.min() >= -1  # clipped, not wrapped
    np.testing.assert_allclose(back, np.clip(audio, -1, 1), atol=1 / 32768 + 1e-6)
    assert wav_file.wav_start_isotime(path) == stamp
    with pytest.raises(ValueError, match=r"stereo \[n, 2\]"):
        wav_file.write_wav(tmp_path, np.zeros(10), stamp)
    with pytest.raises(ValueError, match="NaN"):
        wav_file.write_wav(tmp_path, np.full((4, 2), np.nan), stamp)


def test_audio_offset_is_first_frame_minus_wav_start(tmp_path):
    synced_csv.write_camera_csvs(tmp_path, "right", synced(4, 10.25))
    wav_file.write_wav(tmp_path, np.zeros((100, 2)), sim_clock.isotime(10.0))
    assert wav_file.audio_offset_s(tmp_path) == pytest.approx(0.25)


# --- videos ----------------------------------------------------------------------------

def test_video_round_trip_keeps_frame_count_and_rgb_order(tmp_path):
    frames = np.zeros((9, 32, 48, 3), np.uint8)
    frames[..., 0] = 200  # red
    frames[4:, ..., 2] = 120
    path = video_file.write_video(tmp_path / "v.mp4", frames)
    assert video_file.count_video_frames(path) == 9
    back = video_file.read_video(path)
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).mean() < 6
    batches = list(video_file.iter_video_batches(path, 4))
    assert [len(b) for b in batches] == [4, 4, 1]
    assert not list(tmp_path.glob(".tmp-*"))


@pytest.mark.parametrize("frames, match", [
    (np.zeros((3, 31, 48, 3), np.uint8), "even"),
    (np.zeros((3, 32, 48, 3), np.float32), "uint8"),
    (np.zeros((0, 32, 48, 3), np.uint8), "N>0"),
])
def test_video_writer_rejects_bad_frames(tmp_path, frames, match):
    with pytest.raises(ValueError, match=match):
        video_file.write_video(tmp_path / "v.mp4", frames)
    assert not list(tmp_path.iterdir())


def test_video_reader_fails_clearly_on_missing_or_garbage_files(tmp_path):
    with pytest.raises(EmilFormatError, match="does not exist"):
        video_file.count_video_frames(tmp_path / "none.mp4")
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.raises(EmilFormatError):
        video_file.read_video(tmp_path / "junk.mp4")


def test_table_crop():
    frames = np.arange(2 * 6 * 8 * 3, dtype=np.uint8).reshape(2, 6, 8, 3)
    crop = video_file.crop_frames(frames, (2, 1, 6, 5))
    assert crop.shape == (2, 4, 4, 3)
    assert np.array_equal(crop, frames[:, 1:5, 2:6])
    assert np.array_equal(video_file.crop_frames(frames[0], (0, 0, 8, 6)), frames[0])
    with pytest.raises(ValueError, match="bad crop box"):
        video_file.crop_frames(frames, (0, 0, 9, 6))


# --- db --------------------------------------------------------------------------------

def test_db_is_rebuilt_from_the_complete_samples_in_sample_order(tmp_path):
    from fakes import write_fake_sample

    write_fake_sample(tmp_path, 5, "push", "red car", n=12)
    write_fake_sample(tmp_path, 1, "lift", "big_yellow die", n=12)
    (tmp_path / "push" / ".tmp-1-7").mkdir()  # a temporary folder is no sample
    assert sample_db.rebuild_db(tmp_path) == 2
    assert sample_db.read_samples(tmp_path) == [
        sample_db.SampleRow(1, "big_yellow die", "lift", sim_clock.isotime(60)),
        sample_db.SampleRow(5, "red car", "push", sim_clock.isotime(300))]
    first = layout.db_path(tmp_path).read_bytes()
    sample_db.rebuild_db(tmp_path)
    assert layout.db_path(tmp_path).read_bytes() == first
    import sqlite3
    with sqlite3.connect(layout.db_path(tmp_path)) as conn:
        cols = [c[1] for c in conn.execute("PRAGMA table_info(sample)")]
    assert cols == ["sample_number", "object_name", "action", "timecode"]


def test_read_samples_without_db_is_empty(tmp_path):
    assert sample_db.read_samples(tmp_path) == []


# --- atomic files and folders -----------------------------------------------------------

def test_atomic_dir_renames_on_success(tmp_path):
    final = layout.sample_dir(tmp_path, "push", 4)
    with atomic.atomic_dir(final) as tmp:
        assert tmp.name == f".tmp-{os.getpid()}-4" and tmp.parent == final.parent
        (tmp / "a.txt").write_text("x")
        assert not final.exists()
    assert (final / "a.txt").read_text() == "x"
    assert not tmp.exists()
    with pytest.raises(FileExistsError, match="already exists"):
        with atomic.atomic_dir(final):
            pass


def test_atomic_dir_removes_everything_on_failure(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic.atomic_dir(tmp_path / "pull" / "1") as tmp:
            (tmp / "half.csv").write_text("x")
            raise RuntimeError("crash")
    assert list((tmp_path / "pull").iterdir()) == []


def test_atomic_file_replaces_only_when_complete(tmp_path):
    path = tmp_path / "a.json"
    atomic.write_text(path, "1")
    with pytest.raises(RuntimeError):
        with atomic.atomic_file(path) as tmp:
            assert tmp.name == f".tmp-{os.getpid()}-a.json"
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert path.read_text() == "1" and list(tmp_path.iterdir()) == [path]


def test_stale_temps_of_dead_writers_are_cleaned(tmp_path):
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(proc.stdout)
    dead = tmp_path / "lift" / f".tmp-{dead_pid}-3"
    alive = tmp_path / "lift" / f".tmp-{os.getppid()}-5"
    for d in (dead, alive):
        d.mkdir(parents=True)
        (d / f".tmp-{dead_pid}-inner").write_text("x")  # inside a temp folder: goes with it
    (tmp_path / "packed").mkdir()
    dead_file = tmp_path / "packed" / f".tmp-{dead_pid}-original.npz"
    dead_file.write_text("a killed writer's file")
    live_file = tmp_path / f".tmp-{os.getppid()}-manifest.json"
    live_file.write_text("a running writer's file")
    assert atomic.stale_temps(tmp_path) == sorted([dead, dead_file])
    assert atomic.remove_stale_temps(tmp_path) == sorted([dead, dead_file])
    assert not dead.exists() and not dead_file.exists() and alive.exists() and live_file.exists()


def test_list_sample_dirs_orders_by_action_then_number(tmp_path):
    for action, n in [("push", 10), ("push", 2), ("lift", 7)]:
        (tmp_path / action / str(n)).mkdir(parents=True)
    (tmp_path / "push" / ".tmp-3-1").mkdir()
    (tmp_path / "packed").mkdir()
    assert [p.relative_to(tmp_path).as_posix() for p in layout.list_sample_dirs(tmp_path)] == \
        ["lift/7", "push/2", "push/10"]


# --- features --------------------------------------------------------------------------

def features(t: int = 6, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.normal(size=(t, d)) for k, d in features_file.FEATURE_DIMS.items() if k != "vi"}


def test_features_round_trip_as_float32_with_deterministic_bytes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    pa = features_file.write_features(tmp_path / "a", features())
    pb = features_file.write_features(tmp_path / "b", features())
    assert pa.read_bytes() == pb.read_bytes()
    back = features_file.read_features(tmp_path / "a")
    assert set(back) == set(features_file.REQUIRED_FEATURE_KEYS)
    assert all(v.dtype == np.float32 for v in back.values())
    np.testing.assert_allclose(back["mfcc"], features()["mfcc"], rtol=1e-6)


@pytest.mark.parametrize("change, match", [
    (lambda f: f.pop("sm"), "missing"),
    (lambda f: f.update(vgg_fc6=np.zeros((6, 4096))), "unknown"),
    (lambda f: f.update(mfcc=np.zeros((6, 12))), "mfcc"),
    (lambda f: f.update(sm_smooth3=np.zeros((5, 16))), "row counts"),
    (lambda f: f["sm"].__setitem__((0, 0), np.nan), "NaN"),
])
def test_features_are_checked_before_writing(tmp_path, change, match):
    f = features()
    change(f)
    with pytest.raises(ValueError, match=match):
        features_file.write_features(tmp_path, f)
    assert not list(tmp_path.iterdir())


# --- manifest --------------------------------------------------------------------------

def test_manifest_lists_sha256_of_every_file(tmp_path):
    (tmp_path / "a.csv").write_text("1")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.bin").write_bytes(b"\0\1")
    (tmp_path / ".tmp-1-x").write_text("ignored")
    meta = {"sample_number": 3, "action": "push", "object_name": "blue_plush ball", "seed": 11,
            "words": ["push", "blue", "plush", "ball"], "phonemes": ["P", "UH", "SH", "."]}
    sample_manifest.write_manifest(tmp_path, meta)
    doc = sample_manifest.read_manifest(tmp_path)
    assert doc["words"] == ["push", "blue", "plush", "ball"] and doc["seed"] == 11
    assert doc["phonemes"][-1] == "."
    assert set(doc["files"]) == {"a.csv", "sub/b.bin"}
    import hashlib
    assert doc["files"]["a.csv"] == hashlib.sha256(b"1").hexdigest()
    (tmp_path / "a.csv").write_text("2")
    sample_manifest.refresh_manifest(tmp_path)
    refreshed = sample_manifest.read_manifest(tmp_path)
    assert refreshed["files"]["a.csv"] == hashlib.sha256(b"2").hexdigest()
    assert {k: v for k, v in refreshed.items() if k != "files"} == \
        {k: v for k, v in doc.items() if k != "files"}


def test_manifest_reader_rejects_garbage(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"files": 3}))
    with pytest.raises(EmilFormatError, match="files"):
        sample_manifest.read_manifest(tmp_path)


# --- whole sample (written by the production writer: tests/fakes.py) --------------------

def test_a_written_sample_reads_back(tmp_path):
    from fakes import write_fake_sample

    path = write_fake_sample(tmp_path, 5, "scoot", "red car", n=12)
    assert path == tmp_path / "scoot" / "5"
    sample = reader.read_sample(path)
    assert sample.sample_id == "scoot/5" and sample.cameras["right"].n_rows == 12
    assert sample.wav.name == layout.wav_name(sim_clock.isotime(300))
    assert sample.manifest["files"] == sample_manifest.file_checksums(path)
    assert video_file.read_video(path / "left_cam_vision_table.mp4").shape == (12, 14, 18, 3)
    assert [p.name for p in (tmp_path / "scoot").iterdir()] == ["5"]
    before = sample_manifest.file_checksums(path)
    write_fake_sample(tmp_path, 5, "scoot", "red car", n=12)  # written again (a retried sample): replaced whole
    assert sample_manifest.file_checksums(path) == before
    assert [p.name for p in (tmp_path / "scoot").iterdir()] == ["5"]


def test_a_sample_that_cannot_be_written_leaves_nothing(tmp_path):
    from fakes import write_fake_sample

    with pytest.raises(ValueError, match="even"):
        write_fake_sample(tmp_path, 0, "push", "red car", n=12, w=31)
    assert list((tmp_path / "push").iterdir()) == []
