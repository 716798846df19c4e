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
