"""Impact sounds: modal synthesis of both bodies' resonances, excited by a contact pulse.

An impact of normal impulse ``J`` (N*s) adds, at each ear, ``IMPACT_LEVEL * (J / IMPULSE_REF) **
IMPULSE_EXPONENT`` times the pair's impulse response::

    h(t) = sum over bodies w * sum over modes g_m * P(f_m) * exp(-d_m t) * sin(2 pi f_m t) + click

with ``w = 1`` for the object and ``OTHER_BODY_WEIGHT`` for the body it hits. ``P(f) = 1 /
sqrt(1 + (f tau / 0.7) ** 4)`` is the lowpass of a half-sine contact pulse lasting ``tau`` (the
pair's contact duration, long for soft bodies), so soft impacts are duller; soft bodies also have
small, quickly decaying modes, so they are quieter and shorter. ``click`` is a short noise burst
(length ``tau`` + 0.4 ms, lowpassed at 0.5 / tau) scaled by the softer body's hardness. Each pair
has ``N_VARIANTS`` seeded responses (mode gains and frequencies jittered, as striking a body in
different places does); each impact picks one and a seeded sub-step onset.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np
import scipy.signal

from .materials import AcousticMaterial, pair_contact_duration_s
from .spatial import head_shadow, place

__all__ = [
    "IMPACT_LEVEL",
    "IMPULSE_REF",
    "IMPULSE_EXPONENT",
    "OTHER_BODY_WEIGHT",
    "JUMP_RATIO",
    "MIN_IMPULSE",
    "N_VARIANTS",
    "ImpactEvent",
    "PairResponse",
    "pair_response",
    "render_impacts",
]

IMPACT_LEVEL = 0.08  # response scale at the reference distance for an impulse of IMPULSE_REF
IMPULSE_REF = 0.01  # N*s: a 10 g die dropped from about 5 cm
IMPULSE_EXPONENT = 0.8  # amplitude grows a little slower than the impulse
OTHER_BODY_WEIGHT = 0.2  # the hit body (table, hand) is heavier: its modes move less
JUMP_RATIO = 2.0  # a persisting contact makes an impact when J > JUMP_RATIO * J_prev + MIN_IMPULSE
MIN_IMPULSE = 2e-4  # N*s; weaker onsets are inaudible and skipped
N_VARIANTS = 4
CLICK_LEVEL = 0.3
MAX_RING_S = 1.5
GAIN_JITTER = 0.25  # mode gains vary uniformly within +-25 % between variants
FREQ_JITTER = 0.004  # relative RMS of the mode frequency variation between variants


@dataclass(frozen=True)
class ImpactEvent:
    """One detected impact: physics step, world position (3,), impulse (N*s), materials."""

    step: int
    position: tuple[float, float, float]
    impulse: float
    object_material: AcousticMaterial
    other_material: AcousticMaterial


@dataclass(frozen=True)
class PairResponse:
    """Impulse responses of a material pair: ``variants`` (N_VARIANTS, length) float32 and the
    power-weighted mean frequency ``centroid_hz`` (used for the head shadow)."""

    variants: np.ndarray
    centroid_hz: float


def pulse_lowpass(freq_hz: np.ndarray, contact_s: float) -> np.ndarray:
    """Spectral envelope of a half-sine contact pulse of duration ``contact_s``, 1 at DC."""
    return 1.0 / np.sqrt(1.0 + (np.asarray(freq_hz) * contact_s / 0.7) ** 4)


def _pair_key(obj: AcousticMaterial, other: AcousticMaterial) -> int:
    return zlib.crc32(repr((obj, other)).encode())


def pair_response(
    obj: AcousticMaterial, other: AcousticMaterial, sample_rate: int, seed: int
) -> PairResponse:
    """Seeded impulse responses of ``obj`` striking ``other`` (deterministic per seed and pair)."""
    rng = np.random.default_rng([seed, 2, _pair_key(obj, other)])
    tau = pair_contact_duration_s(obj, other)
    freqs, decays, gains = [], [], []
    for material, weight in ((obj, 1.0), (other, OTHER_BODY_WEIGHT)):
        for f, d, g in zip(
            material.mode_frequencies_hz, material.mode_decay_rates, material.mode_gains
        ):
            if f < 0.45 * sample_rate:
                freqs.append(f)
                decays.append(d)
                gains.append(weight * g)
    freqs_a = np.array(freqs)
    decays_a = np.array(decays)
    gains_a = np.array(gains) * pulse_lowpass(freqs_a, tau)
    length = int(min(MAX_RING_S, 6.9 / decays_a.min() if freqs else 0.01) * sample_rate) + 1
    t = np.arange(length) / sample_rate
    click_len = max(4, int((tau + 4e-4) * sample_rate))
    click_hardness = min(obj.hardness, other.hardness)
    pole = math.exp(-2.0 * math.pi * min(0.5 / tau, 0.4 * sample_rate) / sample_rate)
    variants = np.zeros((N_VARIANTS, length))
    for v in range(N_VARIANTS):
        g = gains_a * rng.uniform(1.0 - GAIN_JITTER, 1.0 + GAIN_JITTER, size=gains_a.size)
        f = freqs_a * (1.0 + FREQ_JITTER * rng.standard_normal(freqs_a.size))
        modes = np.exp(-np.outer(t, decays_a)) * np.sin(2.0 * np.pi * np.outer(t, f))
        variants[v] = modes @ g
        burst = rng.standard_normal(click_len) * np.exp(-np.arange(click_len) / (0.3 * click_len))
        burst = scipy.signal.lfilter([1.0 - pole], [1.0, -pole], burst)
        variants[v, :click_len] += CLICK_LEVEL * click_hardness * burst
    power = gains_a**2 / (2.0 * decays_a)
    centroid = float(np.sum(power * freqs_a) / np.sum(power)) if freqs else 1000.0
    out = variants.astype(np.float32)
    out.setflags(write=False)
    return PairResponse(variants=out, centroid_hz=centroid)


def render_impacts(
    out: np.ndarray,
    events: list[ImpactEvent],
    left_ear: np.ndarray,
    right_ear: np.ndarray,
    spp: int,
    sample_rate: int,
    seed: int,
    cache: dict,
) -> None:
    """Add every impact in ``events`` to ``out`` (float32 (2, n_samples)); ears are per step
    (S, 3). ``cache`` keeps pair responses between calls."""
    if not events:
        return
    n_samples = out.shape[1]
    rng = np.random.default_rng([seed, 3])
    onsets = rng.integers(0, spp, size=len(events))
    choices = rng.integers(0, N_VARIANTS, size=len(events))
    steps = np.array([e.step for e in events])
    where = place(
        np.array([e.position for e in events]), left_ear[steps], right_ear[steps], sample_rate
    )
    for i, event in enumerate(events):
        key = (event.object_material, event.other_material)
        response = cache.get(key)
        if response is None:
            response = pair_response(*key, sample_rate, seed)
            cache[key] = response
        h = response.variants[choices[i]]
        amplitude = IMPACT_LEVEL * (event.impulse / IMPULSE_REF) ** IMPULSE_EXPONENT
        shadow = head_shadow(where.lateral[i], response.centroid_hz)
        for ear in (0, 1):
            delay = where.delay[i, ear]
            whole = int(delay)
            frac = np.float32(delay - whole)
            start = int(event.step) * spp + int(onsets[i]) + whole
            if start >= n_samples:
                continue
            stop = min(n_samples, start + h.size + 1)
            gain = np.float32(amplitude * where.gain[i, ear] * shadow[ear])
            seg = out[ear, start:stop]
            # linear-interpolation fractional delay: (1 - frac) h[n] + frac h[n - 1]
            k = stop - start
            seg[: min(k, h.size)] += (gain * (1.0 - frac)) * h[: min(k, h.size)]
            seg[1:k] += (gain * frac) * h[: k - 1]
