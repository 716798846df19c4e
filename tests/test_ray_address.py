"""--ray-address to a port where nothing listens: one `error:` line and exit 2, at once (Ray's
own connection retries would last minutes), from both command lines, nothing written."""
from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from collect.ray_engine import RayUnavailable, check_reachable

REPO = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], cwd=REPO, capture_output=True, text=True, timeout=180)


def test_check_reachable_names_the_address():
    port = free_port()
    with pytest.raises(RayUnavailable, match=f"--ray-address 127.0.0.1:{port}: nothing answers there"):
        check_reachable(f"127.0.0.1:{port}")
    with pytest.raises(RayUnavailable, match="expected HOST:PORT"):
        check_reachable("127.0.0.1")
    with socket.socket() as server:  # a listening port passes
        server.bind(("127.0.0.1", 0))
        server.listen()
        check_reachable(f"127.0.0.1:{server.getsockname()[1]}")
        check_reachable(f"ray://127.0.0.1:{server.getsockname()[1]}")


def test_collect_run_to_an_unreachable_cluster_is_one_error_line(tmp_path):
    address = f"127.0.0.1:{free_port()}"
    out = tmp_path / "corpus"
    done = run_cli("-m", "collect", "run", "--out", str(out), "--objects", "red car", "--actions", "push",
                   "--trials", "1", "--vgg-weights", "random", "--engine", "ray", "--ray-address", address,
                   "--quiet")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: --ray-address") and address in lines[0], lines
    assert not out.exists() or not any(p.name.isdigit() for p in out.rglob("*"))  # no sample written


def test_model_table_to_an_unreachable_cluster_is_one_error_line(tmp_path):
    corpus = tmp_path / "c"
    assert run_cli("-m", "model", "synth", "--out", str(corpus), "--samples", "8", "--max-len", "12").returncode == 0
    address = f"127.0.0.1:{free_port()}"
    done = run_cli("-m", "model", "table2", "--corpus", str(corpus), "--splits", "1", "--epochs", "1",
                   "--engine", "ray", "--ray-address", address, "--out", str(tmp_path / "t"), "--no-progress")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and "nothing answers there" in lines[0] and address in lines[0], lines
