"""Faults a user meets, and what the corpus tools do with them.

- damaged files: ``collect verify`` (with and without ``--fast``) names the sample and the
  file of a truncated mp4, a truncated wav, a zero-byte CSV, an edited CSV row and a
  missing frame folder, and exits 1; with the sample manifest rewritten to match (a user
  who "repaired" the checksums) the content rules still catch each damage;
- a sample folder that another writer (an orphaned worker of a killed run) renamed into
  place while this one wrote the same sample: replaced whole, never a failure;
- the driver of ``collect run`` killed alone (SIGKILL, as the OOM killer does): its
  workers end with it, nothing goes on writing into the corpus;
- a worker killed mid-sample: the sample is recorded again in a fresh pool, the run ends
  normally (exit 0) and says so, and the corpus verifies;
- a sample whose recording raises: named with its error, exit 1, the other samples and
  the corpus files written and sound;
- the disk full while a sample or a corpus file is written: one error naming the path,
  nothing half-written left as if complete, and a rerun finishes the corpus.
"""
from __future__ import annotations

import dataclasses
import errno
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_CORPUS_ARGS
from fakes import SETTINGS, write_fake_sample
from test_cli_interrupts import COLLECT_ARGS, _cli, _err, _group, _start, _wait_for, _workers
from test_collect_run import assert_same_corpus
from test_verify import finished, make_sample

from collect import atomic, layout
from collect.corpus import verify as vf
from collect.plan.vision_step import write_vi
from collect.sample import sample_manifest
from collect.sample.features_file import read_features

# ---------------------------------------------------------------------------------------
# damaged files
# ---------------------------------------------------------------------------------------


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])


def _edit_csv_row(path: Path) -> None:
    lines = path.read_text().splitlines(keepends=True)
    cells = lines[5].split(",")
    cells[1] = str(float(cells[1]) + 7.25)  # a motor position of one row
    lines[5] = ",".join(cells)
    path.write_text("".join(lines))


DAMAGES = {
    "truncated mp4": (lambda d: _truncate(d / layout.video_name("right", "full")),
                      layout.video_name("right", "full")),
    "truncated wav": (lambda d: _truncate(next(d.glob("*.wav")), 0.6), ".wav"),
    "zero-byte csv": (lambda d: (d / layout.synced_csv_name("left")).write_bytes(b""),
                      layout.synced_csv_name("left")),
    "edited csv row": (lambda d: _edit_csv_row(d / layout.synced_csv_name("right")),
                       layout.synced_csv_name("right")),
}


@pytest.fixture
def png_corpus(tmp_path):
    """A finished corpus of two fake samples written with raw PNG frames (lift/0, push/1)."""
    _, finish = finished(tmp_path)
    settings = dataclasses.replace(SETTINGS, png_frames=True)
    write_fake_sample(tmp_path, 0, "lift", "heavy_green apple", n=105, settings=settings)
    write_fake_sample(tmp_path, 1, "push", "blue_plush ball", n=105, settings=settings)
    finish()
    assert vf.verify_corpus(tmp_path) == ([], 2)
    return tmp_path


def _verify_cli(corpus: Path, fast: bool, capsys) -> tuple[int, list[str]]:
    from collect.cli import main

    code = main(["verify", str(corpus), *(["--fast"] if fast else [])])
    return code, capsys.readouterr().out.splitlines()


@pytest.mark.parametrize("fast", [False, True], ids=["decode", "fast"])
@pytest.mark.parametrize("damage", [*DAMAGES, "missing frame folder"])
def test_verify_names_the_sample_and_file_of_a_damaged_file(png_corpus, damage, fast, capsys):
    sample = png_corpus / "lift" / "0"
    if damage == "missing frame folder":
        folder = layout.PNG_FOLDERS["right"]
        for png in (sample / folder).iterdir():
            png.unlink()
        (sample / folder).rmdir()
        named = f"{folder}/picture-1.png"
    else:
        hurt, named = DAMAGES[damage]
        hurt(sample)
    code, lines = _verify_cli(png_corpus, fast, capsys)
    assert code == 1
    hits = [line for line in lines if line.startswith("lift/0: ") and named in line]
    assert hits, lines
    assert not any(line.startswith("push/1: ") for line in lines), "the sound sample was blamed"


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_content_rules_catch_damage_behind_rewritten_checksums(png_corpus, damage):
    """The sample manifest rewritten after the damage: the checksums agree, the file's own
    rules must still fail it, naming the file, in both verify modes."""
    sample = png_corpus / "lift" / "0"
    hurt, named = DAMAGES[damage]
    hurt(sample)
    sample_manifest.refresh_manifest(sample)
    for decode in (True, False):
        failures = vf.verify_sample(sample, decode_videos=decode)
        assert failures and all(f.sample == "lift/0" for f in failures)
        assert any(named in f.detail or named in f.rule for f in failures) or any(
            f.rule in {"unreadable", "wav_length", "norm_twin", "camera_csv_rows"} for f in failures), failures


# ---------------------------------------------------------------------------------------
# a folder renamed into place by another writer
# ---------------------------------------------------------------------------------------

def test_a_sample_folder_another_writer_put_in_place_meanwhile_is_replaced_whole(tmp_path):
    final = tmp_path / "push" / "3"
    final.parent.mkdir()
    with atomic.atomic_dir(final) as tmp:
        (tmp / "mine.txt").write_text("complete")
        final.mkdir()  # the other writer's rename, while this one writes
        (final / "theirs.txt").write_text("complete too")
    assert sorted(p.name for p in final.iterdir()) == ["mine.txt"]
    assert sorted(p.name for p in final.parent.iterdir()) == ["3"]  # nothing aside, no temporary


# ---------------------------------------------------------------------------------------
# killed driver, killed worker
# ---------------------------------------------------------------------------------------

def test_the_workers_end_with_a_driver_killed_alone(tmp_path):
    """SIGKILL of the driver process only (not its group): the worker gets SIGKILL from the
    kernel when its parent dies; no process of the run remains and no sample folder appears
    afterwards (an orphan would finish its sample into the corpus)."""
    corpus, log = tmp_path / "corpus", tmp_path / "run"
    proc = _start(_cli("collect", "run", "--out", str(corpus), *COLLECT_ARGS), log)
    try:
        _wait_for("progress line", lambda: "recording" in _err(log), proc)
        _wait_for("worker process", lambda: _workers(proc.pid), proc, timeout=60)
        time.sleep(1.0)  # the worker is past its start-up, into the sample
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while _group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _group(proc.pid) == {}, "a worker outlived its driver"
        time.sleep(2.0)
        assert layout.list_sample_dirs(corpus) == []
    finally:
        if _group(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_worker_killed_mid_sample_is_replaced_and_the_run_completes(tmp_path):
    corpus, log = tmp_path / "corpus", tmp_path / "run"
    proc = _start(_cli("collect", "run", "--out", str(corpus), *COLLECT_ARGS), log)
    try:
        _wait_for("progress line", lambda: "recording" in _err(log), proc)
        _wait_for("worker process", lambda: _workers(proc.pid), proc, timeout=60)
        time.sleep(1.0)
        for pid in _workers(proc.pid):
            os.kill(pid, signal.SIGKILL)
        code = proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = Path(f"{log}.out").read_text()
    assert code == 0, _err(log) + out
    assert "a worker process died" in out and "recorded again" in out, out
    assert len(layout.list_sample_dirs(corpus)) == 2
    assert vf.verify_corpus(corpus) == ([], 2)


def record_job_failing_push(corpus: str, job, settings):
    """``record_job`` whose simulation raises for the push sample (in the worker)."""
    import nico_sim.recording as recording
    from collect.plan import runner

    if job.action != "push":
        return runner.record_job(corpus, job, settings)

    def broken(*args, **kwargs):
        raise RuntimeError("the simulated arm fell off")

    real, recording.record_sample = recording.record_sample, broken
    try:
        return runner.record_job(corpus, job, settings)
    finally:
        recording.record_sample = real


def test_a_sample_whose_recording_raises_is_named_and_the_rest_is_sound(tmp_path, monkeypatch, capsys):
    from collect.cli import main
    from collect.plan import runner

    monkeypatch.setattr(runner, "record_job", record_job_failing_push)
    corpus = tmp_path / "corpus"
    code = main(["run", "--out", str(corpus), *COLLECT_ARGS, "--quiet"])
    out = capsys.readouterr().out
    assert code == 1, out
    assert "FAILED push/" in out and "the simulated arm fell off" in out, out
    dirs = layout.list_sample_dirs(corpus)
    assert [d.parent.name for d in dirs] == ["lift"]
    failures, n = vf.verify_corpus(corpus)
    assert n == 1
    # the one finding: the corpus manifest records the failed sample as missing
    assert [(f.rule, "push/" in f.detail) for f in failures] == [("corpus_manifest", True)], failures


# ---------------------------------------------------------------------------------------
# a full disk
# ---------------------------------------------------------------------------------------

def _no_space_for(target: str, monkeypatch) -> None:
    """os.replace and os.rename raise ENOSPC when they would put a path containing
    ``target`` in place (what a full filesystem does to the last write before it)."""
    real_replace, real_rename = os.replace, os.rename

    def full(real):
        def wrapped(src, dst, *a, **k):
            if target in str(dst):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
            return real(src, dst, *a, **k)
        return wrapped

    monkeypatch.setattr(os, "replace", full(real_replace))
    monkeypatch.setattr(os, "rename", full(real_rename))


def test_a_full_disk_while_packing_names_the_path_and_a_rerun_finishes(tmp_path, monkeypatch, capsys):
    plan, finish = finished(tmp_path)
    make_sample(tmp_path, 0, action="lift", object_name="heavy_green apple")
    make_sample(tmp_path, 1, action="push", object_name="blue_plush ball")
    with monkeypatch.context() as m:
        _no_space_for("packed", m)
        with pytest.raises(OSError) as raised:
            finish()
    assert raised.value.errno == errno.ENOSPC and "packed" in str(raised.value)
    assert not (tmp_path / layout.CORPUS_MANIFEST).exists()  # not complete, and not claimed to be
    assert atomic.stale_temps(tmp_path) == []  # no temporary left behind by the failed write
    finish()
    assert vf.verify_corpus(tmp_path) == ([], 2)


def test_a_full_disk_while_a_sample_is_written_leaves_no_sample_folder(tmp_path, monkeypatch):
    with monkeypatch.context() as m:
        _no_space_for("/lift/0", m)
        with pytest.raises(OSError) as raised:
            write_fake_sample(tmp_path, 0, "lift", "heavy_green apple", n=105)
    assert raised.value.errno == errno.ENOSPC and "lift/0" in str(raised.value)
    assert not (tmp_path / "lift" / "0").exists()
    assert list((tmp_path / "lift").iterdir()) == []  # the temporary folder removed too
    write_fake_sample(tmp_path, 0, "lift", "heavy_green apple", n=105)
    assert vf.verify_sample(tmp_path / "lift" / "0") == []


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs mounted at ``tmp_path/disk`` (1 MiB; ``resize(mib)`` grows it), unmounted after;
    a real filesystem that fills up. Needs root (CI runs as root); elsewhere the wrapper tests
    above stand in."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)],
                                           capture_output=True).returncode != 0:
        pytest.skip("mounting a tmpfs needs root")

    def resize(mib: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={mib}m", str(disk)], check=True)

    yield disk, resize
    subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(disk: Path, leave_bytes: int) -> Path:
    """A ballast file that leaves about ``leave_bytes`` free on ``disk``."""
    ballast = disk / "ballast"
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    with open(ballast, "wb") as f:
        f.truncate(0)
        f.write(b"\0" * max(0, free - leave_bytes))
    return ballast


def test_a_real_full_disk_stops_the_run_with_one_error_line_and_a_rerun_finishes(small_disk):
    disk, resize = small_disk
    corpus = disk / "corpus"
    args = [a if a != "push,lift" else "lift" for a in COLLECT_ARGS] + ["--quiet"]
    run = lambda: subprocess.run(_cli("collect", "run", "--out", str(corpus), *args), capture_output=True,
                                 text=True, timeout=600, cwd=Path(__file__).resolve().parents[1])
    # recording: the sample (about 6 MB) does not fit in 1 MiB
    first = run()
    errors = [ln for ln in first.stderr.splitlines() if ln.startswith("error: ")]
    assert first.returncode == 1 and len(errors) == 1, first.stderr
    assert "No space left on device" in errors[0] and str(corpus) in errors[0] and "lift/22" in errors[0]
    assert "Traceback" not in first.stderr
    assert not (corpus / "lift" / "22").exists() and atomic.stale_temps(corpus) == []
    assert not (corpus / layout.CORPUS_MANIFEST).exists()
    # space freed: the same command finishes the corpus
    resize(64)
    assert run().returncode == 0
    assert vf.verify_corpus(corpus) == ([], 1)
    packed = {p.name: p.read_bytes() for p in (corpus / "packed").iterdir()}
    # the finishing steps on a full disk: packing fails, named; nothing claims to be complete
    for p in (corpus / "packed").iterdir():
        p.unlink()
    (corpus / layout.CORPUS_MANIFEST).unlink()
    ballast = _fill(disk, 64 * 1024)
    full = run()
    errors = [ln for ln in full.stderr.splitlines() if ln.startswith("error: ")]
    assert full.returncode == 1 and len(errors) == 1 and "No space left on device" in errors[0], full.stderr
    assert str(corpus) in errors[0] and "Traceback" not in full.stderr
    assert not (corpus / layout.CORPUS_MANIFEST).exists() and atomic.stale_temps(corpus) == []
    ballast.unlink()
    assert run().returncode == 0
    assert {p.name: p.read_bytes() for p in (corpus / "packed").iterdir()} == packed
    assert vf.verify_corpus(corpus) == ([], 1)


# ---------------------------------------------------------------------------------------
# kills in the finishing steps
# ---------------------------------------------------------------------------------------

# stage -> the path whose putting in place is killed (NICO_COLLECT_KILL_AT); None: the corpus manifest
KILL_STAGES = {"vision (vi into a sample)": "features.npz", "vision (the PCA)": layout.VISION_PCA_FILE,
               "packing": "packed/teacher.npz", "manifest": None}


@pytest.mark.parametrize("stage", list(KILL_STAGES))
def test_a_run_killed_in_a_finishing_step_resumes_to_the_same_corpus(tiny_corpus, tmp_path, stage):
    """SIGKILL of `collect run` while it writes the stage's file (the samples all present: only
    the finishing steps run, the vision step forced), then the same command: the corpus equals
    the uninterrupted one, file by file (packed sets by content)."""
    corpus = tmp_path / "corpus"
    shutil.copytree(tiny_corpus, corpus)
    layout.state_path(corpus, layout.VISION_STATE).unlink()  # vision redone, from the fc6 cache
    for d in layout.list_sample_dirs(corpus):  # with every sample's vi to be written again
        write_vi(d, np.zeros_like(read_features(d)["vi"]))
    (corpus / layout.CORPUS_MANIFEST).unlink()
    target = KILL_STAGES[stage] or str(corpus / layout.CORPUS_MANIFEST)
    cmd = _cli("collect", "run", "--out", str(corpus), *TINY_CORPUS_ARGS)
    repo = Path(__file__).resolve().parents[1]
    killed = subprocess.run(cmd, env={**os.environ, atomic.KILL_AT_ENV: target}, cwd=repo,
                            capture_output=True, text=True, timeout=600)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert not (corpus / layout.CORPUS_MANIFEST).exists()
    assert [p.name for p in atomic.stale_temps(corpus)] != []  # the write that was cut, left behind
    resumed = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert atomic.stale_temps(corpus) == []
    assert_same_corpus(tiny_corpus, corpus)
