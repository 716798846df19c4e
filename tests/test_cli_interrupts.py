"""The command lines' lock and interrupt paths as a user meets them: the real CLIs in
subprocesses (``python -m collect`` / ``python -m model``, cwd the repository, this
environment), their exit codes and what they print on stderr.

- ``collect run`` on a corpus that another run is writing: one ``error:`` line naming the
  corpus, exit 2, nothing written;
- Ctrl-C, i.e. SIGINT to the whole process group (a terminal sends it to the driver and its
  workers), and ``kill -INT`` of the driver alone: exit 130 with "run the same command
  again", no traceback, no process of the run left; (heavy) after Ctrl-C mid-corpus the same
  command finishes a corpus identical to an uninterrupted one, and a second run started
  while the first records is refused as above;
- Ctrl-C during ``model train``: exit 130 with "--resume"; ``--resume`` with the same options
  finishes with the results.json of an uninterrupted run (same thread count: training is
  deterministic for a given thread count).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import TINY_CORPUS_ARGS

from collect import layout

REPO = Path(__file__).resolve().parents[1]
# the tiny corpus's command with its progress bar (the "recording" line tells when recording
# starts; --quiet changes nothing in the corpus)
COLLECT_ARGS = [a for a in TINY_CORPUS_ARGS if a != "--quiet"]
COLLECT_MESSAGE = "interrupted: run the same command again to finish the corpus"
# `make train-quick`'s corpus, training with a checkpoint every 2 epochs on one thread
TRAIN_EPOCHS = 30


def _cli(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def _start(argv: list[str], log: Path) -> subprocess.Popen:
    """Start a command in its own session (its own process group, as a terminal's job);
    stdout and stderr go to ``log``.out / ``log``.err."""
    return subprocess.Popen(argv, cwd=REPO, env=dict(os.environ), start_new_session=True,
                            stdout=open(f"{log}.out", "w"), stderr=open(f"{log}.err", "w"))


def _run(argv: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=REPO, env=dict(os.environ), capture_output=True, text=True, timeout=timeout)


def _err(log: Path) -> str:
    return Path(f"{log}.err").read_text()


def _wait_for(what: str, cond, proc: subprocess.Popen, timeout: float = 600) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, f"the command ended (exit {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} after {timeout:.0f} s"
        time.sleep(0.05)


def _group(pgid: int) -> dict[int, str]:
    """pid -> command line of every live process of process group ``pgid`` (zombies, already
    ended and waiting to be reaped, are not counted)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # ended meanwhile
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            found[int(entry.name)] = cmdline
    return found


def _workers(pgid: int) -> dict[int, str]:
    return {pid: cmd for pid, cmd in _group(pgid).items() if "spawn_main" in cmd}


def _interrupt(proc: subprocess.Popen, whole_group: bool, timeout: float = 120) -> int:
    """SIGINT to the process group (Ctrl-C) or to the process alone (kill -INT); its exit code."""
    if whole_group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, signal.SIGINT)
    return proc.wait(timeout=timeout)


def _assert_group_gone(pgid: int, grace: float = 10.0) -> None:
    """Nothing of the run still running (a few seconds allowed for processes that end by themselves)."""
    deadline = time.monotonic() + grace
    while _group(pgid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _group(pgid) == {}, "processes of the run were left behind"


def _snapshot(root: Path) -> dict[str, tuple]:
    return {p.relative_to(root).as_posix(): (p.is_dir(), p.stat().st_size, p.stat().st_mtime_ns,
                                             None if p.is_dir() else p.read_bytes())
            for p in sorted(root.rglob("*"))}


def _assert_refused(result: subprocess.CompletedProcess, corpus: Path) -> None:
    lines = result.stderr.splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(corpus) in lines[0], lines
    assert "another collect run" in lines[0]
    assert result.stdout == ""


# ---------------------------------------------------------------------------------------
# collect run
# ---------------------------------------------------------------------------------------

def test_a_corpus_another_run_writes_is_refused(tmp_path):
    """The lock held here exactly as a run holds it (its settings written, its lock taken, as
    at the start of ``collect run``); the second run changes nothing."""
    from collect.plan.corpus_plan import make_plan, write_settings
    from collect.plan.runner import _lock

    corpus = tmp_path / "corpus"
    write_settings(make_plan(corpus, objects="big_yellow die", actions="push,lift", trials=1, resolution="48x36",
                             vgg_weights="random", vgg_size=32, vgg_precision="fp32", workers=1))
    lock = _lock(corpus)
    try:
        before = _snapshot(corpus)
        result = _run(_cli("collect", "run", "--out", str(corpus), *TINY_CORPUS_ARGS), timeout=120)
        after = _snapshot(corpus)
    finally:
        lock.close()
    _assert_refused(result, corpus)
    assert after == before, "the refused run wrote into the corpus"


@pytest.mark.parametrize("whole_group", [True, False], ids=["ctrl-c", "kill-int-driver"])
def test_an_interrupted_run_stops_with_its_workers(tmp_path, whole_group):
    """Interrupted as soon as its worker runs (before any sample is complete): exit 130 and
    the message at once, the worker stopped, not left to finish its sample."""
    corpus, log = tmp_path / "corpus", tmp_path / "run"
    proc = _start(_cli("collect", "run", "--out", str(corpus), *COLLECT_ARGS), log)
    try:
        _wait_for("progress line", lambda: "recording" in _err(log), proc)
        _wait_for("worker process", lambda: _workers(proc.pid), proc, timeout=60)
        code = _interrupt(proc, whole_group)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = _err(log)
    assert code == 130, err
    assert err.rstrip().endswith(COLLECT_MESSAGE) and "Traceback" not in err, err
    _assert_group_gone(proc.pid)
    assert layout.list_sample_dirs(corpus) == []  # stopped mid-sample: no folder, only temporary files
    assert not (corpus / layout.CORPUS_MANIFEST).exists()


@pytest.mark.heavy
def test_ctrl_c_mid_corpus_then_the_same_command_finishes_it(tmp_path, tiny_corpus):
    """Ctrl-C once the first sample is complete; meanwhile a second run on the same corpus is
    refused; the same command again gives the corpus of an uninterrupted run (``tiny_corpus``,
    the same arguments), compared as the corpus-identity test compares (every file, packed sets
    by content, build fingerprints and wall times left out); about 2 minutes on 2 cores besides
    ``tiny_corpus``."""
    from test_corpus_identity import corpus_digests

    corpus, log = tmp_path / "corpus", tmp_path / "run"
    command = _cli("collect", "run", "--out", str(corpus), *COLLECT_ARGS)
    proc = _start(command, log)
    try:
        _wait_for("progress line", lambda: "recording" in _err(log), proc)
        second = _run(_cli("collect", "run", "--out", str(corpus), *TINY_CORPUS_ARGS), timeout=120)
        _wait_for("sample folder", lambda: layout.list_sample_dirs(corpus), proc)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        code = _interrupt(proc, whole_group=True)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    _assert_refused(second, corpus)
    err = _err(log)
    assert code == 130, err
    assert err.rstrip().endswith(COLLECT_MESSAGE) and "Traceback" not in err, err
    _assert_group_gone(proc.pid)
    assert len(layout.list_sample_dirs(corpus)) == 1 and not (corpus / layout.CORPUS_MANIFEST).exists()

    again = _run(command)
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    assert "1 already present, 1 recorded now, 0 failed" in again.stdout, again.stdout
    want, got = corpus_digests(tiny_corpus), corpus_digests(corpus)
    assert sorted(got) == sorted(want)
    assert [rel for rel in want if got[rel] != want[rel]] == []


# ---------------------------------------------------------------------------------------
# model train
# ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def synth_corpus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "corpus"
    result = _run(_cli("model", "synth", "--out", str(out), "--samples", "40", "--max-len", "120"))
    assert result.returncode == 0, result.stderr
    return out


def _train(corpus: Path, run_dir: Path, *extra: str) -> list[str]:
    return _cli("model", "train", "--corpus", str(corpus), "--splits", "2", "--epochs", str(TRAIN_EPOCHS),
                "--checkpoint-every", "2", "--out", str(run_dir), "--no-progress", "--threads", "1", *extra)


@pytest.fixture(scope="module")
def train_reference(synth_corpus, tmp_path_factory) -> dict:
    """results.json of a training run never interrupted."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    reference = _run(_train(synth_corpus, run_dir))
    assert reference.returncode == 0, reference.stderr
    return json.loads((run_dir / "results.json").read_text())


def test_ctrl_c_in_training_then_resume_gives_the_uninterrupted_results(synth_corpus, train_reference, tmp_path):
    """Ctrl-C after the first checkpoint (epoch 2), before the last epoch; ``--resume`` with the
    same options; results.json equals the one of a run that was never interrupted."""

    run_dir, log = tmp_path / "run", tmp_path / "train"
    proc = _start(_train(synth_corpus, run_dir), log)
    try:
        _wait_for("checkpoint", lambda: (run_dir / "checkpoint.pt").is_file(), proc)
        code = _interrupt(proc, whole_group=True)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = _err(log)
    assert code == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err, err
    assert not (run_dir / "results.json").exists(), "the run finished before it was interrupted"
    assert "interrupted during epoch" in (run_dir / "train.log").read_text()
    _assert_group_gone(proc.pid)

    resumed = _run(_train(synth_corpus, run_dir, "--resume"))
    assert resumed.returncode == 0, resumed.stderr
    assert "Traceback" not in resumed.stderr
    assert json.loads((run_dir / "results.json").read_text()) == train_reference


def test_training_killed_mid_epoch_then_resume_gives_the_uninterrupted_results(synth_corpus, train_reference,
                                                                             tmp_path):
    """SIGKILL (no chance to save anything) after a checkpoint, mid-epoch; ``--resume`` goes on
    from the last checkpoint to the results of a run never interrupted."""
    run_dir, log = tmp_path / "run", tmp_path / "train"
    proc = _start(_train(synth_corpus, run_dir), log)
    try:
        _wait_for("the epoch after a checkpoint", lambda: " epoch 5 " in _log_text(run_dir), proc, timeout=300)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not (run_dir / "results.json").exists(), "the run finished before it was killed"
    _assert_group_gone(proc.pid)
    resumed = _run(_train(synth_corpus, run_dir, "--resume"))
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((run_dir / "results.json").read_text()) == train_reference


def _log_text(run_dir: Path) -> str:
    path = run_dir / "train.log"
    return path.read_text() if path.is_file() else ""
