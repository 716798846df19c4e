"""Servo noise: geared-motor whine and brush noise of each of the 10 motors.

The whine is a periodic waveform over one revolution of the motor's rotor holding partials at
integer multiples of the rotor rate ``gear_ratio * speed / (2 pi)`` (shaft rate, commutation,
gear mesh and its harmonics), so its pitch follows the output speed. Its RMS at
``REFERENCE_DISTANCE_M`` is ``level * loudness(current) * gate(speed)`` with
``loudness(c) = (CURRENT_FLOOR + c) / (CURRENT_FLOOR + 1)`` and
``gate(w) = clip((|w| - STILL_SPEED) / (full_speed - STILL_SPEED), 0, 1)``:
a motor that does not move is silent, a loaded one is louder. Band-limited brush noise rides on
the same envelope at ``noise_level`` relative RMS. Both drift slowly (seeded jitter).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.signal

from .envelopes import active_runs, step_ramp
from .noise import shaped_noise_loop
from .spatial import head_shadow, place

__all__ = [
    "ServoVoice",
    "MX64",
    "SR_SEED56",
    "SERVO_VOICES",
    "STILL_SPEED",
    "CURRENT_FLOOR",
    "servo_amplitude",
    "rotor_rate_hz",
    "render_servos",
]

STILL_SPEED = 0.005  # rad/s; slower counts as standing still (simulation jitter)
CURRENT_FLOOR = 0.2  # an unloaded moving motor still whines at this share of its current term
TABLE_SIZE = 1 << 16  # wavetable length (power of two)
BRUSH_LOOP_SIZE = 1 << 17  # brush-noise loop length (power of two), 2.7 s at 48 kHz
AMP_JITTER = 0.08  # relative RMS of the slow amplitude drift
PITCH_JITTER = 0.004  # relative RMS of the slow pitch drift
JITTER_STEPS = 12.0  # time constant of the drifts, physics steps


@dataclass(frozen=True)
class ServoVoice:
    """Sound of one servo model.

    Attributes:
        model: model name.
        gear_ratio: rotor revolutions per output revolution.
        partials: (multiple of the rotor rate, relative amplitude) of the whine.
        level: whine RMS at the reference distance at full current and speed.
        noise_level: brush-noise RMS relative to the whine.
        noise_band_hz: (low, high) corners of the brush noise band (2nd-order slopes).
        full_speed: output speed (rad/s) at and above which the whine has its full level.
    """

    model: str
    gear_ratio: float
    partials: tuple[tuple[int, float], ...]
    level: float
    noise_level: float
    noise_band_hz: tuple[float, float]
    full_speed: float

    @property
    def max_multiple(self) -> int:
        return max(m for m, _ in self.partials)


#: Dynamixel MX-64 (shoulder, arm, elbow, head): 200:1 gearbox, 10-tooth first pinion.
MX64 = ServoVoice(
    "MX-64",
    gear_ratio=200.0,
    partials=((1, 0.08), (2, 0.05), (6, 0.25), (10, 1.0), (20, 0.45), (30, 0.2)),
    level=0.03,
    noise_level=0.35,
    noise_band_hz=(1500.0, 9000.0),
    full_speed=1.5,
)
#: SR-SEED56 micro servo (wrist and fingers): higher ratio, 12-tooth pinion, quieter.
SR_SEED56 = ServoVoice(
    "SR-SEED56",
    gear_ratio=300.0,
    partials=((1, 0.06), (6, 0.2), (12, 1.0), (24, 0.4), (36, 0.15)),
    level=0.015,
    noise_level=0.4,
    noise_band_hz=(2500.0, 12000.0),
    full_speed=2.0,
)

#: Voice of each motor of ``inputs.MOTOR_NAMES``.
SERVO_VOICES: dict[str, ServoVoice] = {
    "r_shoulder_z": MX64,
    "r_shoulder_y": MX64,
    "r_arm_x": MX64,
    "r_elbow_y": MX64,
    "r_wrist_z": SR_SEED56,
    "r_wrist_x": SR_SEED56,
    "r_indexfingers_x": SR_SEED56,
    "r_thumb_x": SR_SEED56,
    "head_z": MX64,
    "head_y": MX64,
}


def _voice_seed(voice: ServoVoice) -> int:
    return zlib.crc32(repr(voice).encode())


@lru_cache(maxsize=8)
def _whine_table(voice: ServoVoice) -> np.ndarray:
    """Unit-RMS float32 waveform of one rotor revolution (fixed phases per voice)."""
    rng = np.random.default_rng(_voice_seed(voice))
    theta = np.arange(TABLE_SIZE) * (2.0 * np.pi / TABLE_SIZE)
    table = np.zeros(TABLE_SIZE)
    for multiple, gain in voice.partials:
        table += gain * np.sin(multiple * theta + rng.uniform(0.0, 2.0 * np.pi))
    table /= np.sqrt(np.mean(table**2))
    table = table.astype(np.float32)
    table.setflags(write=False)
    return table


@lru_cache(maxsize=8)
def _brush_loop(voice: ServoVoice, sample_rate: int) -> np.ndarray:
    """Brush noise loop of the voice, scaled to ``noise_level`` RMS."""
    low, high = voice.noise_band_hz
    rng = np.random.default_rng(_voice_seed(voice) + 1)

    def magnitude(f: np.ndarray) -> np.ndarray:  # 2nd-order band edges
        f = np.maximum(f, 1e-9)
        return 1.0 / np.sqrt((1.0 + (low / f) ** 4) * (1.0 + (f / high) ** 4))

    loop = shaped_noise_loop(rng, BRUSH_LOOP_SIZE, sample_rate, magnitude)
    loop *= np.float32(voice.noise_level)
    loop.setflags(write=False)
    return loop


def servo_amplitude(voice: ServoVoice, current: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Whine RMS at the reference distance for normalised ``current`` and ``speed`` (rad/s)."""
    speed = np.abs(np.asarray(speed, dtype=np.float64))
    current = np.asarray(current, dtype=np.float64)
    gate = np.clip((speed - STILL_SPEED) / (voice.full_speed - STILL_SPEED), 0.0, 1.0)
    loudness = (CURRENT_FLOOR + current) / (CURRENT_FLOOR + 1.0)
    return voice.level * loudness * gate


def rotor_rate_hz(voice: ServoVoice, speed: np.ndarray, sample_rate: float) -> np.ndarray:
    """Rotor revolutions per second, capped so the top partial stays below 0.42 * sample_rate."""
    rate = voice.gear_ratio * np.abs(np.asarray(speed, dtype=np.float64)) / (2.0 * np.pi)
    return np.minimum(rate, 0.42 * sample_rate / voice.max_multiple)


def _drift(rng: np.random.Generator, n_steps: int, rms: float) -> np.ndarray:
    """Slow seeded drift around 1 (one-pole smoothed noise over steps)."""
    pole = np.exp(-1.0 / JITTER_STEPS)
    scale = rms * np.sqrt((1.0 + pole) / (1.0 - pole))
    noise = rng.standard_normal(n_steps) * (1.0 - pole) * scale
    return 1.0 + scipy.signal.lfilter([1.0], [1.0, -pole], noise)


def _rotor_phase(rate: np.ndarray, start: int, stop: int, spp: int, sr: float) -> np.ndarray:
    """Rotor phase in revolutions (float32, (steps, spp)) for per-step ``rate`` ramped linearly."""
    f1 = rate[start:stop]
    f0 = np.empty_like(f1)
    f0[0] = rate[start - 1] if start > 0 else rate[start]
    f0[1:] = f1[:-1]
    step_turns = (spp * f0 + (f1 - f0) * (spp + 1) / 2.0) / sr
    phase0 = np.concatenate(([0.0], np.cumsum(step_turns)[:-1])) % 1.0
    n = np.arange(1, spp + 1, dtype=np.float64)
    lin = (n / sr).astype(np.float32)
    quad = (n * (n + 1) / (2.0 * spp * sr)).astype(np.float32)
    return (
        phase0.astype(np.float32)[:, None]
        + f0.astype(np.float32)[:, None] * lin[None, :]
        + (f1 - f0).astype(np.float32)[:, None] * quad[None, :]
    )


def render_servos(
    out: np.ndarray,
    voices: tuple[ServoVoice, ...],
    current: np.ndarray,
    speed: np.ndarray,
    positions: np.ndarray,
    left_ear: np.ndarray,
    right_ear: np.ndarray,
    spp: int,
    sample_rate: int,
    rngs: tuple[np.random.Generator, ...],
) -> None:
    """Add every motor's servo noise to ``out`` (float32 (2, n_steps * spp): left, right).

    ``current``, ``speed``: (S, M); ``positions``: (S, M, 3); ears: (S, 3); one rng per motor.
    """
    n_steps = current.shape[0]
    left_out, right_out = out[0], out[1]
    for m, voice in enumerate(voices):
        rng = rngs[m]
        amp = servo_amplitude(voice, current[:, m], speed[:, m])
        runs = active_runs(amp > 0.0)
        if not runs:
            continue
        amp = amp * _drift(rng, n_steps, AMP_JITTER)
        rate = rotor_rate_hz(voice, speed[:, m], sample_rate) * _drift(rng, n_steps, PITCH_JITTER)
        table = _whine_table(voice)
        brush = _brush_loop(voice, sample_rate)
        brush_offset = int(rng.integers(BRUSH_LOOP_SIZE))
        where = place(positions[:, m], left_ear, right_ear, sample_rate)
        mesh_hz = rate * voice.partials[int(np.argmax([g for _, g in voice.partials]))][0]
        ear_amp = amp[:, None] * where.gain * head_shadow(where.lateral, mesh_hz)
        shift_turns = rate[:, None] * where.delay / sample_rate  # phase lag of the delayed wave
        # int32 index arithmetic (2x faster than int64); tables have power-of-two sizes
        brush_shift = (brush_offset - np.rint(where.delay)).astype(np.int32)
        for start, stop in runs:
            phase = _rotor_phase(rate, start, stop, spp, sample_rate)
            sample0 = start * spp
            sample_idx = np.arange(sample0, stop * spp, dtype=np.int32).reshape(-1, spp)
            span = slice(sample0, stop * spp)
            for ear, ear_out in ((0, left_out), (1, right_out)):
                shift = step_ramp(shift_turns[:, ear], start, stop, spp)
                idx = ((phase - shift) * np.float32(TABLE_SIZE)).astype(np.int32)
                idx &= TABLE_SIZE - 1
                noise_idx = sample_idx + brush_shift[start:stop, ear, None]
                noise_idx &= brush.size - 1
                wave = table[idx] + brush[noise_idx]
                wave *= step_ramp(ear_amp[:, ear], start, stop, spp)
                ear_out[span] += wave.reshape(-1)
