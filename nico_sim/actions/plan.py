"""From an action's key poses (``actions.toml``) to a smooth, speed-limited arm trajectory.

Key poses are placed relative to the object as it lies (its world-aligned bounding box;
nearer the robot than the human's placement zone the reach passes over the object and the
approach comes in closer: ``ObjectFrame.nearness``),
varied per trial from a seed (offsets about 1 cm, durations about 10 %), solved by inverse
kinematics, and joined by minimum-jerk motions: in joint space ("joint") or along a
straight line of the hand ("line", inverse kinematics every centimetre). Durations are
stretched where a joint would exceed the servos' speed limit.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..action_names import ACTIONS
from ..kinematics import arm_kinematics
from ..objects.catalog import GRASP_PALM_CLEARANCE
from ..objects.spawn import POSITION_CLIP
from ..urdf_builder import MARKED_SPOT_XY

SCRIPT_PATH = Path(__file__).with_name("actions.toml")
HAND_COMMANDS = ("open", "close", "close_index", "bend_thumb")
ARM_SPEED_LIMIT = 1.2  # rad/s, the speed the arm servos are set to (MX-64 can do 6.6)
OFFSET_JITTER = 0.004  # m standard deviation, clipped at 1 cm
DURATION_JITTER = 0.10  # uniform +-10 %
LINE_STEP = 0.01  # m between inverse-kinematics solutions on a line
HAND_FORWARD = (1.0, 0.0, 0.0)  # fingers point away from the robot
HAND_DOWN = (0.0, 0.0, -1.0)  # palm vertical, index fingers on the outside
GRASP_HEIGHT = (0.027, 0.033)  # grasp point height above the table, clipped to this range
FIST_CLEARANCE = 0.004  # grasp point behind the object's rear surface for a push
APPROACH_PHASES = ("reach", "approach")  # the grasp's key poses before the hand meets the object
REACH_CLEARANCE = 0.03  # m above an object's top for a reach that would sweep through it
PART_MARGIN = 0.005  # m: a part this near the grasp point's x counts as under the hand
NEAR_MARGIN = 0.001  # m: an object at the zone's near edge (a clipped placement) is not nearer


class UnknownActionError(ValueError):
    """An action that is not one of push, pull, lift, scoot."""


@dataclass(frozen=True)
class KeyPose:
    phase: str
    anchor: str
    offset: tuple[float, float, float]
    path: str | None
    duration: float
    wait: float
    hand: str | None


@dataclass(frozen=True)
class ActionScript:
    name: str
    description: str
    start_wait: float
    poses: tuple[KeyPose, ...]


@lru_cache(maxsize=1)
def _scripts() -> dict[str, ActionScript]:
    with open(SCRIPT_PATH, "rb") as f:
        raw = tomllib.load(f)
    out = {}
    for name, entry in raw.items():
        poses = []
        for p in entry["pose"]:
            kp = KeyPose(p["phase"], p["anchor"], tuple(p.get("offset", (0.0, 0.0, 0.0))), p.get("path"),
                         float(p["duration"]), float(p.get("wait", 0.0)), p.get("hand"))
            if kp.anchor not in ("home", "grasp", "rear"):
                raise ValueError(f"action {name}, phase {kp.phase}: unknown anchor {kp.anchor!r}")
            if kp.hand is not None and kp.hand not in HAND_COMMANDS:
                raise ValueError(f"action {name}, phase {kp.phase}: hand {kp.hand!r} not in {HAND_COMMANDS}")
            if kp.path not in (None, "joint", "line"):
                raise ValueError(f"action {name}, phase {kp.phase}: path {kp.path!r} not joint/line")
            poses.append(kp)
        out[name] = ActionScript(name, entry["description"], float(entry.get("start_wait", 0.0)), tuple(poses))
    if tuple(out) != ACTIONS:
        raise ValueError(f"{SCRIPT_PATH.name} defines {tuple(out)}, expected {ACTIONS}")
    return out


def action_script(name: str) -> ActionScript:
    """The key-pose script of an action; an unknown name is one clear error."""
    try:
        return _scripts()[name]
    except KeyError:
        raise UnknownActionError(f"unknown action {name!r}; valid actions: {', '.join(ACTIONS)}") from None


@dataclass(frozen=True)
class ObjectFrame:
    """Where the object lies: its world-aligned bounding box and the table height, and how
    its shape is grasped (``ObjectSpec.grasp_height``; ``parts``: the boxes of its links,
    to centre the hand across the part it closes on)."""

    lo: np.ndarray
    hi: np.ndarray
    table_z: float
    grasp_height: float | None = None
    parts: tuple[tuple[np.ndarray, np.ndarray], ...] | None = None

    @property
    def center(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    @property
    def nearness(self) -> float:
        """How much nearer the robot than the human's placement zone its centre lies (m, >= 0).
        There the hand's sweep from home would cross a tall object, so the reach rises above
        its top first; and the hand cannot come from behind it as far back as at the spot
        without turning (40 degrees at 4.5 cm nearer), so the approach keeps the distance from
        the spot it has at the zone's edge. Zero for every unvaried placement."""
        return max(0.0, MARKED_SPOT_XY[0] - POSITION_CLIP - NEAR_MARGIN - float(self.center[0]))

    def anchor(self, name: str) -> np.ndarray:
        c, half = self.center, (self.hi - self.lo) / 2
        height = float(np.clip(half[2], *GRASP_HEIGHT)) if self.grasp_height is None else self.grasp_height
        z = self.table_z + height
        if name == "grasp":
            x = c[0] - max(0.0, half[0] - GRASP_PALM_CLEARANCE)
            return np.array([x, self._across(x, c[1]), z])
        if name == "rear":
            return np.array([self.lo[0] - FIST_CLEARANCE, c[1], z])
        raise ValueError(f"anchor {name!r} has no position relative to the object")

    def _across(self, x: float, y: float) -> float:
        """The middle across (y) of the parts the hand closes on at x; y without parts."""
        spans = [(lo[1], hi[1]) for lo, hi in self.parts or () if lo[0] - PART_MARGIN <= x <= hi[0] + PART_MARGIN]
        if not spans:
            return y
        return (min(a for a, _ in spans) + max(b for _, b in spans)) / 2


@dataclass
class Segment:
    """One key pose: a motion from t0 to t_move, stillness until t_end, then the next."""

    phase: str
    t0: float
    t_move: float
    t_end: float
    waypoints: np.ndarray  # [K, 6] joint angles along the path, first = previous pose
    hand: str | None
    target: np.ndarray | None  # the hand's goal position (None for joint-space home)
    ik_error: float

    def __post_init__(self) -> None:
        # waypoints are timed by joint-space arc length, so that an uneven step between two
        # inverse-kinematics solutions cannot make a velocity spike
        steps = np.abs(np.diff(self.waypoints, axis=0)).max(axis=1) if len(self.waypoints) > 1 else np.zeros(0)
        total = float(steps.sum())
        self.arc = np.concatenate([[0.0], np.cumsum(steps) / total]) if total > 0 else np.linspace(0, 1, len(self.waypoints))


def min_jerk(tau: np.ndarray | float):
    """Minimum-jerk position and velocity profile on [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return 10 * t**3 - 15 * t**4 + 6 * t**5, 30 * t**2 - 60 * t**3 + 30 * t**4


class Trajectory:
    """Arm joint goals over an episode, with the hand commands and phase names."""

    def __init__(self, segments: list[Segment]):
        self.segments = segments
        self.duration = segments[-1].t_end if segments else 0.0

    def segment_at(self, t: float) -> int:
        for i, s in enumerate(self.segments):
            if t < s.t_end:
                return i
        return len(self.segments) - 1

    def at(self, t: float, index: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Joint goal (rad) and goal velocity (rad/s) at time t."""
        s = self.segments[self.segment_at(t) if index is None else index]
        W = s.waypoints
        if s.t_move <= s.t0 or len(W) == 1:
            return W[-1].copy(), np.zeros(6)
        p, v = min_jerk((t - s.t0) / (s.t_move - s.t0))
        k = int(np.clip(np.searchsorted(s.arc, p, side="right") - 1, 0, len(W) - 2))
        span = s.arc[k + 1] - s.arc[k]
        frac = (p - s.arc[k]) / span if span > 0 else 1.0
        q = W[k] + frac * (W[k + 1] - W[k])
        dq_ds = (W[k + 1] - W[k]) / span if span > 0 else np.zeros(6)
        return q, dq_ds * v / (s.t_move - s.t0)


def _line_ik(kin, start: np.ndarray, q_start: np.ndarray, target: np.ndarray, floor_z: float):
    """Joint waypoints moving the hand on a straight line, each solve warm-started from the last."""
    n = max(1, math.ceil(np.linalg.norm(target - start) / LINE_STEP))
    W, err = [q_start], 0.0
    for k in range(1, n + 1):
        res = kin.ik(start + (target - start) * k / n, forward=HAND_FORWARD, down=HAND_DOWN, q0=W[-1],
                     floor_z=floor_z, restarts=0)
        W.append(res.q)
        err = max(err, res.position_error)
    return np.vstack(W), err


def _over_line_ik(kin, start: np.ndarray, q_start: np.ndarray, target: np.ndarray, floor_z: float):
    """Joint waypoints raising the hand straight up to the target's height, then on a line to it."""
    via = np.array([start[0], start[1], max(start[2], target[2])])
    W1, err1 = _line_ik(kin, start, q_start, via, floor_z)
    W2, err2 = _line_ik(kin, via, W1[-1], target, floor_z)
    return np.vstack([W1, W2[1:]]), max(err1, err2)


def _walk_ik(kin, start: np.ndarray, q_start: np.ndarray, target: np.ndarray, floor_z: float):
    """Joint angles at ``target`` found by walking there from a solved pose (continuation)."""
    W, err = _line_ik(kin, start, q_start, target, floor_z)
    return W[-1], float(np.linalg.norm(kin.fk(W[-1])[:3, 3] - target)) if len(W) > 1 else err


@lru_cache(maxsize=4)
def _canonical_grasp(table_z: float) -> tuple[np.ndarray, np.ndarray]:
    """A well-solved grasp pose at the marked spot: the starting point of every continuation."""
    kin = arm_kinematics()
    point = np.array([MARKED_SPOT_XY[0], MARKED_SPOT_XY[1], table_z + GRASP_HEIGHT[0] + 0.005])
    res = kin.ik(point, forward=HAND_FORWARD, down=HAND_DOWN, floor_z=table_z, restarts=12, seed=0)
    return point, res.q


def plan(action: str, obj: ObjectFrame, home_q: np.ndarray, seed: int) -> Trajectory:
    """The seeded trajectory of ``action`` on an object lying at ``obj``."""
    script = action_script(action)
    rng = np.random.default_rng(seed)
    kin = arm_kinematics()
    q_prev = np.asarray(home_q, float)
    t = script.start_wait
    segments = [Segment("start", 0.0, 0.0, t, q_prev[None, :], None, None, 0.0)]
    for kp in script.poses:
        jitter = np.clip(rng.normal(0.0, OFFSET_JITTER, 3), -0.01, 0.01) * np.array([1.0, 1.0, 0.3])
        scale = rng.uniform(1 - DURATION_JITTER, 1 + DURATION_JITTER)
        duration, wait = kp.duration * scale, kp.wait * scale
        err = 0.0
        if kp.path is None:  # no motion: the hand stays where it is (a wait or a hand command)
            target = segments[-1].target
            W = q_prev[None, :]
        elif kp.anchor == "home":
            target = None
            if kp.path == "line":  # along a line to the home hand position, then settle into the home angles
                home_point = kin.fk(np.asarray(home_q, float))[:3, 3]
                W, err = _line_ik(kin, kin.fk(q_prev)[:3, 3], q_prev, home_point, floor_z=obj.table_z)
                W = np.vstack([W, home_q])
            else:
                W = np.vstack([q_prev, home_q])
        else:
            offset = np.asarray(kp.offset, float)
            if kp.anchor == "grasp" and kp.phase in APPROACH_PHASES and offset[0] < 0:
                offset[0] = min(0.0, offset[0] + obj.nearness)
            target = obj.anchor(kp.anchor) + offset + jitter
            over = kp.phase == "reach" and obj.nearness > 0  # the sweep from home would cross the object
            if over:
                target[2] = max(target[2], float(obj.hi[2]) + REACH_CLEARANCE)
            if kp.path == "joint":  # a free move: solve by continuation from the canonical grasp
                q_end, err = _walk_ik(kin, *_canonical_grasp(obj.table_z), target, floor_z=obj.table_z)
                W = np.vstack([q_prev, q_end])
            elif over:  # up first, then across above the object's top
                W, err = _over_line_ik(kin, kin.fk(q_prev)[:3, 3], q_prev, target, obj.table_z)
            else:  # a straight line of the hand, solved every centimetre
                W, err = _line_ik(kin, kin.fk(q_prev)[:3, 3], q_prev, target, floor_z=obj.table_z)
        # speed limit: a min-jerk move peaks at 1.875 x its mean speed (along the arc length)
        path_len = np.abs(np.diff(W, axis=0)).max(axis=1).sum() if len(W) > 1 else 0.0
        duration = max(duration, 1.875 * path_len / ARM_SPEED_LIMIT)
        segments.append(Segment(kp.phase, t, t + duration, t + duration + wait, W, kp.hand, target, err))
        t += duration + wait
        q_prev = W[-1]
    return Trajectory(segments)

