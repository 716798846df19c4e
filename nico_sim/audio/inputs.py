"""Plain-data input of the synthesizer: what the physics did during one physics step."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Hashable

import numpy as np

from .materials import AcousticMaterial

__all__ = ["MOTOR_NAMES", "N_MOTORS", "Contact", "AudioStep"]

#: The 10 motors EMIL logs, in its column order.
MOTOR_NAMES: tuple[str, ...] = (
    "r_shoulder_z",
    "r_shoulder_y",
    "r_arm_x",
    "r_elbow_y",
    "r_wrist_z",
    "r_wrist_x",
    "r_indexfingers_x",
    "r_thumb_x",
    "head_z",
    "head_y",
)
N_MOTORS = len(MOTOR_NAMES)


def _finite_nonneg(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"contact {name}={value!r}; must be finite and >= 0")
    return value


@dataclass(frozen=True, eq=False)
class Contact:
    """One contact between two bodies during a physics step (aggregate PyBullet's manifold
    points per body pair: sum the forces, force-weighted mean position).

    Attributes:
        position: world position of the contact, m, shape (3,).
        object_material: the moving body's material, already :meth:`~AcousticMaterial.scaled`
            to its size; its modes dominate impacts.
        other_material: the body it touches (table, robot hand, another object), scaled too;
            its modes are excited at ``impact.OTHER_BODY_WEIGHT``.
        normal_force: normal force, N (>= 0).
        slip_speed: tangential sliding speed at the contact, m/s (>= 0).
        rolling_speed: rolling speed (ball or wheel surface speed), m/s; 0 if not rolling.
        normal_impulse: normal impulse over this step, N*s; None means normal_force * dt.
        is_new: the pair was not in contact in the previous step (an impact onset).
        contact_id: stable key of the body pair across steps (e.g. (bodyA, linkA, bodyB, linkB));
            with it, a jump of the normal impulse of a persisting contact also makes an impact.
    """

    position: np.ndarray
    object_material: AcousticMaterial
    other_material: AcousticMaterial
    normal_force: float = 0.0
    slip_speed: float = 0.0
    rolling_speed: float = 0.0
    normal_impulse: float | None = None
    is_new: bool = False
    contact_id: Hashable | None = None

    def __post_init__(self) -> None:
        pos = np.array(self.position, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not all(map(math.isfinite, pos.tolist())):  # (np.all costs 4x more)
            raise ValueError(f"contact position={self.position!r}; must be 3 finite numbers (m)")
        pos.setflags(write=False)
        object.__setattr__(self, "position", pos)
        for name in ("object_material", "other_material"):
            if not isinstance(getattr(self, name), AcousticMaterial):
                raise TypeError(
                    f"contact {name}={getattr(self, name)!r}; must be an AcousticMaterial"
                )
        for name in ("normal_force", "slip_speed", "rolling_speed"):
            object.__setattr__(self, name, _finite_nonneg(name, getattr(self, name)))
        if self.normal_impulse is not None:
            object.__setattr__(
                self, "normal_impulse", _finite_nonneg("normal_impulse", self.normal_impulse)
            )
        object.__setattr__(self, "is_new", bool(self.is_new))
        try:
            hash(self.contact_id)
        except TypeError:
            raise TypeError(
                f"contact_id={self.contact_id!r} is not hashable; use an int, str or tuple"
            ) from None


def _array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """A read-only float64 copy of ``value`` with the given shape (finiteness checked later)."""
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}; expected {shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class AudioStep:
    """What the physics did during one physics step (arrays are copied on construction).

    Attributes:
        motor_current: (10,) current of each motor of ``MOTOR_NAMES``, normalised to [0, 1]
            of its maximum.
        motor_speed: (10,) angular speed of each motor's output shaft, rad/s (sign ignored).
        motor_positions: (10, 3) world position of each motor, m.
        left_ear, right_ear: (3,) world positions of the two microphones, m.
        contacts: the contacts during this step.
    """

    motor_current: np.ndarray
    motor_speed: np.ndarray
    motor_positions: np.ndarray
    left_ear: np.ndarray
    right_ear: np.ndarray
    contacts: tuple[Contact, ...] = field(default=())

    def __post_init__(self) -> None:
        n = N_MOTORS
        cur = _array("motor_current", self.motor_current, (n,))
        speed = _array("motor_speed", self.motor_speed, (n,))
        pos = _array("motor_positions", self.motor_positions, (n, 3))
        left = _array("left_ear", self.left_ear, (3,))
        right = _array("right_ear", self.right_ear, (3,))
        # one vectorised check on the fast path; find the culprit only when something is wrong
        if not np.isfinite(np.concatenate((cur, speed, pos.reshape(-1), left, right))).all():
            for name, arr in (("motor_current", cur), ("motor_speed", speed),
                              ("motor_positions", pos), ("left_ear", left), ("right_ear", right)):
                if not np.isfinite(arr).all():
                    raise ValueError(f"{name}={arr.tolist()!r} holds a non-finite value")
        if not ((cur >= 0.0) & (cur <= 1.0)).all():
            i = int(np.flatnonzero((cur < 0.0) | (cur > 1.0))[0])
            raise ValueError(
                f"motor_current[{i}] ({MOTOR_NAMES[i]}) = {float(cur[i])!r} outside [0, 1]"
                " (normalise by the motor's maximum current)"
            )
        axis = right - left
        if float(axis @ axis) < 1e-6:
            raise ValueError(
                f"left_ear={left.tolist()} and right_ear={right.tolist()} are less than 1 mm apart"
            )
        object.__setattr__(self, "motor_current", cur)
        object.__setattr__(self, "motor_speed", speed)
        object.__setattr__(self, "motor_positions", pos)
        object.__setattr__(self, "left_ear", left)
        object.__setattr__(self, "right_ear", right)
        contacts = tuple(self.contacts)
        for c in contacts:
            if not isinstance(c, Contact):
                raise TypeError(f"contacts holds {c!r}; each must be a Contact")
        object.__setattr__(self, "contacts", contacts)
