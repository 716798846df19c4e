"""Acoustic materials: modal resonances, surface roughness and hardness of toy objects.

A material's modes are given for a characteristic size ``size_m``; :meth:`AcousticMaterial.scaled`
moves them to another size (frequencies scale as 1/size, decay rates with them, so the loss
factor, i.e. the number of cycles a mode rings, is a material constant; gains as 1/sqrt(size),
so the ringing energy per impulse is too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Mapping

__all__ = [
    "AcousticMaterial",
    "MATERIALS",
    "get_material",
    "contact_duration_s",
    "pair_contact_duration_s",
]

#: Contact duration of an ideally hard (hardness 1) and an ideally soft (hardness 0) body, s.
HARD_CONTACT_S = 5e-5
SOFT_CONTACT_S = 4e-3
CONTACT_REF_SIZE_M = 0.05  # size of the striking body these durations hold for


def _check_unit(name: str, field: str, value: float) -> None:
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"material {name!r}: {field}={value!r} outside [0, 1]")


@dataclass(frozen=True)
class AcousticMaterial:
    """How a body sounds when struck, scraped or rolled.

    Attributes:
        name: material name (for messages).
        mode_frequencies_hz: 3 to 6 modal frequencies at size ``size_m``, Hz.
        mode_decay_rates: amplitude decay rate of each mode, 1/s (t60 = 6.9 / rate).
        mode_gains: relative amplitude of each mode per unit impulse.
        roughness: 0 (smooth, quiet high-pitched hiss when scraped) to 1 (rough, loud, low grit).
        hardness: 0 (plush: long contact, dull, quiet) to 1 (hard plastic: short bright click).
        size_m: characteristic size the modes are given for, m.
    """

    name: str
    mode_frequencies_hz: tuple[float, ...]
    mode_decay_rates: tuple[float, ...]
    mode_gains: tuple[float, ...]
    roughness: float
    hardness: float
    size_m: float = 0.05

    def __post_init__(self) -> None:
        freqs = tuple(float(f) for f in self.mode_frequencies_hz)
        decays = tuple(float(d) for d in self.mode_decay_rates)
        gains = tuple(float(g) for g in self.mode_gains)
        if not 3 <= len(freqs) <= 6:
            raise ValueError(f"material {self.name!r}: {len(freqs)} modes given, allowed 3 to 6")
        if len(decays) != len(freqs) or len(gains) != len(freqs):
            raise ValueError(
                f"material {self.name!r}: {len(freqs)} frequencies but {len(decays)} decay rates"
                f" and {len(gains)} gains; all three must have the same length"
            )
        for field, values in (("mode_frequencies_hz", freqs), ("mode_decay_rates", decays)):
            bad = [v for v in values if not (math.isfinite(v) and v > 0)]
            if bad:
                raise ValueError(f"material {self.name!r}: {field} holds {bad[0]!r}; must be > 0")
        bad = [g for g in gains if not (math.isfinite(g) and g >= 0)]
        if bad:
            raise ValueError(f"material {self.name!r}: mode_gains holds {bad[0]!r}; must be >= 0")
        _check_unit(self.name, "roughness", float(self.roughness))
        _check_unit(self.name, "hardness", float(self.hardness))
        if not (math.isfinite(self.size_m) and self.size_m > 0):
            raise ValueError(f"material {self.name!r}: size_m={self.size_m!r}; must be > 0")
        object.__setattr__(self, "mode_frequencies_hz", freqs)
        object.__setattr__(self, "mode_decay_rates", decays)
        object.__setattr__(self, "mode_gains", gains)
        object.__setattr__(self, "roughness", float(self.roughness))
        object.__setattr__(self, "hardness", float(self.hardness))
        object.__setattr__(self, "size_m", float(self.size_m))

    def scaled(self, size_m: float) -> AcousticMaterial:
        """The same material on a body of characteristic size ``size_m`` (m).

        Frequencies and decay rates are multiplied by ``k = self.size_m / size_m``: a smaller
        body rings higher and, at the same loss factor, shorter. Gains are multiplied by
        ``sqrt(k)`` so that each mode's ringing energy per impulse (gain^2 / decay) is unchanged.
        """
        if not (isinstance(size_m, (int, float)) and math.isfinite(size_m) and size_m > 0):
            raise ValueError(f"size_m={size_m!r}; must be a positive finite number of metres")
        factor = self.size_m / float(size_m)
        return replace(
            self,
            mode_frequencies_hz=tuple(f * factor for f in self.mode_frequencies_hz),
            mode_decay_rates=tuple(d * factor for d in self.mode_decay_rates),
            mode_gains=tuple(g * math.sqrt(factor) for g in self.mode_gains),
            size_m=float(size_m),
        )

    @property
    def contact_duration_s(self) -> float:
        """Duration of an impact against an ideally rigid body (see :func:`contact_duration_s`)."""
        return contact_duration_s(self.hardness)


def contact_duration_s(hardness: float) -> float:
    """Contact time of a body of ``hardness`` (and size ``CONTACT_REF_SIZE_M``) against a rigid
    one: log-interpolated between ``HARD_CONTACT_S`` (hardness 1) and ``SOFT_CONTACT_S`` (0)."""
    return HARD_CONTACT_S**hardness * SOFT_CONTACT_S ** (1.0 - hardness)


def pair_contact_duration_s(obj: AcousticMaterial, other: AcousticMaterial) -> float:
    """Contact time of body ``obj`` striking ``other``: their stiffnesses act in series,
    tau^2 = tau_obj^2 + tau_other^2, so the softer body sets it; and as in Hertz contact it grows
    in proportion to the striking body's size (``obj.size_m / CONTACT_REF_SIZE_M``, clamped to
    0.2..5): a small die clicks brighter than a big one."""
    size_factor = min(5.0, max(0.2, obj.size_m / CONTACT_REF_SIZE_M))
    return math.hypot(obj.contact_duration_s, other.contact_duration_s) * size_factor


_LIBRARY = (
    # Solid hard plastic: dice, toy bricks, the white cube. Bright, fairly long ringing click.
    AcousticMaterial(
        "plastic_hard",
        (2100.0, 3900.0, 5600.0, 7800.0),
        (45.0, 80.0, 120.0, 170.0),
        (1.0, 0.55, 0.35, 0.2),
        roughness=0.15,
        hardness=0.9,
        size_m=0.05,
    ),
    # Hollow thin-walled plastic: toy cars, ducks, the robot's printed hand shell. A "bonk".
    AcousticMaterial(
        "plastic_hollow",
        (850.0, 1900.0, 3100.0, 4600.0, 6400.0),
        (30.0, 50.0, 75.0, 100.0, 140.0),
        (1.0, 0.7, 0.45, 0.3, 0.18),
        roughness=0.2,
        hardness=0.75,
        size_m=0.08,
    ),
    # The child's wooden table top (about 0.6 m): low, well damped modes.
    AcousticMaterial(
        "wood",
        (190.0, 430.0, 780.0, 1250.0, 2050.0, 3300.0),
        (22.0, 30.0, 42.0, 58.0, 80.0, 110.0),
        (1.0, 0.8, 0.6, 0.45, 0.3, 0.2),
        roughness=0.45,
        hardness=0.8,
        size_m=0.6,
    ),
    # Rubber balls: damped, fairly dull, moderately loud.
    AcousticMaterial(
        "rubber",
        (420.0, 980.0, 1700.0),
        (120.0, 180.0, 260.0),
        (0.6, 0.35, 0.2),
        roughness=0.5,
        hardness=0.4,
        size_m=0.07,
    ),
    # Plush / fabric toys: almost no ringing, long soft contact.
    AcousticMaterial(
        "plush",
        (260.0, 620.0, 1100.0),
        (400.0, 600.0, 800.0),
        (0.15, 0.08, 0.04),
        roughness=0.85,
        hardness=0.05,
        size_m=0.08,
    ),
    # Foam sponges.
    AcousticMaterial(
        "foam",
        (300.0, 750.0, 1400.0),
        (300.0, 450.0, 600.0),
        (0.2, 0.1, 0.05),
        roughness=0.7,
        hardness=0.12,
        size_m=0.08,
    ),
    # Tissue packs: paper over cardboard; short papery slap, loud rustle when scraped.
    AcousticMaterial(
        "paper",
        (500.0, 1200.0, 2300.0, 3900.0),
        (90.0, 140.0, 200.0, 280.0),
        (0.5, 0.35, 0.25, 0.15),
        roughness=0.6,
        hardness=0.35,
        size_m=0.1,
    ),
    # Toy fruit and vegetables (waxy moulded plastic, partly hollow).
    AcousticMaterial(
        "fruit_wax",
        (700.0, 1600.0, 2800.0, 4200.0),
        (70.0, 110.0, 160.0, 220.0),
        (0.8, 0.5, 0.3, 0.18),
        roughness=0.25,
        hardness=0.6,
        size_m=0.07,
    ),
)

#: Named materials (read-only).
MATERIALS: Mapping[str, AcousticMaterial] = MappingProxyType({m.name: m for m in _LIBRARY})


def get_material(name: str) -> AcousticMaterial:
    """The library material called ``name``; a clear error names the known ones."""
    try:
        return MATERIALS[name]
    except KeyError:
        raise ValueError(
            f"unknown acoustic material {name!r}; known: {', '.join(sorted(MATERIALS))}"
        ) from None
