"""End to end: a tiny corpus recorded with 1 and 2 workers, resumed after a simulated
crash, verified, and read back through the packed-set loader."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from collect import layout
from collect.cli import main
from collect.corpus import sample_db
from collect.corpus.info import corpus_info
from collect.sample import features_file, synced_csv, video_file

TINY = ["--objects", "big_yellow die", "--actions", "push,pull", "--trials", "1", "--resolution", "64x48",
        "--no-teacher-camera", "--vgg-weights", "random", "--vgg-size", "32", "--quiet"]
WALL_TIME_PARTS = (".collect/timings",)


def run(out: Path, *extra: str) -> int:
    return main(["run", "--out", str(out), *TINY, *extra])


def corpus_files(corpus: Path) -> dict[str, Path]:
    """Every file of a corpus except the per-run wall-time records."""
    out = {}
    for p in sorted(corpus.rglob("*")):
        rel = p.relative_to(corpus).as_posix()
        if p.is_file() and not rel.startswith(WALL_TIME_PARTS):
            out[rel] = p
    return out


def assert_same_corpus(a: Path, b: Path) -> None:
    fa, fb = corpus_files(a), corpus_files(b)
    assert sorted(fa) == sorted(fb)
    differ = []
    for rel in fa:
        if rel.startswith("packed/"):  # zip headers carry the write time: compare the arrays
            with np.load(fa[rel]) as za, np.load(fb[rel]) as zb:
                assert sorted(za.files) == sorted(zb.files), rel
                differ += [f"{rel}:{k}" for k in za.files if not np.array_equal(za[k], zb[k])]
        elif fa[rel].read_bytes() != fb[rel].read_bytes():
            differ.append(rel)
    assert differ == []


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("w1") / "corpus"
    assert run(out, "--workers", "1") == 0
    return out


def test_corpus_layout(one_worker):
    c = one_worker
    dirs = layout.list_sample_dirs(c)
    assert [f"{d.parent.name}/{d.name}" for d in dirs] == ["pull/21", "push/20"]
    rows = sample_db.read_samples(c)
    assert [(r.action, r.sample_number, r.object_name) for r in rows] == [
        ("push", 20, "big_yellow die"), ("pull", 21, "big_yellow die")]
    for d in dirs:
        names = {p.name for p in d.iterdir()}
        assert {"left_cam_synced_data.csv", "right_cam_synced_data_norm.csv", "left_cam_vision_table.mp4",
                "right_cam_vision_full.mp4", "right_cam_boxes.csv", "meta.json", "features.npz"} <= names
        assert len(list(d.glob("*.wav"))) == 1
        meta = json.loads((d / "meta.json").read_text())
        assert meta["label"] == f"{d.parent.name} big yellow die"
        assert meta["object"]["category"] == "die" and meta["resolution"] == [64, 48]
        feats = features_file.read_features(d)
        rows_right = synced_csv.read_synced_csv(d / layout.synced_csv_name("right")).n_rows
        assert {k: v.shape[0] for k, v in feats.items()} == {k: rows_right for k in feats}
        assert feats["vi"].shape[1] == 19 and feats["mfcc"].shape[1] == 13
        assert video_file.count_video_frames(d / layout.video_name("right")) == rows_right
    manifest = json.loads((c / "manifest.json").read_text())
    assert manifest["vision_weights"] == "random:seed=0" and manifest["n_samples"] == 2
    assert "big" in manifest["vocabulary"] and len(manifest["phoneme_inventory"]) == 44


def test_packed_sets_load(one_worker):
    from collect.packed import load_packed

    orig = load_packed(one_worker)
    teach = load_packed(one_worker, teacher=True)
    assert orig.modalities == ("au", "sm", "vi") and orig.n_pairs == 2
    assert teach.n_pairs == 24
    assert sorted(set(teach.sample_id)) == sorted(orig.sample_id)
    # pair 0 of each sample is the original; the 12 pairs of a sample are distinct
    for sid in orig.sample_id:
        rows = np.flatnonzero(teach.sample_id == sid)
        i = int(np.flatnonzero(orig.sample_id == sid)[0])
        assert np.array_equal(teach.sm[rows[0]], orig.sm[i]) and teach.labels[rows[0]] == orig.labels[i]
        keys = {(str(teach.labels[r]), teach.sm[r].tobytes()) for r in rows}
        assert len(keys) == 12


def test_two_workers_give_the_same_corpus(one_worker, tmp_path):
    out = tmp_path / "corpus"
    assert run(out, "--workers", "2") == 0
    assert_same_corpus(one_worker, out)


def test_resume_after_a_crash_finishes_the_same_corpus(one_worker, tmp_path):
    """State a kill can leave: one sample done (no db row yet), a half-written sample folder
    of a dead writer, stale temp files, no packed sets / corpus manifest."""
    out = tmp_path / "corpus"
    shutil.copytree(one_worker, out)
    shutil.rmtree(out / "pull" / "21")
    next((out / ".collect" / "fc6").glob("*/pull-21.npy")).unlink()
    dead = out / "pull" / ".tmp-999999-21"  # pid 999999: not running
    dead.mkdir()
    (dead / "left_cam_synced_data.csv").write_text("partial")
    (out / "packed" / "teacher.npz").unlink()
    (out / "manifest.json").unlink()
    (out / layout.DB_FILE).unlink()
    (out / ".tmp-999999-manifest.json").write_text("partial")
    (out / "packed" / ".tmp-999999-original.npz").write_text("partial")
    assert run(out, "--workers", "1") == 0
    assert_same_corpus(one_worker, out)


def test_features_added_later_give_the_corpus_recorded_with_them(one_worker, tmp_path):
    """Recording without visual features, then `collect features` with the same settings,
    gives the corpus a run with features writes (vi, packed sets, manifest, settings)."""
    out = tmp_path / "corpus"
    assert run(out, "--workers", "2", "--no-features") == 0
    from collect.packed import load_packed

    assert load_packed(out).vi is None
    assert main(["features", str(out), "--vgg-weights", "random", "--vgg-size", "32", "--quiet"]) == 0
    assert_same_corpus(one_worker, out)


def test_features_with_other_settings_change_vi_and_are_recorded(one_worker, tmp_path):
    out = tmp_path / "corpus"
    shutil.copytree(one_worker, out)
    before = features_file.read_features(out / "push" / "20")["vi"]
    assert main(["features", str(out), "--vgg-weights", "random", "--vgg-size", "32", "--vgg-view", "full",
                 "--vgg-precision", "fp32", "--workers", "1", "--quiet"]) == 0
    after = features_file.read_features(out / "push" / "20")["vi"]
    assert after.shape == before.shape and not np.allclose(after, before)
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["vision_view"], manifest["vision_precision"]) == ("full", "fp32")
    assert manifest["settings"]["vgg_view"] == "full"
    caches = sorted(p.name for p in (out / ".collect" / "fc6").iterdir())
    assert len(caches) == 2 and any(c.startswith("full-32px-fp32-") for c in caches)
    # a run with the old settings into this corpus is refused before any work
    assert run(out, "--workers", "1") == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["features", str(out), "--vgg-view", "sideways"])
    assert exit_info.value.code == 2
    assert main(["features", str(tmp_path / "nothing-here")]) == 2


def test_verify_reports_corruption(one_worker, tmp_path, capsys):
    out = tmp_path / "corpus"
    shutil.copytree(one_worker, out)
    main(["verify", str(out)])
    clean = capsys.readouterr().out
    # known sim behaviour (reported to the lead): only these rules may fire on a fresh corpus
    fired = {line.split(": ")[1] for line in clean.splitlines() if ": " in line and not line.startswith("ok")}
    assert fired <= {"current_range", "arm_jump"}
    csv_path = out / "push" / "20" / layout.synced_csv_name("left")
    csv_path.write_text(csv_path.read_text().replace("\n", "\n", 1)[:-200])
    (out / "pull" / "21" / layout.video_name("left", "table")).unlink()
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "push/20: checksum: left_cam_synced_data.csv" in text
    assert "pull/21: checksum: left_cam_vision_table.mp4 is listed in the manifest but missing" in text
    (out / "manifest.json").unlink()
    assert main(["verify", str(out)]) == 1
    assert "<corpus>: corpus_manifest: manifest.json is missing" in capsys.readouterr().out


def test_info_lists_counts_and_settings(one_worker, capsys):
    assert main(["info", str(one_worker)]) == 0
    text = capsys.readouterr().out
    assert "2 samples" in text and "push 1" in text and "pull 1" in text
    assert "64x48" in text and "random:seed=0" in text and "packed/teacher.npz: 24 pairs" in text


def test_info_sums_the_recording_time_of_the_samples_there(one_worker, tmp_path, capsys):
    timings = sorted((one_worker / ".collect" / "timings").glob("*.json"))
    walls = [json.loads(p.read_text())["wall_s"] for p in timings]
    assert len(walls) == 2 and min(walls) > 0
    info = corpus_info(one_worker)["recording"]
    assert info["samples"] == 2
    assert info["worker_hours"] * 3600 == pytest.approx(sum(walls))
    assert sum(info["stage_share"].values()) == pytest.approx(1.0)
    assert main(["info", str(one_worker)]) == 0
    assert f"recording time: 2 samples timed, {sum(walls) / 3600:.2f} worker-hours" in capsys.readouterr().out
    out = tmp_path / "corpus"  # a sample whose timing is gone is not counted, nor a timing without its sample
    shutil.copytree(one_worker, out)
    timings_copy = sorted((out / ".collect" / "timings").glob("*.json"))
    timings_copy[0].unlink()
    shutil.copy(timings_copy[1], timings_copy[1].with_name("push-999.json"))
    info = corpus_info(out)["recording"]
    assert info["samples"] == 1 and info["worker_hours"] * 3600 == pytest.approx(walls[1])
    for p in (out / ".collect" / "timings").glob("*.json"):
        p.unlink()
    assert corpus_info(out)["recording"] is None
    assert main(["info", str(out)]) == 0
    assert "recording time" not in capsys.readouterr().out
