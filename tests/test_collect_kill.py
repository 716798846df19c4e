"""A real crash: SIGKILL the whole process group of `collect run` as soon as the first
sample folder appears, run the same command again, and compare with an uninterrupted run
array for array (heavy: three tiny samples recorded about twice, ~2-3 minutes)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_collect_run import assert_same_corpus

from collect import layout

ARGS = ["--objects", "big_yellow die,blue_plush ball", "--actions", "push,pull", "--trials", "1",
        "--resolution", "64x48", "--no-teacher-camera", "--vgg-weights", "random", "--vgg-size", "32", "--quiet"]


def command(out: Path, workers: int) -> list[str]:
    return [sys.executable, "-m", "collect", "run", "--out", str(out), *ARGS, "--workers", str(workers)]


@pytest.mark.heavy
def test_killed_run_resumes_to_the_same_corpus(tmp_path):
    reference = tmp_path / "reference"
    subprocess.run(command(reference, 1), check=True, capture_output=True)  # 1 worker: also 1 vs 2
    killed = tmp_path / "killed"
    proc = subprocess.Popen(command(killed, 2), start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not layout.list_sample_dirs(killed) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 1 <= len(layout.list_sample_dirs(killed)) < 4 and not (killed / "manifest.json").exists()
    subprocess.run(command(killed, 1), check=True, capture_output=True)
    assert_same_corpus(reference, killed)
