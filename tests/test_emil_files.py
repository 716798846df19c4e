"""The EMIL on-disk layout: CSVs and _norm twins, clock, wav, videos, db, atomic folders,
features and manifest."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from collect import emil_files as ef


def synced(n: int, start_s: float = 0.0, seed: int = 0) -> ef.SyncedData:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / ef.FPS
    pos = 30 * np.sin(t + np.arange(10)) + rng.normal(0, 0.1, (n, 10))
    cur = 200 + 100 * np.cos(t * (1 + np.arange(10)))
    touch = [ef.isotime(start_s + k / ef.FPS - 0.004) if k % 3 == 0 else "" for k in range(n)]
    return ef.SyncedData(pos, cur, ef.frame_isotimes(start_s, n), touch,
                         np.arange(n) // 3, rng.normal(0, 1, (n, 3)))


# --- motors, columns, normalisation ---------------------------------------------------

def test_motor_order_and_csv_columns_follow_emil():
    assert ef.MOTORS == ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z",
                         "r_wrist_x", "r_indexfingers_x", "r_thumb_x", "head_z", "head_y")
    assert ef.CSV_COLUMNS[:10] == tuple(f"{m}_pos" for m in ef.MOTORS)
    assert ef.CSV_COLUMNS[10:20] == tuple(f"{m}_cur" for m in ef.MOTORS)
    assert ef.CSV_COLUMNS[20:] == ("isotime", "touch_isotime", "touch_count",
                                   "touch_x", "touch_y", "touch_z")
    assert set(ef.MOTOR_TYPES) == set(ef.POSITION_LIMITS_DEG) == set(ef.MOTORS)


def test_positions_normalise_by_motor_side_limits_and_clip():
    lo = np.array([[ef.POSITION_LIMITS_DEG[m][0] for m in ef.MOTORS]])
    hi = np.array([[ef.POSITION_LIMITS_DEG[m][1] for m in ef.MOTORS]])
    out = ef.normalise_positions(np.concatenate([lo, hi, (lo + hi) / 2, lo - 50, hi + 50]))
    np.testing.assert_allclose(out, [[0] * 10, [1] * 10, [0.5] * 10, [0] * 10, [1] * 10])


def test_currents_normalise_by_motor_type():
    cur = np.full((1, 10), 140.0)
    out = ef.normalise_currents(cur)[0]
    for m, v in zip(ef.MOTORS, out):
        lo, hi = ef.CURRENT_LIMITS[ef.MOTOR_TYPES[m]]
        assert v == pytest.approx((140 - lo) / (hi - lo))
    assert ef.normalise_currents(np.array([[-10.0, 5000.0]]), ["r_arm_x", "r_thumb_x"]).tolist() == [[0, 1]]
    with pytest.raises(ValueError, match="unknown motors"):
        ef.normalise_currents(cur[:, :1], ["l_arm_x"])


# --- clock -----------------------------------------------------------------------------

def test_isotimes_are_deterministic_iso_stamps_on_the_corpus_clock():
    stamps = ef.frame_isotimes(ef.sample_clock_offset_s(2), 4)
    assert stamps == ef.frame_isotimes(2 * ef.SAMPLE_SPACING_S, 4)
    assert stamps[0] == (ef.CORPUS_EPOCH.replace(minute=2)).isoformat(timespec="microseconds")
    gaps = [ef.seconds_between(a, b) for a, b in zip(stamps, stamps[1:])]
    assert all(abs(g - 1 / 30) <= 1e-6 for g in gaps)
    with pytest.raises(ef.EmilFormatError, match="bad isotime"):
        ef.parse_isotime("yesterday")


# --- CSVs ------------------------------------------------------------------------------

def test_synced_csv_round_trip(tmp_path):
    data = synced(7, 3.0)
    path = ef.write_synced_csv(tmp_path / "x.csv", data)
    assert path.read_text().splitlines()[0] == ",".join(ef.CSV_COLUMNS)
    back = ef.read_synced_csv(path)
    np.testing.assert_allclose(back.positions, data.positions, atol=1e-6)
    np.testing.assert_allclose(back.currents, data.currents, atol=1e-6)
    np.testing.assert_allclose(back.touch_xyz, data.touch_xyz, atol=1e-6)
    assert back.isotime == data.isotime and back.touch_isotime == data.touch_isotime
    assert back.touch_count.tolist() == data.touch_count.tolist()


def test_camera_csvs_write_a_norm_twin(tmp_path):
    data = synced(5)
    raw, norm = ef.write_camera_csvs(tmp_path, "left", data)
    assert (raw.name, norm.name) == ("left_cam_synced_data.csv", "left_cam_synced_data_norm.csv")
    twin = ef.read_synced_csv(norm)
    np.testing.assert_allclose(twin.positions, ef.normalise_positions(data.positions), atol=1e-7)
    np.testing.assert_allclose(twin.currents, ef.normalise_currents(data.currents), atol=1e-7)
    assert twin.isotime == data.isotime
    assert 0 <= twin.positions.min() and twin.positions.max() <= 1


def test_csv_reader_names_file_and_line_on_bad_input(tmp_path):
    path = ef.write_synced_csv(tmp_path / "x.csv", synced(3))
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split(",")[0], "abc", 1)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ef.EmilFormatError, match=r"x\.csv:3"):
        ef.read_synced_csv(path)
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ef.EmilFormatError, match="bad header"):
        ef.read_synced_csv(path)
    with pytest.raises(ef.EmilFormatError, match="cannot read"):
        ef.read_synced_csv(tmp_path / "missing.csv")


def test_synced_data_rejects_inconsistent_shapes():
    d = synced(4)
    with pytest.raises(ValueError, match="inconsistent"):
        ef.SyncedData(d.positions, d.currents[:3], d.isotime, d.touch_isotime, d.touch_count, d.touch_xyz)


# --- wav -------------------------------------------------------------------------------

def test_wav_is_stereo_48k_pcm16_named_by_its_start(tmp_path):
    stamp = ef.isotime(12.5)
    audio = np.stack([np.linspace(-1.5, 1.5, 4800), np.zeros(4800)], axis=1).astype(np.float32)
    path = ef.write_wav(tmp_path, audio, stamp)
    assert path.name == f"{stamp}.wav" and ef.find_wav(tmp_path) == path
    info = ef.wav_info(path)
    assert (info.channels, info.sample_rate, info.subtype, info.frames) == (2, 48000, "PCM_16", 4800)
    back, sr = ef.read_wav(path)
    assert sr == 48000 and back.shape == (4800, 2)
    assert back.max() <= 1 and back.min() >= -1  # clipped, not wrapped
    np.testing.assert_allclose(back, np.clip(audio, -1, 1), atol=1 / 32768 + 1e-6)
    assert ef.wav_start_isotime(path) == stamp
    with pytest.raises(ValueError, match=r"stereo \[n, 2\]"):
        ef.write_wav(tmp_path, np.zeros(10), stamp)
    with pytest.raises(ValueError, match="NaN"):
        ef.write_wav(tmp_path, np.full((4, 2), np.nan), stamp)


def test_audio_offset_is_first_frame_minus_wav_start(tmp_path):
    ef.write_camera_csvs(tmp_path, "right", synced(4, 10.25))
    ef.write_wav(tmp_path, np.zeros((100, 2)), ef.isotime(10.0))
    assert ef.audio_offset_s(tmp_path) == pytest.approx(0.25)


# --- videos ----------------------------------------------------------------------------

def test_video_round_trip_keeps_frame_count_and_rgb_order(tmp_path):
    frames = np.zeros((9, 32, 48, 3), np.uint8)
    frames[..., 0] = 200  # red
    frames[4:, ..., 2] = 120
    path = ef.write_video(tmp_path / "v.mp4", frames)
    assert ef.count_video_frames(path) == 9
    back = ef.read_video(path)
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).mean() < 6
    batches = list(ef.iter_video_batches(path, 4))
    assert [len(b) for b in batches] == [4, 4, 1]
    assert not list(tmp_path.glob(".tmp-*"))


@pytest.mark.parametrize("frames, match", [
    (np.zeros((3, 31, 48, 3), np.uint8), "even"),
    (np.zeros((3, 32, 48, 3), np.float32), "uint8"),
    (np.zeros((0, 32, 48, 3), np.uint8), "N>0"),
])
def test_video_writer_rejects_bad_frames(tmp_path, frames, match):
    with pytest.raises(ValueError, match=match):
        ef.write_video(tmp_path / "v.mp4", frames)
    assert not list(tmp_path.iterdir())


def test_video_reader_fails_clearly_on_missing_or_garbage_files(tmp_path):
    with pytest.raises(ef.EmilFormatError, match="does not exist"):
        ef.count_video_frames(tmp_path / "none.mp4")
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.raises(ef.EmilFormatError):
        ef.read_video(tmp_path / "junk.mp4")


def test_table_crop():
    frames = np.arange(2 * 6 * 8 * 3, dtype=np.uint8).reshape(2, 6, 8, 3)
    crop = ef.table_crop(frames, (2, 1, 6, 5))
    assert crop.shape == (2, 4, 4, 3)
    assert np.array_equal(crop, frames[:, 1:5, 2:6])
    assert np.array_equal(ef.table_crop(frames[0], (0, 0, 8, 6)), frames[0])
    with pytest.raises(ValueError, match="bad crop box"):
        ef.table_crop(frames, (0, 0, 9, 6))


# --- db --------------------------------------------------------------------------------

def test_db_inserts_each_sample_once(tmp_path):
    row = ef.SampleRow(0, "red car", "push", ef.isotime(0))
    assert ef.insert_sample(tmp_path, row) is True
    assert ef.insert_sample(tmp_path, row) is False
    ef.insert_sample(tmp_path, ef.SampleRow(1, "blue ball", "pull", ef.isotime(60)))
    ef.insert_sample(tmp_path, ef.SampleRow(0, "blue ball", "lift", ef.isotime(60)))
    assert ef.count_samples(tmp_path) == 3
    assert ef.read_samples(tmp_path)[0] == ef.SampleRow(0, "blue ball", "lift", ef.isotime(60))
    with pytest.raises(ValueError, match="already in"):
        ef.insert_sample(tmp_path, ef.SampleRow(0, "white cube", "push", ef.isotime(0)))
    cols = [c[1] for c in ef.connect_db(tmp_path).execute("PRAGMA table_info(sample)")]
    assert cols == ["sample_number", "object_name", "action", "timecode"]


def test_read_samples_without_db_is_empty(tmp_path):
    assert ef.read_samples(tmp_path) == []


# --- atomic sample folders -------------------------------------------------------------

def test_atomic_sample_dir_renames_on_success(tmp_path):
    with ef.atomic_sample_dir(tmp_path, "push", 4) as tmp:
        assert tmp.name == f".tmp-4-{os.getpid()}"
        (tmp / "a.txt").write_text("x")
        assert not (tmp_path / "push" / "4").exists()
    assert (tmp_path / "push" / "4" / "a.txt").read_text() == "x"
    assert not tmp.exists()
    with pytest.raises(FileExistsError, match="already exists"):
        with ef.atomic_sample_dir(tmp_path, "push", 4):
            pass


def test_atomic_sample_dir_removes_everything_on_failure(tmp_path):
    with pytest.raises(RuntimeError):
        with ef.atomic_sample_dir(tmp_path, "pull", 1) as tmp:
            (tmp / "half.csv").write_text("x")
            raise RuntimeError("crash")
    assert list((tmp_path / "pull").iterdir()) == []


def test_stale_tmp_folders_of_dead_writers_are_cleaned(tmp_path):
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead = tmp_path / "lift" / f".tmp-3-{int(proc.stdout)}"
    alive = tmp_path / "lift" / f".tmp-5-{os.getppid()}"
    for d in (dead, alive):
        d.mkdir(parents=True)
        (d / "f").write_text("x")
    (tmp_path / "packed").mkdir()
    other = tmp_path / "packed" / ".tmp-999-original.npz"
    other.write_text("someone else's temp file")
    assert ef.clean_stale_tmp(tmp_path) == [dead]
    assert not dead.exists() and alive.exists() and other.exists()


def test_list_sample_dirs_orders_by_action_then_number(tmp_path):
    for action, n in [("push", 10), ("push", 2), ("lift", 7)]:
        (tmp_path / action / str(n)).mkdir(parents=True)
    (tmp_path / "push" / ".tmp-3-1").mkdir()
    (tmp_path / "packed").mkdir()
    assert [p.relative_to(tmp_path).as_posix() for p in ef.list_sample_dirs(tmp_path)] == \
        ["lift/7", "push/2", "push/10"]


# --- features --------------------------------------------------------------------------

def features(t: int = 6, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.normal(size=(t, d)) for k, d in ef.FEATURE_DIMS.items() if k != "vi"}


def test_features_round_trip_as_float32_with_deterministic_bytes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    pa = ef.write_features(tmp_path / "a", features())
    pb = ef.write_features(tmp_path / "b", features())
    assert pa.read_bytes() == pb.read_bytes()
    back = ef.read_features(tmp_path / "a")
    assert set(back) == set(ef.REQUIRED_FEATURE_KEYS)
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
        ef.write_features(tmp_path, f)
    assert not list(tmp_path.iterdir())


# --- manifest --------------------------------------------------------------------------

def test_manifest_lists_sha256_of_every_file(tmp_path):
    (tmp_path / "a.csv").write_text("1")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.bin").write_bytes(b"\0\1")
    (tmp_path / ".tmp-1-x").write_text("ignored")
    meta = ef.sample_metadata(3, "push", "blue_plush ball", seed=11)
    ef.write_manifest(tmp_path, meta)
    doc = ef.read_manifest(tmp_path)
    assert doc["words"] == ["push", "blue", "plush", "ball"] and doc["seed"] == 11
    assert doc["phonemes"][-1] == "."
    assert set(doc["files"]) == {"a.csv", "sub/b.bin"}
    import hashlib
    assert doc["files"]["a.csv"] == hashlib.sha256(b"1").hexdigest()
    (tmp_path / "a.csv").write_text("2")
    ef.refresh_manifest(tmp_path)
    refreshed = ef.read_manifest(tmp_path)
    assert refreshed["files"]["a.csv"] == hashlib.sha256(b"2").hexdigest()
    assert {k: v for k, v in refreshed.items() if k != "files"} == \
        {k: v for k, v in doc.items() if k != "files"}


def test_manifest_reader_rejects_garbage(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"files": 3}))
    with pytest.raises(ef.EmilFormatError, match="files"):
        ef.read_manifest(tmp_path)


# --- whole sample ----------------------------------------------------------------------

def test_write_sample_writes_every_file_atomically_and_records_it(tmp_path):
    n, start = 12, ef.sample_clock_offset_s(5)
    cams = {"left": synced(n, start + 0.5, 1), "right": synced(n + 1, start + 0.5, 2)}
    rng = np.random.default_rng(0)
    videos = {"left": rng.integers(0, 255, (n, 16, 24, 3), dtype=np.uint8),
              "right": rng.integers(0, 255, (n + 1, 16, 24, 3), dtype=np.uint8)}
    audio = rng.normal(0, 0.1, (48000, 2))
    path = ef.write_sample(tmp_path, 5, "scoot", "red car", cams, audio, ef.isotime(start),
                           videos, table_box=(4, 2, 20, 14), features=features(n + 1),
                           metadata={"trial": 0})
    assert path == tmp_path / "scoot" / "5"
    names = {p.name for p in path.iterdir()}
    assert names == {f"{ef.isotime(start)}.wav", "features.npz", "manifest.json",
                     *(ef.synced_csv_name(c, nm) for c in ef.CAMERAS for nm in (False, True)),
                     *(ef.video_name(c, v) for c in ef.CAMERAS for v in ef.VIDEO_VIEWS)}
    assert ef.read_video(path / "left_cam_vision_table.mp4").shape == (n, 12, 16, 3)
    sample = ef.read_sample(path)
    assert sample.sample_id == "scoot/5" and sample.cameras["right"].n_rows == n + 1
    assert sample.manifest["files"] == ef.file_checksums(path)
    assert ef.read_samples(tmp_path) == [ef.SampleRow(5, "red car", "scoot", ef.isotime(start))]
    assert [p.name for p in (tmp_path / "scoot").iterdir()] == ["5"]
    with pytest.raises(FileExistsError):
        ef.write_sample(tmp_path, 5, "scoot", "red car", cams, audio, ef.isotime(start), videos)


def test_write_sample_leaves_nothing_on_bad_input(tmp_path):
    cams = {"left": synced(4), "right": synced(4)}
    videos = {"left": np.zeros((4, 15, 16, 3), np.uint8), "right": np.zeros((4, 16, 16, 3), np.uint8)}
    with pytest.raises(ValueError, match="even"):
        ef.write_sample(tmp_path, 0, "push", "red car", cams, np.zeros((100, 2)),
                        ef.isotime(0), videos)
    assert list((tmp_path / "push").iterdir()) == []
    assert ef.read_samples(tmp_path) == []
    with pytest.raises(ValueError, match="unknown action"):
        ef.write_sample(tmp_path, 0, "throw", "red car", cams, np.zeros((100, 2)),
                        ef.isotime(0), videos)
