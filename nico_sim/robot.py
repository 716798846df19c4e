"""The robot handle: the 10 EMIL motors commanded like Dynamixel servos, and their readings.

A motor takes a goal position (rad) with a speed limit (rad/s) and a torque limit (N m),
as Dynamixel servos take goal position, moving speed and torque limit. A finger motor
drives all segments of its finger(s) to the same curl with its own torque shared among
them, like a tendon: a segment that meets an object stops there while the others go on,
and the motor's torque reading (the sum over its segments) shows the resistance.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Mapping

import numpy as np

from . import urdf_builder as ub
from .kinematics import ARM_JOINTS, arm_kinematics
from .motors import EMIL_MOTORS, MOTORS, motor_spec

POSITION_GAIN = 0.25
VELOCITY_GAIN = 1.0
DEFAULT_SPEED = {"MX-64": 1.5, "SR-SEED56": 2.0}  # rad/s, a calm default
DEFAULT_TORQUE = {"MX-64": ub.MX64_EFFORT, "SR-SEED56": ub.HAND_EFFORT}

# Where the right hand rests in the home pose, relative to the marked spot (metres):
# closer to the robot and to its right, on the table.
HOME_HAND_OFFSET = (-0.06, -0.10, 0.04)


class MotorLimitError(ValueError):
    """A goal position outside the motor's joint range."""


class Robot:
    """Handle on the NICO-like robot body in a PyBullet client."""

    def __init__(self, bc, body_id: int):
        self.bc = bc
        self.body = body_id
        n = bc.getNumJoints(body_id)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(n):
            info = bc.getJointInfo(body_id, i)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self._motor_joints = {m: [self.joint_index[j] for j in MOTORS[m].joints] for m in EMIL_MOTORS}
        self._all_joints = [i for m in EMIL_MOTORS for i in self._motor_joints[m]]
        # each motor's span of _all_joints and joint limits, in EMIL order (for read)
        ends = np.cumsum([len(self._motor_joints[m]) for m in EMIL_MOTORS]).tolist()
        self._read_spans = [(b - len(self._motor_joints[m]), b, MOTORS[m].lower, MOTORS[m].upper)
                            for m, b in zip(EMIL_MOTORS, ends)]
        # how a motor's torque is shared among the joints it drives: a tendon pulls the
        # distal segment harder than the proximal one (a larger moment arm there), which keeps
        # a fingertip pressed on an object from being bent back by its own proximal segment
        self._torque_share = {m: _shares(MOTORS[m].joints) for m in EMIL_MOTORS}
        self.goals: dict[str, float] = {m: 0.0 for m in EMIL_MOTORS}
        self.speeds: dict[str, float] = {m: DEFAULT_SPEED[MOTORS[m].servo] for m in EMIL_MOTORS}

    # --- commands ------------------------------------------------------------------------
    def command(self, motor: str, position: float, speed: float | None = None, torque: float | None = None) -> None:
        """Goal position (rad; for a finger motor the curl of each segment, 0 open, negative closed)."""
        spec = motor_spec(motor)
        if not (spec.lower - 1e-9 <= position <= spec.upper + 1e-9) or not math.isfinite(position):
            raise MotorLimitError(
                f"motor {motor}: target {position:.4g} rad outside its range [{spec.lower:.4g}, {spec.upper:.4g}] rad"
            )
        speed = DEFAULT_SPEED[spec.servo] if speed is None else float(speed)
        torque = DEFAULT_TORQUE[spec.servo] if torque is None else float(torque)
        if speed <= 0 or torque <= 0:
            raise ValueError(f"motor {motor}: speed and torque must be positive, got {speed}, {torque}")
        joints = self._motor_joints[motor]
        for j, share in zip(joints, self._torque_share[motor]):
            self.bc.setJointMotorControl2(
                self.body, j, self.bc.POSITION_CONTROL, targetPosition=position, targetVelocity=0.0,
                force=torque * share, maxVelocity=speed, positionGain=POSITION_GAIN, velocityGain=VELOCITY_GAIN,
            )
        self.goals[motor] = position
        self.speeds[motor] = speed

    def command_many(self, goals: Mapping[str, float], speed: float | None = None, torque: float | None = None) -> None:
        for m, q in goals.items():
            self.command(m, q, speed, torque)

    def reset(self, positions: Mapping[str, float]) -> None:
        """Teleport motors to positions (rad) and hold them there."""
        for m, q in positions.items():
            self.command(m, q)
            for j in self._motor_joints[m]:
                self.bc.resetJointState(self.body, j, q, 0.0)

    # --- readings ------------------------------------------------------------------------
    def _states(self):
        return self.bc.getJointStates(self.body, self._all_joints)

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (rad), velocities (rad/s) and applied torques (N m) of the 10 motors.

        A finger motor reads the mean curl and mean speed of its segments and the sum of
        their torques. All joints come from one ``getJointStates`` call.
        """
        pos_all, vel_all, _, tau_all = zip(*self._states())
        pos, vel, tau = [], [], []
        for a, b, lo, hi in self._read_spans:
            if b - a > 1:  # a tendon motor reads its tendon's excursion: segments count within their stops
                # (PyBullet's soft joint limits let a pressed segment overshoot its stop slightly)
                pos.append(sum(min(max(x, lo), hi) for x in pos_all[a:b]) / (b - a))
            else:
                pos.append(pos_all[a])
            vel.append(sum(vel_all[a:b]) / (b - a))
            tau.append(sum(tau_all[a:b]))
        return np.array(pos), np.array(vel), np.array(tau)

    def joint_angles(self, names: tuple[str, ...]) -> np.ndarray:
        return np.array([self.bc.getJointState(self.body, self.joint_index[n])[0] for n in names])

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (x, y, z, w) of a link's URDF frame."""
        st = self.bc.getLinkState(self.body, self.link_index[link], computeForwardKinematics=1)
        return np.array(st[4]), np.array(st[5])

    # --- poses ---------------------------------------------------------------------------
    def head_goal_towards(self, point: np.ndarray) -> dict[str, float]:
        """head_z, head_y that point the eyes' midpoint at a world point."""
        neck = np.array([0.0, 0.0, ub.SEAT_HEIGHT + ub.NECK_XYZ_IN_TORSO[2]])
        eye_height = ub.HEAD_CENTER_ABOVE_NECK + ub.EYE_XYZ_IN_HEAD[2]
        d = np.asarray(point, float) - neck
        yaw = math.atan2(d[1], d[0])
        horiz = math.hypot(d[0], d[1])
        # pitch so that the eyes' forward ray (the eyes sit above and in front of the pivot) hits it
        pitch = math.atan2(-d[2], horiz)
        for _ in range(5):
            c, s = math.cos(pitch), math.sin(pitch)
            ex, ez = ub.EYE_XYZ_IN_HEAD[0], eye_height
            eye = np.array([ex * c + ez * s, 0.0, -ex * s + ez * c])
            pitch = math.atan2(-(d[2] - eye[2]), horiz - eye[0])
        lo_z, hi_z = ub.HEAD_JOINT_LIMITS["head_z"]
        lo_y, hi_y = ub.HEAD_JOINT_LIMITS["head_y"]
        return {"head_z": float(np.clip(yaw, lo_z, hi_z)), "head_y": float(np.clip(pitch, lo_y, hi_y))}

    def home_pose(self, marked_spot: np.ndarray) -> dict[str, float]:
        """EMIL's start pose: right hand open, resting on the table, eyes on the marked spot."""
        target = np.asarray(marked_spot, float) + np.array(HOME_HAND_OFFSET)
        pose = dict(zip(ARM_JOINTS, _home_arm(tuple(target.tolist()))))
        pose.update({"r_indexfingers_x": 0.0, "r_thumb_x": 0.0})
        pose.update(self.head_goal_towards(marked_spot))
        return pose


@lru_cache(maxsize=8)
def _home_arm(target: tuple[float, float, float]) -> tuple[float, ...]:
    """The home pose's arm angles for a hand target: solved once per process (every World
    asks for the same one)."""
    res = arm_kinematics().ik(np.array(target), forward=(1.0, 0.0, -0.15), down=(0.0, 0.0, -1.0), seed=1)
    return tuple(float(x) for x in res.q)


class TendonShafts:
    """The finger motors' shaft angles, which is what their position readings report.

    A finger motor winds its tendon at most at its moving speed; when contact bends the
    segments faster than that (a finger slipping round an object), the tendon goes slack
    for a moment and the shaft follows at its own speed. ``update`` is called once per
    physics step with the tendons' excursions (``Robot.read`` positions); ``reading``
    puts the shaft angles in their place.
    """

    def __init__(self, robot: Robot, positions: np.ndarray):
        self.robot = robot
        self.index = np.array([i for i, m in enumerate(EMIL_MOTORS) if MOTORS[m].is_finger])
        self.names = [EMIL_MOTORS[i] for i in self.index]
        self.angles = np.asarray(positions, float)[self.index].copy()

    def update(self, positions: np.ndarray, dt: float) -> None:
        limit = np.array([self.robot.speeds[m] for m in self.names]) * dt
        self.angles = np.clip(np.asarray(positions, float)[self.index], self.angles - limit, self.angles + limit)

    def reading(self, positions: np.ndarray) -> np.ndarray:
        out = np.array(positions, float)
        out[self.index] = self.angles
        return out


DISTAL_SHARE = 0.7  # of a finger's tendon torque that acts on its distal joint


def _shares(joints: tuple[str, ...]) -> list[float]:
    if len(joints) == 1:
        return [1.0]
    segments = [ub.FINGER_SEGMENTS[j] for j in joints]
    fingers = {s.finger for s in segments}
    return [(DISTAL_SHARE if s.segment == "distal" else 1.0 - DISTAL_SHARE) / len(fingers) for s in segments]

