"""Motor current: from the torque a simulated servo applies to the reading its driver reports.

MX-64 (arm and head), reported in milliamperes:
    I = I_idle + 1000 * (|tau| + tau_gear(omega)) / k_t
with k_t = 1.46 N m/A at the output shaft (6.0 N m stall torque at 4.1 A, 12 V), an idle
draw of 40 mA (electronics and holding), and gear friction the motor must overcome while
turning, tau_gear = 0.04 tanh(omega / 0.05) + 0.02 |omega| N m (Coulomb plus viscous).
The driver reports in steps of 3.36 mA (Dynamixel protocol 2 current units) after sensor
noise of 2.5 mA (standard deviation).

SR-SEED56 (wrist and fingers), reported in the hand board's raw ADC units (0..280):
    raw = 6 + 250 * (|tau| + tau_gear(omega)) / tau_stall
with tau_stall the servo's stall torque (0.6 N m per finger motor, 1.2 N m for the wrist),
tau_gear = 0.01 tanh(omega / 0.05) N m, noise of 1.2 units, rounded to whole units and
clipped to the ADC's range [0, 280].

Torques are the PyBullet servo's applied joint torques averaged over the physics steps
between two readings (the drivers low-pass their current sense too). A finger motor's
torque is the sum over the segments its tendon pulls.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import urdf_builder as ub
from .motors import EMIL_MOTORS, MOTORS, MX64

MX64_KT = 6.0 / 4.1  # N m per A at the output
MX64_IDLE_MA = 40.0
MX64_NOISE_MA = 2.5
MX64_STEP_MA = 3.36
SR_IDLE_RAW = 6.0
SR_SPAN_RAW = 250.0
SR_NOISE_RAW = 1.2
SR_MAX_RAW = 280.0


@dataclass(frozen=True)
class ServoCurrentParams:
    """Current-model constants of one motor."""

    mx64: bool
    stall_torque: float  # N m (SR-SEED56 scaling)
    coulomb: float  # N m of gear friction while moving
    viscous: float  # N m s/rad


def _params(name: str) -> ServoCurrentParams:
    spec = MOTORS[name]
    if spec.servo == MX64:
        return ServoCurrentParams(True, ub.MX64_EFFORT, 0.04, 0.02)
    stall = ub.HAND_EFFORT if spec.is_finger else 2 * ub.HAND_EFFORT
    return ServoCurrentParams(False, stall, 0.01, 0.0)


class CurrentModel:
    """Turns torques and speeds of the 10 EMIL motors into their current readings."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        ps = [_params(m) for m in EMIL_MOTORS]
        self.mx64 = np.array([p.mx64 for p in ps])
        self.stall = np.array([p.stall_torque for p in ps])
        self.coulomb = np.array([p.coulomb for p in ps])
        self.viscous = np.array([p.viscous for p in ps])

    def load_torque(self, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """|applied torque| plus the gear friction the motor works against (N m)."""
        return np.abs(torque) + self.coulomb * np.tanh(np.abs(speed) / 0.05) + self.viscous * np.abs(speed)

    def noiseless(self, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Readings without noise or quantisation (mA for MX-64, raw units for SR-SEED56)."""
        load = self.load_torque(np.asarray(torque, float), np.asarray(speed, float))
        return np.where(self.mx64, MX64_IDLE_MA + 1000.0 * load / MX64_KT, SR_IDLE_RAW + SR_SPAN_RAW * load / self.stall)

    def read(self, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """The drivers' reports: noisy, quantised (and clipped to the hand board's ADC range)."""
        clean = self.noiseless(torque, speed)
        noise = self.rng.normal(0.0, 1.0, clean.shape) * np.where(self.mx64, MX64_NOISE_MA, SR_NOISE_RAW)
        noisy = clean + noise
        mx = np.round(noisy / MX64_STEP_MA) * MX64_STEP_MA
        sr = np.clip(np.round(noisy), 0.0, SR_MAX_RAW)
        return np.where(self.mx64, mx, sr)
