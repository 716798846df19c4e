"""Shared fixtures: a headless world per test (one PyBullet client per process at a time)."""
from __future__ import annotations

import signal

import pytest

from nico_sim.world import World

# A test run started in the background of a non-interactive shell (`make test &`, nohup) has
# SIGINT ignored, and the commands its tests start would inherit that and never see the
# Ctrl-C the interrupt tests send: give them Python's default, as a terminal's job has it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config, items):
    """The Ray files' tests get the ``ray`` mark: ``make test`` runs them after the rest, in one
    process of their own (the rest runs in two pytest-xdist processes, a test file in one), so
    a Ray cluster never shares the machine with another test."""
    for item in items:
        if item.path.stem.startswith("test_ray"):
            item.add_marker(pytest.mark.ray)


@pytest.fixture
def world():
    w = World(seed=0)
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def one_thread():
    """Run a test with one torch thread (the machine's 2 cores are shared; results are
    reproducible bit for bit at one thread)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# `python -m collect run --out DIR` + these: 2 samples (big_yellow die: push, lift) at 48x36 with the
# teacher camera and visual features (random VGG16 at 32 px in fp32: the same on every CPU).
TINY_CORPUS_ARGS = ["--objects", "big_yellow die", "--actions", "push,lift", "--trials", "1",
                    "--resolution", "48x36", "--vgg-weights", "random", "--vgg-size", "32",
                    "--vgg-precision", "fp32", "--workers", "1", "--quiet"]


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory):
    """The corpus of TINY_CORPUS_ARGS (about a minute on 2 cores), shared by the view, export and
    corpus-identity tests."""
    from collect.cli import main

    out = tmp_path_factory.mktemp("tiny") / "corpus"
    assert main(["run", "--out", str(out), *TINY_CORPUS_ARGS]) == 0
    return out


@pytest.fixture(scope="session")
def synthetic_run(tmp_path_factory):
    """A finished phonetic run (2 splits, 6 epochs) on a 40-sample synthetic corpus, shared by
    the diagnose and lexicon tests."""
    from collect.corpus.synthetic import make_synthetic_corpus
    from model.cli import main

    root = tmp_path_factory.mktemp("synthetic_run")
    corpus = make_synthetic_corpus(root / "corpus", 40, 0, max_len=60)
    out = root / "run"
    assert main(["train", "--corpus", str(corpus), "--splits", "2", "--epochs", "6", "--out", str(out),
                 "--no-progress", "--threads", "1"]) == 0
    return out


@pytest.fixture
def cli_error(capsys):
    """Run `python -m collect ARGV` expecting exit code 2 and one `error:` line on stderr; returns the line."""
    from collect.cli import main

    def run(argv: list[str]) -> str:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), err
        return err[0]

    return run
