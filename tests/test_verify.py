"""Integrity rules: a valid sample passes; each corruption trips exactly its rule."""
from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from collect import emil_files as ef
from collect import verify as vf

N = 105  # frames: above EMIL's minimum of 100


def synced(n: int, start: float, seed: int) -> ef.SyncedData:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / ef.FPS
    pos = 40 * np.sin(0.5 * t + np.arange(10)) + rng.normal(0, 0.2, (n, 10))
    cur = 300 + 200 * np.sin(t + np.arange(10)) + rng.normal(0, 5, (n, 10))
    return ef.SyncedData(pos, cur, ef.frame_isotimes(start, n), [""] * n, np.zeros(n),
                         rng.normal(0, 0.1, (n, 3)))


def make_sample(corpus, number=0, n_left=N, n_right=N, wav_extra_s=0.8, action="lift",
                object_name="heavy_green apple", features=True):
    start = ef.sample_clock_offset_s(number)
    first_frame = start + 0.4  # the audio starts 0.4 s before the video
    cams = {"left": synced(n_left, first_frame, 1), "right": synced(n_right, first_frame, 2)}
    rng = np.random.default_rng(number)
    videos = {c: rng.integers(0, 256, (len(cams[c].isotime), 16, 16, 3), dtype=np.uint8)
              for c in ef.CAMERAS}
    n_audio = int(48000 * (max(n_left, n_right) / ef.FPS + wav_extra_s))
    audio = rng.normal(0, 0.05, (n_audio, 2))
    feats = None
    if features:
        feats = {k: rng.normal(size=(n_right, d)) for k, d in ef.FEATURE_DIMS.items() if k != "vi"}
    return ef.write_sample(corpus, number, action, object_name, cams, audio, ef.isotime(start),
                           videos, table_box=(0, 4, 16, 12), features=feats, metadata={"seed": 0})


def rules(failures) -> list[str]:
    return sorted({f.rule for f in failures})


def rewrite_csvs(sample, camera, edit):
    data = ef.read_synced_csv(sample / ef.synced_csv_name(camera))
    edit(data)
    ef.write_camera_csvs(sample, camera, data)
    ef.refresh_manifest(sample)


@pytest.fixture
def sample(tmp_path):
    return make_sample(tmp_path)


# --- valid -----------------------------------------------------------------------------

def test_a_valid_sample_and_corpus_pass(sample, tmp_path):
    assert vf.verify_sample(sample) == []
    assert vf.verify_sample(sample, decode_videos=False, vocabulary=["lift", "heavy", "green", "apple"]) == []
    make_sample(tmp_path, number=1, action="push", object_name="blue_plush ball", features=False)
    assert vf.verify_corpus(tmp_path) == []


def test_every_rule_is_documented():
    assert {"min_frames", "camera_csv_rows", "camera_pair", "wav_length", "current_range",
            "position_range", "arm_jump", "stream_alignment", "label", "phonemes",
            "checksum"} <= set(vf.RULES)
    f = vf.Failure("lift/0", "arm_jump", "moved")
    assert str(f) == "lift/0: arm_jump: moved"


# --- EMIL's rules ----------------------------------------------------------------------

def test_fewer_than_100_frames(tmp_path):
    s = make_sample(tmp_path, n_left=99, n_right=99)
    assert rules(vf.verify_sample(s)) == ["min_frames"]


def test_video_frames_must_equal_csv_rows(sample):
    frames = ef.read_video(sample / "right_cam_vision_full.mp4")
    ef.write_video(sample / "right_cam_vision_full.mp4", frames[:-1])
    ef.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["camera_csv_rows"]
    assert "104 frames" in failures[0].detail and "105 rows" in failures[0].detail
    assert rules(vf.verify_sample(sample, decode_videos=False)) == ["camera_csv_rows"]


def test_cameras_may_differ_by_at_most_3_frames(tmp_path):
    assert vf.verify_sample(make_sample(tmp_path, 0, n_left=N, n_right=N + 3)) == []
    assert rules(vf.verify_sample(make_sample(tmp_path, 1, n_left=N, n_right=N + 4))) == ["camera_pair"]


@pytest.mark.parametrize("extra_s, ok", [(0.0, True), (-0.1, False), (3.9, True), (4.2, False)])
def test_wav_lasts_as_long_as_the_video_and_at_most_4_s_more(tmp_path, extra_s, ok):
    s = make_sample(tmp_path, wav_extra_s=extra_s)
    assert rules(vf.verify_sample(s)) == ([] if ok else ["wav_length"])


def test_wav_must_be_stereo_48k_pcm16(sample):
    wav = ef.find_wav(sample)
    audio, _ = ef.read_wav(wav)
    sf.write(wav, audio[:, 0], 48000, subtype="PCM_16", format="WAV")
    ef.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["wav_format"]


def test_currents_within_minus_10_and_1000(sample):
    rewrite_csvs(sample, "left", lambda d: d.currents.__setitem__((30, 2), 1000.5))
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["current_range"]
    assert "left row 30: r_arm_x" in failures[0].detail
    rewrite_csvs(sample, "left", lambda d: d.currents.__setitem__((30, 2), -10.0))
    assert vf.verify_sample(sample) == []


def test_positions_within_180_degrees(sample):
    rewrite_csvs(sample, "right", lambda d: d.positions.__setitem__((7, 8), 181.0))  # head_z
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["position_range"]
    assert "head_z" in failures[0].detail


def test_arm_moves_at_most_10_degrees_per_row(sample):
    def jump(d):
        d.positions[60:, 3] += 10.5  # r_elbow_y steps once by 10.5 deg (+ the small wiggle)
    rewrite_csvs(sample, "right", jump)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["arm_jump"] and "rows 59->60: r_elbow_y" in failures[0].detail


def test_head_motors_may_move_faster(sample):
    rewrite_csvs(sample, "right", lambda d: d.positions.__setitem__((slice(60, None), 9), 60.0))
    assert vf.verify_sample(sample) == []


# --- our rules -------------------------------------------------------------------------

def test_isotimes_must_increase(sample):
    def swap(d):
        d.isotime[10], d.isotime[11] = d.isotime[11], d.isotime[10]
    rewrite_csvs(sample, "left", swap)
    assert rules(vf.verify_sample(sample)) == ["isotime"]


def test_the_wav_must_start_no_later_than_the_first_frame(sample):
    wav = ef.find_wav(sample)
    wav.rename(sample / ef.wav_name(ef.isotime(0.5)))  # 0.1 s after the first frame
    ef.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["isotime"] and "after the first frame" in failures[0].detail


def test_norm_twin_must_match_the_raw_csv(sample):
    path = sample / ef.synced_csv_name("right", norm=True)
    twin = ef.read_synced_csv(path)
    twin.positions[5, 0] += 0.01
    ef.write_synced_csv(path, twin, decimals=8)
    ef.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["norm_twin"] and "row 5" in failures[0].detail


def test_stream_rows_must_equal_the_right_camera_rows(sample):
    feats = ef.read_features(sample)
    ef.write_features(sample, {k: v[:-2] for k, v in feats.items()})
    ef.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["stream_alignment"]
    assert "103 rows" in failures[0].detail


def test_features_must_have_the_documented_keys_and_finite_values(sample):
    feats = ef.read_features(sample)
    feats["sm"][3, 3] = np.nan
    ef.write_npz(sample / ef.FEATURES_FILE, feats)
    ef.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["features"]
    feats["sm"][3, 3] = 0.0
    feats["vi"] = np.zeros((N, 18), np.float32)
    ef.write_npz(sample / ef.FEATURES_FILE, feats)
    ef.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["features"]


def edit_manifest(sample, **changes):
    path = sample / ef.MANIFEST_FILE
    doc = json.loads(path.read_text())
    doc.update(changes)
    path.write_text(json.dumps(doc))


def test_label_must_be_the_action_and_object_words(sample):
    edit_manifest(sample, words=["lift", "green", "apple"])
    assert rules(vf.verify_sample(sample)) == ["label"]


def test_label_words_must_be_in_a_given_vocabulary(sample):
    failures = vf.verify_sample(sample, vocabulary=["lift", "green", "apple"])
    assert rules(failures) == ["label"] and "'heavy'" in failures[0].detail


def test_phonemes_must_be_the_labels_and_in_the_inventory(sample):
    doc = ef.read_manifest(sample)
    edit_manifest(sample, phonemes=doc["phonemes"][:-1] + ["XX"])
    assert rules(vf.verify_sample(sample)) == ["phonemes"]
    edit_manifest(sample, phonemes=doc["phonemes"][:-1] + ["?"])
    assert rules(vf.verify_sample(sample)) == ["phonemes"]


def test_checksums_must_match_and_every_file_be_listed(sample):
    feats = ef.read_features(sample)
    ef.write_features(sample, {k: v + 1 for k, v in feats.items()})
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["checksum"] and "features.npz" in failures[0].detail
    ef.refresh_manifest(sample)
    (sample / "notes.txt").write_text("x")
    assert [f.detail for f in vf.verify_sample(sample)] == ["notes.txt is not listed in the manifest"]


def test_missing_required_files_are_named(sample):
    (sample / "right_cam_synced_data_norm.csv").unlink()
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["checksum", "missing_file"]
    assert any(f.detail == "right_cam_synced_data_norm.csv" for f in failures)


def test_unreadable_files_are_reported_not_raised(sample):
    (sample / "left_cam_synced_data.csv").write_text("garbage\n")
    ef.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["unreadable"]
    (sample / ef.MANIFEST_FILE).write_text("{")
    assert "unreadable" in rules(vf.verify_sample(sample))


def test_folder_must_be_the_manifests_address(sample, tmp_path):
    moved = sample.parent / "7"
    sample.rename(moved)
    assert rules(vf.verify_sample(moved)) == ["address"]
    assert rules(vf.verify_corpus(tmp_path)) == ["address", "db"]


# --- corpus ----------------------------------------------------------------------------

def test_corpus_needs_db_rows_for_exactly_its_samples(sample, tmp_path):
    ef.insert_sample(tmp_path, ef.SampleRow(9, "red car", "push", ef.isotime(0)))
    failures = vf.verify_corpus(tmp_path)
    assert [(f.sample, f.rule) for f in failures] == [("", "db")]
    assert "push/9 has no sample folder" in failures[0].detail
    ef.db_path(tmp_path).unlink()
    assert rules(vf.verify_corpus(tmp_path)) == ["missing_file"]


def test_corpus_reports_stale_tmp_folders(sample, tmp_path):
    import os
    stale = tmp_path / "lift" / f".tmp-4-{os.getpid()}"
    stale.mkdir()
    assert rules(vf.verify_corpus(tmp_path)) == ["stale_tmp"]


def test_samples_with_vi_need_the_corpus_pca(sample, tmp_path):
    feats = ef.read_features(sample)
    feats["vi"] = np.zeros((N, 19), np.float32)
    ef.write_features(sample, feats)
    ef.refresh_manifest(sample)
    assert rules(vf.verify_corpus(tmp_path)) == ["vision_pca"]


def test_a_missing_corpus_is_one_failure(tmp_path):
    assert rules(vf.verify_corpus(tmp_path / "none")) == ["missing_file"]


def test_the_same_sample_regenerates_byte_for_byte(tmp_path):
    a = make_sample(tmp_path / "a")
    b = make_sample(tmp_path / "b")
    assert ef.file_checksums(a) == ef.file_checksums(b)
    assert (a / ef.MANIFEST_FILE).read_bytes() == (b / ef.MANIFEST_FILE).read_bytes()
