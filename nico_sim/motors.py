"""The 10 EMIL motors: names, servo types, which URDF joints they drive, limits and units.

Inside the simulation angles are radians. EMIL files hold degrees in the motor's own
convention: ``motor_deg = sign * degrees(joint_angle) + offset_deg`` (see ``MotorSpec``).
Arm and head motors are Dynamixel MX-64, wrist and fingers SR-SEED56 servos on the hand board.
A finger motor pulls a tendon through all segments of its finger(s): its position is the
mean curl of the segments it drives, mapped so that an open hand reads -160 and a fully
curled one +160 degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import urdf_builder as ub

MX64 = "MX-64"
SR_SEED56 = "SR-SEED56"


@dataclass(frozen=True)
class MotorSpec:
    """One EMIL motor."""

    name: str
    servo: str  # MX64 or SR_SEED56
    joints: tuple[str, ...]  # URDF joints it drives (several for a tendon-driven finger motor)
    lower: float  # joint limits, rad
    upper: float
    sign: float = 1.0
    offset_deg: float = 0.0
    scale: float = 1.0  # motor degrees per joint degree

    def to_motor_deg(self, joint_rad: float) -> float:
        """Joint angle (rad) -> motor reading (degrees, motor convention)."""
        return self.sign * self.scale * math.degrees(joint_rad) + self.offset_deg

    @property
    def is_finger(self) -> bool:
        return len(self.joints) > 1


def _finger_joints(motor: str) -> tuple[str, ...]:
    return tuple(j for j, seg in ub.FINGER_SEGMENTS.items() if seg.motor == motor)


# fingers: 0 rad (open) -> -160 deg, -1.309 rad (curled) -> +160 deg
_FINGER_SCALE = 320.0 / math.degrees(-ub.FINGER_LIMIT[0])

EMIL_MOTORS: tuple[str, ...] = (
    "r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z", "r_wrist_x",
    "r_indexfingers_x", "r_thumb_x", "head_z", "head_y",
)
MODEL_MOTORS: tuple[str, ...] = EMIL_MOTORS[:8]
"""The 8 arm and hand motors the grounding model uses."""

MOTORS: dict[str, MotorSpec] = {}
for _name in EMIL_MOTORS[:6]:
    _lo, _hi = ub.ARM_JOINT_LIMITS[_name]
    _servo = SR_SEED56 if _name.startswith("r_wrist") else MX64
    # r_arm_x's motor range is [-5, 170] degrees and the arm works with it rolled about -60
    # to -100 joint degrees: the motor's zero sits 100 degrees from the joint's;
    # r_wrist_x's is [-50, 35]: the motor counts the upward bend negative
    MOTORS[_name] = MotorSpec(_name, _servo, (_name,), _lo, _hi,
                              sign=-1.0 if _name == "r_wrist_x" else 1.0,
                              offset_deg=100.0 if _name == "r_arm_x" else 0.0)
for _name in ("r_indexfingers_x", "r_thumb_x"):
    MOTORS[_name] = MotorSpec(_name, SR_SEED56, _finger_joints(_name), *ub.FINGER_LIMIT,
                              sign=-1.0, offset_deg=-160.0, scale=_FINGER_SCALE)
for _name in ("head_z", "head_y"):
    MOTORS[_name] = MotorSpec(_name, MX64, (_name,), *ub.HEAD_JOINT_LIMITS[_name])

MOTOR_DEG_LIMITS: dict[str, tuple[float, float]] = {
    "head_z": (-179.0, 180.0), "head_y": (-89.0, 79.0), "r_shoulder_y": (-180.0, 179.0),
    "r_shoulder_z": (-100.0, 125.0), "r_arm_x": (-5.0, 170.0), "r_elbow_y": (-100.0, 100.0),
    "r_wrist_z": (-90.0, 90.0), "r_wrist_x": (-50.0, 35.0), "r_indexfingers_x": (-160.0, 160.0),
    "r_thumb_x": (-160.0, 160.0),
}
"""Motor-side angle limits EMIL uses to write ``_norm.csv`` (degrees)."""


class UnknownMotorError(ValueError):
    """A motor name that is not one of the 10 EMIL motors."""


def motor_spec(name: str) -> MotorSpec:
    """The spec of a motor by name; an unknown name raises one clear error listing the valid ones."""
    try:
        return MOTORS[name]
    except KeyError:
        raise UnknownMotorError(f"unknown motor {name!r}; valid motors: {', '.join(EMIL_MOTORS)}") from None
