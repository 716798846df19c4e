"""--engine ray on a local Ray cluster (127.0.0.1, 2 CPUs, started and stopped here): the corpus
and the tables equal the local ones; a worker killed mid-sample costs a retry; a sample's own
error is reported once and the others go on; without Ray, one `error:` line."""
from __future__ import annotations

import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from test_collect_run import TINY, assert_same_corpus

from collect.cli import main

TASK_TITLE = b"ray::record_job_ray"  # a Ray worker's process title while it runs a sample


@pytest.fixture(scope="module")
def ray_cluster():
    from collect.ray_engine import cluster

    with cluster(None, 2) as ray:
        yield ray


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "corpus"
    assert main(["run", "--out", str(out), *TINY, "--workers", "1"]) == 0
    return out


def ray_run(out: Path, *extra: str) -> int:
    return main(["run", "--out", str(out), *TINY, "--workers", "2", "--engine", "ray", *extra])


def test_ray_corpus_is_the_local_one(ray_cluster, local, tmp_path, capsys):
    out = tmp_path / "corpus"
    assert ray_run(out) == 0
    assert "2 recorded now, 0 failed; corpus holds 2" in capsys.readouterr().out
    assert_same_corpus(local, out)


def _task_pids() -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if Path(f"/proc/{entry}/cmdline").read_bytes().startswith(TASK_TITLE):
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_worker_killed_mid_sample_costs_a_retry(ray_cluster, local, tmp_path, capsys):
    killed: list[int] = []
    partial = tmp_path / "corpus" / "push"

    def kill_one():  # once a sample has started writing (its temp folder exists), kill its worker
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not killed:
            if partial.is_dir() and any(p.name.startswith(".tmp-") for p in partial.iterdir()):
                pids = _task_pids()
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    assert ray_run(tmp_path / "corpus") == 0
    killer.join()
    assert killed, "no worker was running a sample"
    assert "2 recorded now, 0 failed" in capsys.readouterr().out
    assert_same_corpus(local, tmp_path / "corpus")  # no leftover of the killed writer either


def test_own_error_reported_once_and_the_rest_resumes(ray_cluster, local, tmp_path, capsys):
    out = tmp_path / "corpus"
    shutil.copytree(local, out)
    shutil.rmtree(out / "push" / "20")  # an interrupted run: push/20 still to record
    (out / "manifest.json").unlink()
    shutil.rmtree(out / "pull")
    (out / "pull").write_text("in the way")  # pull/21 fails where it writes, as on a full disk
    assert ray_run(out) == 1
    text = capsys.readouterr().out
    failed = [line for line in text.splitlines() if "FAILED" in line]
    assert len(failed) == 1 and "pull/21: NotADirectoryError" in failed[0], text
    assert "1 recorded now, 1 failed" in text
    for name in (local / "push" / "20").iterdir():  # vi: a PCA over push/20 alone
        if name.name not in ("features.npz", "manifest.json"):
            assert (out / "push" / "20" / name.name).read_bytes() == name.read_bytes()


def test_table_on_ray_equals_local(ray_cluster, tmp_path, capsys):
    from collect.corpus.synthetic import make_synthetic_corpus
    from model.cli import main as model_main

    corpus = make_synthetic_corpus(tmp_path / "c", 12, seed=3, max_len=10, teacher_variants=0)
    args = ["table2", "--corpus", str(corpus), "--splits", "2", "--epochs", "2", "--patience", "2",
            "--no-progress", "--threads", "1", "--jobs", "2"]
    assert model_main([*args, "--out", str(tmp_path / "local")]) == 0
    assert model_main([*args, "--out", str(tmp_path / "ray"), "--engine", "ray"]) == 0
    for name in ("table2.md", "table2.csv"):
        assert (tmp_path / "ray" / name).read_text() == (tmp_path / "local" / name).read_text()


def test_no_ray_installed_is_one_error_line(monkeypatch, tmp_path, cli_error, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    line = cli_error(["run", "--out", str(tmp_path / "c"), *TINY, "--engine", "ray"])
    assert "pip install -e '.[ray]'" in line
    from model.cli import main as model_main

    assert model_main(["table2", "--corpus", str(tmp_path), "--engine", "ray"]) == 2
    assert "pip install -e '.[ray]'" in capsys.readouterr().err
