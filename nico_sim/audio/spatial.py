"""Binaural placement of a point source for two microphones ("ears") on the robot's head.

Each ear hears a source at distance ``r`` with gain ``REFERENCE_DISTANCE_M / max(r, NEAR_FIELD_M)``
(1/r spreading, clamped in the near field), delayed by ``r / SPEED_OF_SOUND`` (the interaural
time difference follows from the path difference), and the ear on the far side of the head is
shadowed by ``SHADOW_MAX_DB * f / (f + SHADOW_CORNER_HZ) * |lateral|`` dB, where ``lateral`` is the
cosine between the interaural axis (left to right ear) and the direction from the head centre to
the source (+1: fully right). The model is front/back symmetric, so ear positions are enough.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SPEED_OF_SOUND",
    "REFERENCE_DISTANCE_M",
    "NEAR_FIELD_M",
    "SHADOW_MAX_DB",
    "SHADOW_CORNER_HZ",
    "Placement",
    "place",
    "head_shadow",
]

SPEED_OF_SOUND = 343.0  # m/s, air at 20 C
REFERENCE_DISTANCE_M = 0.3  # a source's nominal level is what an ear hears at this distance
NEAR_FIELD_M = 0.05  # distance gain stops growing closer than this
SHADOW_MAX_DB = 20.0  # far-ear attenuation for a fully lateral source at high frequency
SHADOW_CORNER_HZ = 1500.0  # frequency at which the shadow reaches half of SHADOW_MAX_DB


@dataclass(frozen=True)
class Placement:
    """Where sources sit relative to the ears; leading axes follow the source positions.

    Attributes:
        gain: (..., 2) distance gain at the left and right ear.
        delay: (..., 2) propagation delay to each ear, samples.
        lateral: (...) cosine of the source direction with the left-to-right ear axis.
    """

    gain: np.ndarray
    delay: np.ndarray
    lateral: np.ndarray


def place(
    source: np.ndarray, left_ear: np.ndarray, right_ear: np.ndarray, sample_rate: float
) -> Placement:
    """Distance gains, delays and laterality of ``source`` (..., 3) for ears (..., 3)
    (broadcast against each other)."""
    source = np.asarray(source, dtype=np.float64)
    left_ear = np.asarray(left_ear, dtype=np.float64)
    right_ear = np.asarray(right_ear, dtype=np.float64)
    dist = np.stack(
        (
            np.linalg.norm(source - left_ear, axis=-1),
            np.linalg.norm(source - right_ear, axis=-1),
        ),
        axis=-1,
    )
    gain = REFERENCE_DISTANCE_M / np.maximum(dist, NEAR_FIELD_M)
    delay = dist * (sample_rate / SPEED_OF_SOUND)
    axis = right_ear - left_ear
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    to_source = source - 0.5 * (left_ear + right_ear)
    norm = np.linalg.norm(to_source, axis=-1)
    lateral = np.sum(to_source * axis, axis=-1) / np.maximum(norm, 1e-9)
    return Placement(gain=gain, delay=delay, lateral=np.clip(lateral, -1.0, 1.0))


def head_shadow(lateral: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """Head-shadow gains (..., 2) for (left, right) ears; ``lateral`` and ``freq_hz`` broadcast."""
    lateral = np.asarray(lateral, dtype=np.float64)
    freq_hz = np.asarray(freq_hz, dtype=np.float64)
    shadow_db = SHADOW_MAX_DB * freq_hz / (freq_hz + SHADOW_CORNER_HZ)
    left = 10.0 ** (-shadow_db * np.maximum(lateral, 0.0) / 20.0)
    right = 10.0 ** (-shadow_db * np.maximum(-lateral, 0.0) / 20.0)
    return np.stack(np.broadcast_arrays(left, right), axis=-1)
