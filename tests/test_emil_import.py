"""`python -m collect import-emil`: a folder in the real recorder's layout, written here with
sqlite3, csv, soundfile and OpenCV only (no project writer), brought into a corpus that
`collect verify` passes and `model train` trains on.

The fixture (64x48 frames, 112-118 frames per sample, two objects x two actions):
push/1 red car from PNG frames only (CSVs with pandas' index column), lift/2 blue ball from
the converted mp4s (a 24-bit wav), push/3 blue ball breaks EMIL's frame-count rule
(camera2 holds 3 pictures fewer than its CSV rows), lift/4 red car from the full mp4s only
(no table videos; the left CSV one row shorter than the right).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import sqlite3
import subprocess
import sys
from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
import soundfile as sf

W, H = 64, 48
MOTORS = ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z", "r_wrist_x",
          "r_indexfingers_x", "r_thumb_x", "head_z", "head_y")
COLUMNS = ([f"{m}_pos" for m in MOTORS] + [f"{m}_cur" for m in MOTORS]
           + ["isotime", "touch_isotime", "touch_count", "touch_x", "touch_y", "touch_z"])
# number, db object name, action, frames (right, left), source of frames, wav subtype, pandas index column
SAMPLES = (
    (1, "red car", "push", (112, 112), "png", "PCM_16", True),
    (2, "blue ball", "lift", (118, 118), "mp4", "PCM_24", False),
    (3, "blue ball", "push", (115, 115), "png-short", "PCM_16", False),
    (4, "red car", "lift", (116, 115), "mp4-full", "PCM_16", False),
)
VALID = {"push/1": ("push", "red car"), "lift/2": ("lift", "blue ball"), "lift/4": ("lift", "red car")}
BROKEN = "push/3"
COLOURS = {"red car": (220, 30, 30), "blue ball": (30, 40, 220)}


def _frames(n: int, obj: str, action: str, eye: str) -> np.ndarray:
    """RGB frames: a coloured square moving right (push) or up (lift); the left eye's
    raw pictures upside down, as NICO's left camera delivers them."""
    out = np.full((n, H, W, 3), 90, np.uint8)
    out[:, H // 2:] = (140, 110, 70)  # the table
    for k in range(n):
        t = k / n
        x = int(8 + 30 * t) if action == "push" else 24
        y = 26 if action == "push" else int(28 - 18 * t)
        out[k, y:y + 10, x:x + 10] = COLOURS[obj]
        out[k, 2:6, 2:6] = 255 if eye == "right" else 0  # tells the eyes apart
    if eye == "left":
        out = out[:, ::-1, ::-1]
    return np.ascontiguousarray(out)


def _write_pngs(folder: Path, frames: np.ndarray) -> None:
    folder.mkdir(parents=True)
    for k, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"picture-{k + 1}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))


def _write_mp4(path: Path, frames: np.ndarray) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (frames.shape[2], frames.shape[1]))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


def _table(frames: np.ndarray) -> np.ndarray:
    """convertVision.sh's table crop, computed here as the shell script does (bc, $(( )))."""
    fw, fh = int(W / 1.875), int(H / 1.40625)
    tw, th = int(fw / 1.28), int(fh / 1.28)
    x0, y0 = (W - tw) // 2, (H - th) // 6 * 5
    return np.ascontiguousarray(frames[:, y0:y0 + th, x0:x0 + tw])


def _write_csv(path: Path, n: int, start: datetime, action: str, index_column: bool) -> None:
    t = np.arange(n) / n
    swing = np.sin(np.pi * t) * (25.0 if action == "push" else 40.0)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(([""] if index_column else []) + COLUMNS)
        for k in range(n):
            pos = [-10 + swing[k], 5 + swing[k] / 2, 20.0, -40 + swing[k] / 3, 0.0, 10.0, -50.0, -60.0, 0.0, -20.0]
            cur = [120 + 2 * swing[k], 200.0, 150.0, 90.0, 40.0, 30.0, 60.0, 50.0, 10.0, 20.0]
            stamp = start + timedelta(seconds=k / 30)
            touch = stamp + timedelta(milliseconds=3)
            row = [f"{v:.4f}" for v in pos + cur] + [stamp.isoformat(), touch.isoformat(), str(3 * k),
                                                     "0.01", "-0.02", f"{0.1 * t[k]:.4f}"]
            w.writerow(([str(k)] if index_column else []) + row)


def make_recorder_folder(root: Path) -> Path:
    """A folder as NICO's multimodal recorder leaves it (see the module docstring)."""
    root.mkdir(parents=True)
    conn = sqlite3.connect(root / "multimodal_experiment.db")
    conn.execute("CREATE TABLE sample (sample_number INTEGER PRIMARY KEY, object_name VARCHAR(20), "
                 "action VARCHAR(20), timecode VARCHAR(30))")
    epoch = datetime(2018, 8, 14, 10, 0, 0, 123456)
    for number, obj, action, (n_right, n_left), source, subtype, index_column in SAMPLES:
        start = epoch + timedelta(minutes=number)
        conn.execute("INSERT INTO sample VALUES (?, ?, ?, ?)", (number, obj, action, start.isoformat()))
        d = root / action / str(number)
        d.mkdir(parents=True)
        wav_start = start - timedelta(seconds=0.4)
        n_audio = int((0.4 + n_right / 30 + 1.0) * 48000)
        tone = 0.2 * np.sin(2 * np.pi * (300 if action == "push" else 700) * np.arange(n_audio) / 48000)
        sf.write(d / f"{wav_start.isoformat()}.wav", np.stack([tone, 0.5 * tone], 1), 48000, subtype=subtype)
        _write_csv(d / "right_cam_synced_data.csv", n_right, start, action, index_column)
        _write_csv(d / "left_cam_synced_data.csv", n_left, start + timedelta(milliseconds=7), action, index_column)
        for eye, n, folder in (("left", n_left, "camera1"), ("right", n_right, "camera2")):
            frames = _frames(n, obj, action, eye)
            if source.startswith("png"):
                _write_pngs(d / folder, frames[:n - 3] if (source == "png-short" and eye == "right") else frames)
            else:
                turned = np.ascontiguousarray(frames[:, ::-1, ::-1]) if eye == "left" else frames
                _write_mp4(d / f"{eye}_cam_vision_full.mp4", turned)
                if source == "mp4":
                    _write_mp4(d / f"{eye}_cam_vision_table.mp4", _table(turned))
    conn.commit()
    conn.close()
    return root


IMPORT_ARGS = ["--vgg-weights", "random", "--vgg-size", "32", "--vgg-precision", "fp32", "--workers", "1",
               "--quiet"]


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The fixture folder imported once: (src, corpus, exit code, stdout)."""
    from collect.cli import main

    base = tmp_path_factory.mktemp("emil")
    src = make_recorder_folder(base / "recording")
    out = base / "corpus"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["import-emil", str(src), "--out", str(out), *IMPORT_ARGS])
    return src, out, rc, buf.getvalue()


def _tree(folder: Path) -> dict[str, object]:
    """Every file's bytes (the packed sets' arrays: their zip headers carry a write time)."""
    out: dict[str, object] = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and ".collect" not in p.parts:
            if p.suffix == ".npz" and p.parent.name == "packed":
                with np.load(p) as z:
                    out[p.name] = {k: z[k].tobytes() for k in z.files}
            else:
                out[p.relative_to(folder).as_posix()] = p.read_bytes()
    return out


def test_import_skips_the_broken_sample_naming_it_and_the_rule(imported):
    _, out, rc, text = imported
    assert rc == 1  # a sample was skipped
    skipped = [line for line in text.splitlines() if "SKIPPED" in line]
    assert skipped and all(BROKEN in line for line in skipped), text
    assert any("camera_csv_rows" in line and "right_cam" in line for line in skipped), text
    assert sorted(f"{d.parent.name}/{d.name}" for d in out.glob("*/[0-9]*") if d.is_dir()) == sorted(VALID)
    assert "3 imported now, 1 skipped; corpus holds 3" in text


def test_the_imported_corpus_passes_verify(imported, capsys):
    from collect.cli import main

    _, out, _, _ = imported
    assert main(["verify", str(out)]) == 0, capsys.readouterr().out
    assert "3 samples pass every rule" in capsys.readouterr().out


def test_packed_sets_hold_the_labels_and_streams(imported):
    from collect.packed import load_packed

    src, out, _, _ = imported
    packed = load_packed(out)
    ids = [str(i) for i in packed.sample_id]
    assert sorted(ids) == sorted(VALID)
    for i, sid in enumerate(ids):
        action, obj = VALID[sid]
        assert str(packed.labels[i]) == " ".join([action, *obj.split()])
        assert [str(w) for w in packed.words[i] if str(w)] == [action, *obj.split()]
        with open(src / sid / "right_cam_synced_data.csv") as fh:
            rows = sum(1 for _ in fh) - 1
        assert int(packed.lengths[i]) == rows
    n, t = len(ids), int(packed.lengths.max())
    assert packed.au.shape == (n, t, 13) and packed.sm.shape == (n, t, 16) and packed.vi.shape == (n, t, 19)
    assert np.isfinite(packed.vi).all() and packed.vi[:, :int(packed.lengths.min())].std() > 0
    assert len(load_packed(out, teacher=True).sample_id) == 12 * n
    settings = json.loads((out / ".collect" / "settings.json").read_text())
    assert settings["vgg_view"] == "table" and settings["emil_source"] == str(src.resolve())


def test_eyes_and_views_come_from_the_right_files(imported):
    from collect.sample.video_file import read_video

    src, out, _, _ = imported
    right_png = cv2.cvtColor(cv2.imread(str(src / "push/1/camera2/picture-1.png")), cv2.COLOR_BGR2RGB)
    left_png = cv2.cvtColor(cv2.imread(str(src / "push/1/camera1/picture-1.png")), cv2.COLOR_BGR2RGB)
    right = read_video(out / "push/1/right_cam_vision_full.mp4", 1)[0].astype(int)
    left = read_video(out / "push/1/left_cam_vision_full.mp4", 1)[0].astype(int)
    # camera2 is the right eye as it is; camera1 the left eye, turned by 180 degrees as convertVision.sh does
    assert np.abs(right - right_png).mean() < 8 < np.abs(right - right_png[::-1, ::-1]).mean()
    assert np.abs(left - left_png[::-1, ::-1]).mean() < 8 < np.abs(left - left_png).mean()
    for sid in VALID:
        table = read_video(out / sid / "right_cam_vision_table.mp4")
        with open(src / sid / "right_cam_synced_data.csv") as fh:
            assert len(table) == sum(1 for _ in fh) - 1
        assert table.shape[1:3] == _table(np.zeros((1, H, W, 3), np.uint8)).shape[1:3]
    manifest = json.loads((out / "lift/2/manifest.json").read_text())
    assert manifest["source"]["folder"] == "lift/2" and manifest["source"]["db_object_name"] == "blue ball"
    assert manifest["source"]["videos"] == {"left": "mp4", "right": "mp4"}
    assert json.loads((out / "lift/4/manifest.json").read_text())["source"]["videos"]["right"].startswith("mp4,")


def test_model_trains_on_the_imported_corpus(imported, tmp_path):
    from model.cli import main as model_main

    _, out, _, _ = imported
    run = tmp_path / "run"
    assert model_main(["train", "--corpus", str(out), "--splits", "1", "--epochs", "2", "--out", str(run),
                       "--no-progress", "--threads", "1"]) == 0
    assert any(run.rglob("*.json"))


def test_a_second_run_changes_nothing(imported, capsys):
    from collect.cli import main

    src, out, _, _ = imported
    before = _tree(out)
    assert main(["import-emil", str(src), "--out", str(out), *IMPORT_ARGS]) == 1
    text = capsys.readouterr().out
    assert "3 already imported, 0 imported now, 1 skipped" in text and BROKEN in text
    assert _tree(out) == before


def test_bad_input_is_one_error_line_and_nothing_written(imported, tmp_path, cli_error):
    src, out, _, _ = imported
    fresh = tmp_path / "new"
    assert "does not exist" in cli_error(["import-emil", str(tmp_path / "nowhere"), "--out", str(fresh)])
    (tmp_path / "plain" / "push" / "1").mkdir(parents=True)
    assert "multimodal_experiment.db" in cli_error(["import-emil", str(tmp_path / "plain"), "--out", str(fresh)])
    assert "object" in cli_error(["import-emil", str(src), "--out", str(fresh), "--vgg-view", "object"])
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert "not an import of" in cli_error(["import-emil", str(src), "--out", str(other)])
    for column, value, allowed in (("action", "grab", "push, pull, lift, scoot"), ("object_name", "teddy bear", "red car")):
        bad = tmp_path / f"bad-{column}"
        bad.mkdir()
        (bad / "push" / "1").mkdir(parents=True)
        conn = sqlite3.connect(bad / "multimodal_experiment.db")
        conn.execute("CREATE TABLE sample (sample_number INTEGER PRIMARY KEY, object_name VARCHAR(20), "
                     "action VARCHAR(20), timecode VARCHAR(30))")
        row = {"object_name": "red car", "action": "push"} | {column: value}
        conn.execute("INSERT INTO sample VALUES (1, ?, ?, '2018-08-14T10:00:00')", (row["object_name"], row["action"]))
        conn.commit()
        conn.close()
        line = cli_error(["import-emil", str(bad), "--out", str(fresh)])
        assert value in line and allowed in line
    assert not fresh.exists() and (other / "notes.txt").read_text() == "mine" and sorted(os.listdir(other)) == ["notes.txt"]


def test_an_import_of_another_source_is_refused(imported, tmp_path, cli_error):
    _, out, _, _ = imported
    other = make_recorder_folder(tmp_path / "other-recording")
    before = _tree(out)
    assert "not an import of" in cli_error(["import-emil", str(other), "--out", str(out)])
    assert _tree(out) == before


def test_simulator_commands_refuse_an_imported_corpus(imported, cli_error):
    """`collect run` and `collect features` would plan simulated samples into it: refused."""
    _, out, _, _ = imported
    before = _tree(out)
    cli_error(["features", str(out), "--vgg-weights", "random", "--quiet"])
    cli_error(["run", "--out", str(out), "--objects", "red car", "--actions", "push", "--trials", "1", "--quiet"])
    assert _tree(out) == before


def test_a_killed_import_resumes(tmp_path, capsys):
    from collect.cli import main

    src = make_recorder_folder(tmp_path / "recording")
    out = tmp_path / "corpus"
    env = dict(os.environ, NICO_COLLECT_KILL_AT=f"{out.name}/lift/4", OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "collect", "import-emil", str(src), "--out", str(out), *IMPORT_ARGS],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -9, proc.stderr
    assert not (out / "lift" / "4").exists() and list((out / "lift").glob(".tmp-*"))  # killed before the rename
    assert main(["import-emil", str(src), "--out", str(out), *IMPORT_ARGS]) == 1
    assert "1 already imported, 2 imported now, 1 skipped" in capsys.readouterr().out
    assert main(["verify", str(out)]) == 0
    assert not list(out.rglob(".tmp-*"))


def test_the_touch_rule_of_the_recorder():
    from collect.emil_import.rules import touch_failures
    from collect.sample.synced_csv import SyncedData

    def data(stamps):
        n = len(stamps)
        return SyncedData(np.zeros((n, 10)), np.zeros((n, 10)), [f"2018-01-01T00:00:{k:02d}" for k in range(n)],
                          stamps, np.zeros(n), np.zeros((n, 3)))

    fresh = [f"t{k}" for k in range(20)]
    assert touch_failures("push/1", {"right": data(fresh)}) == []
    assert touch_failures("push/1", {"right": data([""] * 20)}) == []  # no reading is no repeat
    three_in_a_row = fresh[:5] + ["t4"] * 3 + fresh[8:]
    (f,) = touch_failures("push/1", {"left": data(three_in_a_row)})
    assert (f.sample, f.rule) == ("push/1", "touch_repeat") and "in a row" in f.detail
    spread = [f"t{k // 2}" for k in range(14)]  # 7 single repeats
    assert [x.rule for x in touch_failures("push/1", {"right": data(spread)})] == ["touch_repeat"]
