"""Other catalog objects lying on the table for the ``distractors`` knob (``nico_sim.variation``):
their drawn names and poses (``draw_distractors``) and putting them down (``place_distractors``).

Where they go. A distractor's footprint is the disc of ``footprint_radius`` round its base
(every yaw fits in it). A drawn position is kept only where that disc lies
- on the table top, ``EDGE_MARGIN`` inside its edges;
- beyond the arm's reach: outside the vertical cylinder round the right shoulder of radius
  ``urdf_builder.ARM_REACH`` (upper arm, forearm, wrist and the hand's half-diagonal to its
  fingertips, 0.487 m) plus ``REACH_MARGIN``, so no arm link can get to it at any height;
- outside the episode's object's zone (``object_zone``), plus ``ZONE_MARGIN``: the box round
  the marked spot that holds the object wherever it can be put and moved. Put: the largest
  offset the ``placement`` knob allows (its LIMITS, whether or not it is varied, so that the
  distractors do not depend on another knob), its grasp setback and its own footprint. Moved:
  stretched along each table axis by the farthest an object's base moved from where it was
  put in the default corpus (240 episodes recorded 2026-12-23), rounded out by about 2 cm:
  along x by ``TRAVEL_X_BALL`` for the balls (-5.8 to +12.6 cm measured: a pushed or
  scooted ball rolls on) and ``TRAVEL_X`` for the others (-8.1 to +6.7 cm; a car's wheels
  turn against their axle friction: -5.2 to +6.1 cm), along y by ``TRAVEL_Y`` for all
  (-16.7 to +17.3 cm). That is a measurement, not a bound: a far roll under a placement the
  corpus never tried could go further (tests/test_variation.py checks the contacts of drawn
  episodes);
- ``DISTRACTOR_GAP`` clear of the distractors placed before it.
What is left free: the table's far edge (a strip a few centimetres to a dozen wide beyond
the object's zone: the smaller distractors fit), whose right part the eyes see (at the
unvaried head pose, up to ``EYES_SEE_Y`` to the robot's left), and its left side, which only
the caregiver's camera sees. So a position is drawn first on the far edge where the eyes see
it (uniformly between the zone and the table's edge), then, where nothing fits there, over
the whole table top; either way it is kept when it satisfies all of the above, at most
``TRIES`` draws each; an object that fits nowhere gives way to the next one drawn.

Distractors are put down with the episode's object (after it, so its body id and contacts are
the unvaried ones) and settle with it; they keep their catalog colours. The label and the
ground-truth boxes stay the episode's object's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import urdf_builder as ub
from .objects.builder import BuiltObject
from .objects.catalog import ObjectSpec, object_names, object_spec
from .objects.spawn import put_down

FOOTPRINT_SAFETY = 1.2  # the bounding box's half-diagonal times this covers generated meshes and bananas' bent shape
REACH_MARGIN = 0.03  # m
ZONE_MARGIN = 0.01
EDGE_MARGIN = 0.01
DISTRACTOR_GAP = 0.02
# m, the extremes an object's base may move during its action along x (a ball, the others) and y
TRAVEL_X_BALL, TRAVEL_X, TRAVEL_Y = (-0.08, 0.15), (-0.10, 0.09), (-0.19, 0.19)
TRIES = 100
EYES_SEE_Y = 0.10  # m: the eyes' view of the table's far edge ends there, to the robot's left
SHOULDER_XY = (0.0, ub.SHOULDER_XYZ_IN_TORSO[1])  # the torso stands at the world origin


@dataclass(frozen=True)
class Distractor:
    """One other object on the table: its catalog name, where its base is put (m) and its yaw (rad)."""

    name: str
    x: float
    y: float
    yaw: float

    def as_record(self) -> dict:
        return {"name": self.name, "x_m": self.x, "y_m": self.y, "yaw_deg": math.degrees(self.yaw)}


def footprint_radius(spec: ObjectSpec) -> float:
    """The radius round the object's base that holds its outline on the table at any yaw."""
    if spec.shape == "sphere":
        return float(spec.dims[0])
    hx, hy, _ = spec.half_extents
    return FOOTPRINT_SAFETY * math.hypot(hx, hy)


def object_zone(object_name: str | None, placement_bound: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x0, x1), (y0, y1): the box of the table the episode's object can occupy (None: any
    catalog object, the largest zone)."""
    specs = [object_spec(object_name)] if object_name is not None else [object_spec(n) for n in object_names()]
    extent = placement_bound + max(s.grasp_setback + footprint_radius(s) for s in specs)
    travel_x = TRAVEL_X_BALL if any(s.category == "ball" for s in specs) else TRAVEL_X
    return tuple((c - extent + lo, c + extent + hi) for c, (lo, hi) in zip(ub.MARKED_SPOT_XY, (travel_x, TRAVEL_Y)))


def _gap_to_box(x: float, y: float, box) -> float:
    (x0, x1), (y0, y1) = box
    return math.hypot(max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1))


def _fits(x: float, y: float, r: float, zone, placed: list[tuple[float, float, float]]) -> bool:
    if math.hypot(x - SHOULDER_XY[0], y - SHOULDER_XY[1]) < ub.ARM_REACH + REACH_MARGIN + r:
        return False
    if _gap_to_box(x, y, zone) < r + ZONE_MARGIN:
        return False
    return all(math.hypot(x - px, y - py) >= r + pr + DISTRACTOR_GAP for px, py, pr in placed)


def draw_distractors(rng: np.random.Generator, object_name: str | None, count: tuple[float, float],
                     yaw_deg: float, placement_bound: float) -> tuple[Distractor, ...]:
    """Between count[0] and count[1] (uniform) other catalog objects, never ``object_name``,
    each at a position as the module docstring says, turned uniformly within +-``yaw_deg``."""
    n = int(rng.integers(int(count[0]), int(count[1]) + 1))
    names = [m for m in object_names() if m != object_name]
    zone = object_zone(object_name, placement_bound)
    placed: list[tuple[float, float, float]] = []
    out: list[Distractor] = []
    for i in rng.permutation(len(names)):
        if len(out) == n:
            break
        r = footprint_radius(object_spec(names[i]))
        xy = _draw_position(rng, r, zone, placed)
        if xy is not None:
            placed.append((*xy, r))
            out.append(Distractor(names[i], *xy, math.radians(float(rng.uniform(-yaw_deg, yaw_deg)))))
    return tuple(out)


def _draw_position(rng: np.random.Generator, r: float, zone, placed) -> tuple[float, float] | None:
    """A base position for a footprint of radius ``r``: on the far edge in the eyes' view if
    one fits there, else anywhere on the table."""
    (tx, ty), (sx, sy) = ub.TABLE_CENTER_XY, ub.TABLE_TOP_SIZE[:2]
    half_x, half_y = sx / 2 - r - EDGE_MARGIN, sy / 2 - r - EDGE_MARGIN
    seen = ((max(zone[0][1] + r + ZONE_MARGIN, tx - half_x), tx + half_x), (ty - half_y, min(EYES_SEE_Y, ty + half_y)))
    table = ((tx - half_x, tx + half_x), (ty - half_y, ty + half_y))
    for (x0, x1), (y0, y1) in (seen, table):
        if x0 > x1 or y0 > y1:
            continue
        for _ in range(TRIES):
            x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
            if _fits(x, y, r, zone, placed):
                return x, y
    return None


def place_distractors(world, distractors, object_name: str) -> tuple[BuiltObject, ...]:
    """Put the distractors down on the world's table (not settled); a ValueError if one of
    them is the episode's object."""
    if any(d.name == object_name for d in distractors):
        raise ValueError(f"distractors {[d.name for d in distractors]}: one of them is the episode's object {object_name!r}")
    return tuple(put_down(world, object_spec(d.name), d.x, d.y, d.yaw) for d in distractors)
