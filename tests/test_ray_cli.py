"""`collect run --engine ray --ray-address` to a real cluster started as a user starts one
(`ray start --head` on a free port, its own temporary folder), through the command line in a
subprocess: the corpus equals a local run's, file by file, and the cluster is left running
as it was found (the command disconnects, it does not stop a cluster it did not start)."""
from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from conftest import TINY_CORPUS_ARGS
from test_collect_run import assert_same_corpus
from test_ray_address import free_port

REPO = Path(__file__).resolve().parent.parent
RAY = str(Path(sys.executable).with_name("ray"))  # this environment's, so its workers run this Python


# Ray >= 2.61 authenticates every cluster with a token shared by its nodes and clients
# (`ray get-auth-token --generate` writes one to ~/.ray/auth_token); here one for this module
TOKEN = {"RAY_AUTH_TOKEN": secrets.token_hex(16)}
HEADER = ("visual features: ", "corpus ")  # the lines `collect run` prints before it connects


def _ray(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([RAY, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **TOKEN})


def _collect(out: Path, address: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "collect", "run", "--out", str(out), *TINY_CORPUS_ARGS,
                           "--engine", "ray", "--ray-address", address], cwd=REPO, capture_output=True,
                          text=True, timeout=900, env={**os.environ, **env})


@pytest.fixture(scope="module")
def ray_head():
    """A head node of 2 CPUs on 127.0.0.1:PORT, stopped after the module."""
    port = free_port()
    temp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    started = _ray("start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
                   "--include-dashboard", "false", "--temp-dir", temp, "--disable-usage-stats")
    assert started.returncode == 0, started.stderr
    try:
        yield f"127.0.0.1:{port}"
    finally:
        _ray("stop", "--force")
        shutil.rmtree(temp, ignore_errors=True)


def test_collect_run_on_a_running_head_is_the_local_corpus_and_leaves_the_head_up(ray_head, tiny_corpus, tmp_path):
    out = tmp_path / "corpus"
    done = _collect(out, ray_head, TOKEN)
    assert done.returncode == 0, done.stderr
    assert "2 recorded now, 0 failed; corpus holds 2" in done.stdout
    assert "Traceback" not in done.stderr
    assert_same_corpus(tiny_corpus, out)
    status = _ray("status", "--address", ray_head)
    assert status.returncode == 0 and "2.0 CPU" in status.stdout, status.stdout + status.stderr


def test_collect_run_without_the_clusters_token_is_one_error_line(ray_head, tmp_path):
    out = tmp_path / "corpus"
    t0 = time.monotonic()
    done = _collect(out, ray_head, {"RAY_AUTH_TOKEN": secrets.token_hex(16)})  # another cluster's token
    errors = [ln for ln in done.stderr.splitlines() if ln.startswith("error: ")]
    # besides: the header, and Ray's own C++ log line of the refused call ("[<time> W <pid> ...]")
    others = [ln for ln in done.stderr.splitlines() if ln and not ln.startswith(("error: ", "[", *HEADER))]
    assert done.returncode == 2 and len(errors) == 1 and others == [], done.stderr
    assert "Traceback" not in done.stderr
    assert errors[0].startswith(f"error: --ray-address {ray_head}: cannot connect") and "token" in errors[0]
    assert time.monotonic() - t0 < 120
    assert not any(p.name.isdigit() for p in out.rglob("*"))  # no sample written
