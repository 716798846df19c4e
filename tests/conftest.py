"""Shared fixtures: a headless world per test (one PyBullet client per process at a time)."""
from __future__ import annotations

import pytest

from nico_sim.world import World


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
