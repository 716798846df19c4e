"""Noise sources: seamless shaped-noise loops (read at any offset, cheap per sample), the octave
band bank that friction and rolling are built from, and the room/microphone noise floor."""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np
import scipy.fft
import scipy.signal

__all__ = [
    "NOISE_FLOOR_DBFS",
    "ROOM_SHARE",
    "ROOM_CORNER_HZ",
    "ROOM_CORRELATION",
    "BAND_CENTERS_HZ",
    "shaped_noise_loop",
    "band_loops",
    "noise_floor",
]

#: RMS of the noise floor per channel, dBFS (room noise plus microphone self-noise).
NOISE_FLOOR_DBFS = -60.0
ROOM_SHARE = 0.5  # fraction of the floor's power that is room noise (the rest: mic self-noise)
ROOM_CORNER_HZ = 250.0  # room noise is white noise through a one-pole lowpass at this corner
ROOM_CORRELATION = 0.5  # correlation of the room noise between the two microphones

#: Centres of the octave bands friction and rolling noise are mixed from, Hz.
BAND_CENTERS_HZ = tuple(62.5 * 2.0**b for b in range(9))

_BAND_LOOP_SEED = 0x5EED_BA4D  # band loops are fixed; sources pick seeded read offsets


def shaped_noise_loop(
    rng: np.random.Generator,
    length: int,
    sample_rate: float,
    magnitude: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """A periodic (seamless when read modulo ``length``) float32 noise of unit RMS whose magnitude
    spectrum follows ``magnitude(freq_hz)``."""
    spectrum = scipy.fft.rfft(rng.standard_normal(length))
    spectrum *= magnitude(scipy.fft.rfftfreq(length, 1.0 / sample_rate))
    loop = scipy.fft.irfft(spectrum, n=length)
    rms = float(np.sqrt(np.mean(loop**2)))
    if rms == 0.0:
        raise ValueError("noise magnitude response is zero everywhere")
    return (loop / rms).astype(np.float32)


def _octave_window(center_hz: float) -> Callable[[np.ndarray], np.ndarray]:
    """Power-complementary octave window: cos(pi/2 * log2(f / fc)) within one octave of fc."""

    def magnitude(freq: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            octaves = np.log2(np.maximum(freq, 1e-9) / center_hz)
        return np.where(np.abs(octaves) < 1.0, np.cos(0.5 * np.pi * octaves), 0.0)

    return magnitude


@lru_cache(maxsize=4)
def band_loops(sample_rate: int) -> tuple[np.ndarray, ...]:
    """One unit-RMS noise loop per octave band of ``BAND_CENTERS_HZ``; loop lengths differ
    (4096 * (17 + 2b) samples) so their mixture does not repeat audibly. Fixed (not seeded):
    sources decorrelate by reading them at seeded offsets."""
    rng = np.random.default_rng(_BAND_LOOP_SEED)
    loops = []
    for b, center in enumerate(BAND_CENTERS_HZ):
        loop = shaped_noise_loop(rng, 4096 * (17 + 2 * b), sample_rate, _octave_window(center))
        loop.setflags(write=False)
        loops.append(loop)
    return tuple(loops)


def _one_pole_lowpass(
    x: np.ndarray, corner_hz: float, sample_rate: float, rng: np.random.Generator
) -> np.ndarray:
    """Unit-variance one-pole lowpass (float32) of unit white noise ``x``, started in its
    stationary state."""
    pole = float(np.exp(-2.0 * np.pi * corner_hz / sample_rate))
    out_var = (1.0 - pole) / (1.0 + pole)
    zi = np.array([pole * rng.standard_normal() * np.sqrt(out_var)], dtype=np.float32)
    b = np.array([1.0 - pole], dtype=np.float32)
    a = np.array([1.0, -pole], dtype=np.float32)
    y, _ = scipy.signal.lfilter(b, a, x, zi=zi)
    return y * np.float32(1.0 / np.sqrt(out_var))


def noise_floor(
    rng: np.random.Generator,
    n_samples: int,
    sample_rate: float,
    level_dbfs: float = NOISE_FLOOR_DBFS,
) -> np.ndarray:
    """Stereo float32 (2, n_samples) noise floor of expected RMS ``level_dbfs`` per channel:
    room noise (lowpassed, partly correlated between ears) plus independent white mic noise."""
    rms = 10.0 ** (level_dbfs / 20.0)
    room_rms = rms * np.sqrt(ROOM_SHARE)
    mic_rms = rms * np.sqrt(1.0 - ROOM_SHARE)
    # uniform white noise of unit variance: the same flat spectrum as Gaussian noise, 4x cheaper
    white = (rng.random((4, n_samples), dtype=np.float32) - np.float32(0.5)) * np.float32(
        np.sqrt(12.0)
    )
    rho = np.float32(ROOM_CORRELATION)
    room_left = white[0]
    room_right = rho * white[0] + np.float32(np.sqrt(1.0 - rho**2)) * white[1]
    out = np.empty((2, n_samples), dtype=np.float32)
    out[0] = room_rms * _one_pole_lowpass(room_left, ROOM_CORNER_HZ, sample_rate, rng)
    out[1] = room_rms * _one_pole_lowpass(room_right, ROOM_CORNER_HZ, sample_rate, rng)
    out[0] += mic_rms * white[2]
    out[1] += mic_rms * white[3]
    return out
