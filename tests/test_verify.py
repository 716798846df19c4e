"""Integrity rules: a valid sample passes; each corruption trips exactly its rule."""
from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf
from fakes import write_fake_sample

from collect import layout
from collect.corpus import sample_db
from collect.corpus import verify as vf
from collect.plan.corpus_plan import PlanError
from collect.sample import features_file, sample_manifest, sim_clock, synced_csv, video_file, wav_file
from collect.sample.checks import RULES

N = 105  # frames: above EMIL's minimum of 100
LEAD_S = 0.4  # the audio starts 0.4 s before the video


def make_sample(corpus, number=0, n_left=N, n_right=N, wav_extra_s=0.8, action="lift",
                object_name="heavy_green apple", features=True):
    """A sample written by the production writer; the left camera then cut or extended to
    ``n_left`` rows and frames, features.npz removed without ``features``."""
    d = write_fake_sample(corpus, number, action, object_name, n=n_right, lead=LEAD_S,
                          audio_extra_s=max(n_left - n_right, 0) / sim_clock.FPS + wav_extra_s - LEAD_S)
    if n_left != n_right:
        data = synced_csv.read_synced_csv(d / layout.synced_csv_name("left"))
        rows = np.resize(np.arange(n_right), n_left)
        stamps = sim_clock.frame_isotimes(sim_clock.sample_clock_offset_s(number) + LEAD_S, n_left)
        synced_csv.write_camera_csvs(d, "left", synced_csv.SyncedData(
            data.positions[rows], data.currents[rows], stamps, [data.touch_isotime[r] for r in rows],
            data.touch_count[rows], data.touch_xyz[rows]))
        for view in layout.VIDEO_VIEWS:
            video = d / layout.video_name("left", view)
            video_file.write_video(video, video_file.read_video(video)[rows])
    if not features:
        (d / layout.FEATURES_FILE).unlink()
    sample_manifest.refresh_manifest(d)
    return d


def finished(corpus, objects="heavy_green apple,blue_plush ball", actions="lift,push"):
    """The plan of a corpus in ``corpus`` (its settings written) and a callable that runs
    the corpus finishing steps (db, packed sets, manifest) once its samples are written."""
    from collect.plan.corpus_plan import make_plan, write_settings
    from collect.plan.finishing import finish_corpus

    plan = make_plan(corpus, objects=objects, actions=actions, trials=1, features=False, workers=1,
                     resolution="32x24")
    write_settings(plan)
    return plan, lambda: finish_corpus(plan, quiet=True)


def rules(failures) -> list[str]:
    return sorted({f.rule for f in failures})


def rewrite_csvs(sample, camera, edit):
    data = synced_csv.read_synced_csv(sample / layout.synced_csv_name(camera))
    edit(data)
    synced_csv.write_camera_csvs(sample, camera, data)
    sample_manifest.refresh_manifest(sample)


@pytest.fixture
def sample(tmp_path):
    return make_sample(tmp_path)


# --- valid -----------------------------------------------------------------------------

def test_a_valid_sample_and_corpus_pass(tmp_path):
    _, finish = finished(tmp_path)
    sample = make_sample(tmp_path)
    assert vf.verify_sample(sample) == []
    assert vf.verify_sample(sample, decode_videos=False, vocabulary=["lift", "heavy", "green", "apple"]) == []
    make_sample(tmp_path, number=1, action="push", object_name="blue_plush ball")
    finish()
    assert vf.verify_corpus(tmp_path) == ([], 2)


def test_every_rule_is_documented():
    assert {"min_frames", "camera_csv_rows", "camera_pair", "wav_length", "current_range",
            "position_range", "arm_jump", "stream_alignment", "label", "phonemes",
            "checksum"} <= set(RULES)
    f = vf.Failure("lift/0", "arm_jump", "moved")
    assert str(f) == "lift/0: arm_jump: moved"


# --- EMIL's rules ----------------------------------------------------------------------

def test_fewer_than_100_frames(tmp_path):
    s = make_sample(tmp_path, n_left=99, n_right=99)
    assert rules(vf.verify_sample(s)) == ["min_frames"]


def test_video_frames_must_equal_csv_rows(sample):
    frames = video_file.read_video(sample / "right_cam_vision_full.mp4")
    video_file.write_video(sample / "right_cam_vision_full.mp4", frames[:-1])
    sample_manifest.refresh_manifest(sample)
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
    wav = wav_file.find_wav(sample)
    audio, _ = wav_file.read_wav(wav)
    sf.write(wav, audio[:, 0], 48000, subtype="PCM_16", format="WAV")
    sample_manifest.refresh_manifest(sample)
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
    wav = wav_file.find_wav(sample)
    wav.rename(sample / layout.wav_name(sim_clock.isotime(0.5)))  # 0.1 s after the first frame
    sample_manifest.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["isotime"] and "after the first frame" in failures[0].detail


def test_norm_twin_must_match_the_raw_csv(sample):
    path = sample / layout.synced_csv_name("right", norm=True)
    twin = synced_csv.read_synced_csv(path)
    twin.positions[5, 0] += 0.01
    synced_csv.write_synced_csv(path, twin, decimals=8)
    sample_manifest.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["norm_twin"] and "row 5" in failures[0].detail


def test_stream_rows_must_equal_the_right_camera_rows(sample):
    feats = features_file.read_features(sample)
    features_file.write_features(sample, {k: v[:-2] for k, v in feats.items()})
    sample_manifest.refresh_manifest(sample)
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["stream_alignment"]
    assert "103 rows" in failures[0].detail


def test_features_must_have_the_documented_keys_and_finite_values(sample):
    feats = features_file.read_features(sample)
    feats["sm"][3, 3] = np.nan
    features_file.write_npz(sample / layout.FEATURES_FILE, feats)
    sample_manifest.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["features"]
    feats["sm"][3, 3] = 0.0
    feats["vi"] = np.zeros((N, 18), np.float32)
    features_file.write_npz(sample / layout.FEATURES_FILE, feats)
    sample_manifest.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["features"]


def edit_manifest(sample, **changes):
    path = sample / layout.MANIFEST_FILE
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
    doc = sample_manifest.read_manifest(sample)
    edit_manifest(sample, phonemes=doc["phonemes"][:-1] + ["XX"])
    assert rules(vf.verify_sample(sample)) == ["phonemes"]
    edit_manifest(sample, phonemes=doc["phonemes"][:-1] + ["?"])
    assert rules(vf.verify_sample(sample)) == ["phonemes"]


def test_checksums_must_match_and_every_file_be_listed(sample):
    feats = features_file.read_features(sample)
    features_file.write_features(sample, {k: v + 1 for k, v in feats.items()})
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["checksum"] and "features.npz" in failures[0].detail
    sample_manifest.refresh_manifest(sample)
    (sample / "notes.txt").write_text("x")
    assert [f.detail for f in vf.verify_sample(sample)] == ["notes.txt is not listed in the manifest"]


def test_missing_required_files_are_named(sample):
    (sample / "right_cam_synced_data_norm.csv").unlink()
    failures = vf.verify_sample(sample)
    assert rules(failures) == ["checksum", "missing_file"]
    assert any(f.detail == "right_cam_synced_data_norm.csv" for f in failures)


def test_unreadable_files_are_reported_not_raised(sample):
    (sample / "left_cam_synced_data.csv").write_text("garbage\n")
    sample_manifest.refresh_manifest(sample)
    assert rules(vf.verify_sample(sample)) == ["unreadable"]
    (sample / layout.MANIFEST_FILE).write_text("{")
    assert "unreadable" in rules(vf.verify_sample(sample))


def test_folder_must_be_the_manifests_address(tmp_path):
    _, finish = finished(tmp_path)
    sample = make_sample(tmp_path)
    finish()
    moved = sample.parent / "7"
    sample.rename(moved)
    assert rules(vf.verify_sample(moved)) == ["address"]
    assert rules(vf.verify_corpus(tmp_path)[0]) == ["address", "corpus_manifest", "db", "packed"]


# --- corpus ----------------------------------------------------------------------------

@pytest.fixture
def corpus(tmp_path):
    """A finished corpus of one sample (lift/0)."""
    _, finish = finished(tmp_path)
    make_sample(tmp_path)
    finish()
    assert vf.verify_corpus(tmp_path) == ([], 1)
    return tmp_path


def test_corpus_needs_db_rows_for_exactly_its_samples(corpus):
    from collect.corpus.sample_db import write_db

    rows = sample_db.read_samples(corpus) + [sample_db.SampleRow(9, "red car", "push", sim_clock.isotime(0))]
    write_db(corpus, rows)
    failures = [f for f in vf.verify_corpus(corpus)[0] if f.rule != "corpus_manifest"]
    assert [(f.sample, f.rule) for f in failures] == [("", "db")]
    assert "push/9 has no sample folder" in failures[0].detail
    layout.db_path(corpus).unlink()
    assert rules(vf.verify_corpus(corpus)[0]) == ["corpus_manifest", "missing_file"]


def test_corpus_reports_stale_tmp_files_and_folders(corpus):
    import os
    (corpus / "lift" / f".tmp-{os.getpid()}-4").mkdir()
    (corpus / "packed" / ".tmp-999999-original.npz").write_bytes(b"")  # pid 999999: not running
    failures = vf.verify_corpus(corpus)[0]
    assert rules(failures) == ["stale_tmp"] and len(failures) == 2


def test_samples_with_vi_need_the_corpus_pca(corpus):
    sample = corpus / "lift" / "0"
    feats = features_file.read_features(sample)
    feats["vi"] = np.zeros((N, 19), np.float32)
    features_file.write_features(sample, feats)
    sample_manifest.refresh_manifest(sample)
    assert "vision_pca" in rules(vf.verify_corpus(corpus)[0])


def test_the_corpus_manifest_and_packed_sets_are_checked(corpus):
    (corpus / "manifest.json").unlink()
    assert rules(vf.verify_corpus(corpus)[0]) == ["corpus_manifest"]


def test_a_folder_that_is_no_corpus_is_bad_input(tmp_path, cli_error):
    with pytest.raises(PlanError, match="does not exist"):
        vf.verify_corpus(tmp_path / "none")
    with pytest.raises(PlanError, match="is empty"):
        vf.verify_corpus(tmp_path)
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(PlanError, match="holds no corpus"):
        vf.verify_corpus(tmp_path)
    assert "holds no corpus" in cli_error(["verify", str(tmp_path)])
    assert "is not a folder" in cli_error(["verify", str(tmp_path / "notes.txt")])
    assert "does not exist" in cli_error(["verify", str(tmp_path / "none")])


def test_a_failing_corpus_exits_1(corpus, capsys):
    from collect.cli import main

    assert main(["verify", str(corpus)]) == 0
    (corpus / "manifest.json").unlink()
    assert main(["verify", str(corpus)]) == 1
    assert "corpus_manifest" in capsys.readouterr().out


def test_the_same_sample_regenerates_byte_for_byte(tmp_path):
    a = make_sample(tmp_path / "a")
    b = make_sample(tmp_path / "b")
    assert sample_manifest.file_checksums(a) == sample_manifest.file_checksums(b)
    assert (a / layout.MANIFEST_FILE).read_bytes() == (b / layout.MANIFEST_FILE).read_bytes()
