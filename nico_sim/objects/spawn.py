"""Placing an object on the marked spot like a human would: about 1 cm and a few degrees off.

The part of the object the hand grasps goes on the mark: the centre of a compact object,
the rear (robot-side) part of a long one (``ObjectSpec.grasp_setback``).

The variation is drawn from the seed given; the object is put down resting on the table
top (its lowest point 0.5 mm above it) and left to settle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .builder import BuiltObject, build
from .catalog import ObjectSpec, object_spec

POSITION_SIGMA = 0.006  # m, per horizontal axis (clipped at POSITION_CLIP): "about 1 cm"
POSITION_CLIP = 0.015  # m
YAW_SIGMA = math.radians(6.0)  # clipped at 15 degrees
DROP_CLEARANCE = 0.0005
SETTLE_STEPS = 120  # 0.5 s at 240 Hz


@dataclass(frozen=True)
class Placement:
    """Where the human put the object: the offset from the marked spot and the yaw."""

    dx: float
    dy: float
    yaw: float


def draw_placement(seed: int) -> Placement:
    """The seeded placement variation."""
    rng = np.random.default_rng(seed)
    dx, dy = np.clip(rng.normal(0.0, POSITION_SIGMA, 2), -POSITION_CLIP, POSITION_CLIP)
    yaw = float(np.clip(rng.normal(0.0, YAW_SIGMA), -math.radians(15), math.radians(15)))
    return Placement(float(dx), float(dy), yaw)


def spawn(world, name: str, seed: int, settle: bool = True, placement: Placement | None = None,
          color: tuple[float, float, float] | None = None) -> BuiltObject:
    """Build ``name`` on the world's marked spot with the seeded placement (or ``placement``,
    a varied one; ``color``: another shade of its colour) and let it settle."""
    spec = object_spec(name)
    if color is not None:
        spec = replace(spec, color=tuple(color))
    pl = placement if placement is not None else draw_placement(seed)
    spot = world.marked_spot
    # the human puts the part the robot grasps on the mark: long objects lie further out
    x = spot[0] + pl.dx + spec.grasp_setback * math.cos(pl.yaw)
    y = spot[1] + pl.dy + spec.grasp_setback * math.sin(pl.yaw)
    obj = put_down(world, spec, x, y, pl.yaw)
    if settle:
        world.step(SETTLE_STEPS)
    return obj


def put_down(world, spec: ObjectSpec, x: float, y: float, yaw: float) -> BuiltObject:
    """Build ``spec`` with its base over (x, y), turned by ``yaw``, its lowest point
    DROP_CLEARANCE above the table top; not settled."""
    top = world.marked_spot[2]
    obj = build(world.bc, spec, (x, y, top + 0.2), yaw)
    lo = min(world.bc.getAABB(obj.body, link)[0][2] for link in obj.links)
    pos, orn = world.bc.getBasePositionAndOrientation(obj.body)
    world.bc.resetBasePositionAndOrientation(obj.body, (pos[0], pos[1], pos[2] - (lo - top) + DROP_CLEARANCE), orn)
    return obj
