"""EMIL's motor columns: the 10 motors of the synced CSVs, their limits, the column order,
and the normalisation of the _norm twins and of the model's sensorimotor stream.

A position maps [lo, hi] of its motor's motor-side angle limits (POSITION_LIMITS_DEG) to
[0, 1]; a current maps [lo, hi] of its motor type's CURRENT_LIMITS to [0, 1]; both are
clipped to [0, 1]. Currents are in the motors' own units: mA for the Dynamixel MX-64
(0..1000 covers the loads of a child-sized arm), raw present-load units for the SR-SEED56
(0..280).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from nico_sim import motors as _motors

# The motor facts live with the robot (nico_sim.motors, numpy only); these are EMIL's names for them.
MOTORS: tuple[str, ...] = _motors.EMIL_MOTORS
ARM_MOTORS: tuple[str, ...] = _motors.MODEL_MOTORS   # the 8 right arm/hand motors the model uses
HEAD_MOTORS: tuple[str, ...] = MOTORS[len(ARM_MOTORS):]

MX64 = _motors.MX64
SR_SEED56 = _motors.SR_SEED56
MOTOR_TYPES: dict[str, str] = {m: _motors.MOTORS[m].servo for m in MOTORS}
# Motor-side angle limits (degrees) used by EMIL's _norm.csv.
POSITION_LIMITS_DEG: dict[str, tuple[float, float]] = {m: _motors.MOTOR_DEG_LIMITS[m] for m in MOTORS}
# Current normalisation range per motor type, in the motor's own units.
CURRENT_LIMITS: dict[str, tuple[float, float]] = {MX64: (0.0, 1000.0), SR_SEED56: (0.0, 280.0)}

POSITION_COLUMNS: tuple[str, ...] = tuple(f"{m}_pos" for m in MOTORS)
CURRENT_COLUMNS: tuple[str, ...] = tuple(f"{m}_cur" for m in MOTORS)
META_COLUMNS: tuple[str, ...] = (
    "isotime", "touch_isotime", "touch_count", "touch_x", "touch_y", "touch_z",
)
CSV_COLUMNS: tuple[str, ...] = POSITION_COLUMNS + CURRENT_COLUMNS + META_COLUMNS


def _limits(motors: Sequence[str], table: Mapping[str, tuple[float, float]],
            key=lambda m: m) -> tuple[np.ndarray, np.ndarray]:
    unknown = [m for m in motors if m not in MOTOR_TYPES]
    if unknown:
        raise ValueError(f"unknown motors {unknown}: allowed are {', '.join(MOTORS)}")
    lo = np.array([table[key(m)][0] for m in motors], dtype=np.float64)
    hi = np.array([table[key(m)][1] for m in motors], dtype=np.float64)
    return lo, hi


def _normalise(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] != lo.shape[0]:
        raise ValueError(f"expected {lo.shape[0]} motor columns, got shape {values.shape}")
    return np.clip((values - lo) / (hi - lo), 0.0, 1.0)


def normalise_positions(positions_deg: np.ndarray, motors: Sequence[str] = MOTORS) -> np.ndarray:
    """Positions [..., len(motors)] in degrees -> [0, 1] by POSITION_LIMITS_DEG, clipped."""
    return _normalise(positions_deg, *_limits(motors, POSITION_LIMITS_DEG))


def normalise_currents(currents: np.ndarray, motors: Sequence[str] = MOTORS) -> np.ndarray:
    """Currents [..., len(motors)] -> [0, 1] by CURRENT_LIMITS of each motor's type, clipped."""
    return _normalise(currents, *_limits(motors, CURRENT_LIMITS, key=MOTOR_TYPES.__getitem__))
