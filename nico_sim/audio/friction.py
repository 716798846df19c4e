"""Sliding (scrape) and rolling noise, mixed from octave noise bands with per-step band levels.

Scrape, per contact: RMS at the reference distance
``SCRAPE_LEVEL * sqrt(N * v_slip / SCRAPE_POWER_REF) * (0.25 + 0.75 r) * (0.3 + 0.7 h)``
(acoustic power proportional to the frictional power ``N * v``; ``r`` mean roughness of the two
surfaces, ``h`` the softer one's hardness). Its spectrum is a log-Gaussian over the octave bands
centred at ``v_slip / wavelength(r)`` (surface texture from 10 um, smooth, to 200 um, rough: faster
and smoother is higher), ``0.8 + 1.2 r`` octaves wide, clipped to 150..9000 Hz.

Rolling, per contact: a low rumble of RMS
``ROLL_LEVEL * min(v_roll / ROLL_SPEED_REF, 3) * sqrt(min(N / ROLL_FORCE_REF, 10)) * (0.3 + 0.7 h)``
with a 4th-order lowpass band shape whose corner rises with speed
(``(100 + 1500 v_roll) * (0.7 + 0.6 r)`` Hz, at most 2 kHz).

All contacts of one kind share a bus: band levels add per ear (with each contact's distance gain
and per-band head shadow); the bus is delayed per ear by the level-weighted mean of the contacts'
propagation delays.
"""

from __future__ import annotations

import numpy as np

from .envelopes import active_runs, step_ramp
from .noise import BAND_CENTERS_HZ, band_loops
from .spatial import head_shadow, place

__all__ = [
    "SCRAPE_LEVEL",
    "SCRAPE_POWER_REF",
    "ROLL_LEVEL",
    "ROLL_SPEED_REF",
    "ROLL_FORCE_REF",
    "ContactTrack",
    "scrape_bands",
    "roll_bands",
    "render_bus",
]

SCRAPE_LEVEL = 0.02
SCRAPE_POWER_REF = 0.1  # W: 1 N dragged at 0.1 m/s
ROLL_LEVEL = 0.015
ROLL_SPEED_REF = 0.2  # m/s
ROLL_FORCE_REF = 1.0  # N
SMOOTH_WAVELENGTH_M = 1e-5
ROUGH_WAVELENGTH_M = 2e-4

_CENTERS = np.array(BAND_CENTERS_HZ)
_LOG_CENTERS = np.log2(_CENTERS)


class ContactTrack:
    """Flat per-contact arrays of a recorded episode (C contacts in all)."""

    def __init__(
        self,
        step: np.ndarray,
        position: np.ndarray,
        normal_force: np.ndarray,
        slip_speed: np.ndarray,
        rolling_speed: np.ndarray,
        roughness: np.ndarray,
        hardness: np.ndarray,
    ) -> None:
        self.step = step
        self.position = position
        self.normal_force = normal_force
        self.slip_speed = slip_speed
        self.rolling_speed = rolling_speed
        self.roughness = roughness
        self.hardness = hardness

    def __len__(self) -> int:
        return int(self.step.size)


def _unit_power(weights: np.ndarray) -> np.ndarray:
    norm = np.sqrt(np.sum(weights**2, axis=-1, keepdims=True))
    return weights / np.maximum(norm, 1e-12)


def scrape_bands(track: ContactTrack) -> np.ndarray:
    """(C, B) scrape RMS per octave band at the reference distance."""
    r, h = track.roughness, track.hardness
    power = track.normal_force * track.slip_speed / SCRAPE_POWER_REF
    level = np.sqrt(power) * (0.25 + 0.75 * r) * (0.3 + 0.7 * h) * SCRAPE_LEVEL
    wavelength = SMOOTH_WAVELENGTH_M ** (1.0 - r) * ROUGH_WAVELENGTH_M**r
    center = np.clip(track.slip_speed / wavelength, 150.0, 9000.0)
    width = 0.8 + 1.2 * r
    octaves = (_LOG_CENTERS[None, :] - np.log2(center)[:, None]) / width[:, None]
    return level[:, None] * _unit_power(np.exp(-0.5 * octaves**2))


def roll_bands(track: ContactTrack) -> np.ndarray:
    """(C, B) rolling RMS per octave band at the reference distance."""
    v, r, h = track.rolling_speed, track.roughness, track.hardness
    force = np.sqrt(np.minimum(track.normal_force / ROLL_FORCE_REF, 10.0))
    level = ROLL_LEVEL * np.minimum(v / ROLL_SPEED_REF, 3.0) * force * (0.3 + 0.7 * h)
    corner = np.minimum((100.0 + 1500.0 * v) * (0.7 + 0.6 * r), 2000.0)
    shape = 1.0 / np.sqrt(1.0 + (_CENTERS[None, :] / corner[:, None]) ** 4)
    return level[:, None] * _unit_power(shape)


def render_bus(
    out: np.ndarray,
    track: ContactTrack,
    bands: np.ndarray,
    n_steps: int,
    left_ear: np.ndarray,
    right_ear: np.ndarray,
    spp: int,
    sample_rate: int,
    rng: np.random.Generator,
) -> None:
    """Add a noise bus with per-contact band levels ``bands`` (C, B) to ``out`` (2, n_samples)."""
    n_bands = bands.shape[1]
    loops = band_loops(sample_rate)
    offsets = [int(rng.integers(loop.size)) for loop in loops]
    if len(track) == 0 or not np.any(bands > 0.0):
        return
    steps = track.step
    where = place(track.position, left_ear[steps], right_ear[steps], sample_rate)
    # (C, B, 2): each contact's band level at each ear
    ear_bands = bands[:, :, None] * where.gain[:, None, :] * head_shadow(
        where.lateral[:, None], _CENTERS[None, :]
    )
    level = np.zeros((n_steps, n_bands, 2))
    np.add.at(level, steps, ear_bands)
    weight = bands.sum(axis=1)
    delay_sum = np.zeros((n_steps, 2))
    np.add.at(delay_sum, steps, weight[:, None] * where.delay)
    weight_sum = np.bincount(steps, weights=weight, minlength=n_steps)
    delay = delay_sum / np.maximum(weight_sum, 1e-30)[:, None]
    # steps without a sounding contact (fade-outs) keep the last known delay
    known = weight_sum > 0.0
    last = np.maximum.accumulate(np.where(known, np.arange(n_steps), 0))
    last[: int(np.argmax(known))] = int(np.argmax(known))
    delay = np.rint(delay[last]).astype(np.int32)
    for start, stop in active_runs(level.max(axis=(1, 2)) > 0.0):
        sample_idx = np.arange(start * spp, stop * spp, dtype=np.int32).reshape(-1, spp)
        span = slice(start * spp, stop * spp)
        for ear in (0, 1):
            idx = sample_idx - delay[start:stop, ear, None]  # int32: faster gathers and modulo
            acc = np.zeros((stop - start, spp), dtype=np.float32)
            for b in range(n_bands):
                if not np.any(level[start:stop, b, ear] > 0.0):
                    continue
                loop = loops[b]
                read = idx + np.int32(offsets[b])
                read %= np.int32(loop.size)
                acc += step_ramp(level[:, b, ear], start, stop, spp) * loop[read]
            out[ear, span] += acc.reshape(-1)
