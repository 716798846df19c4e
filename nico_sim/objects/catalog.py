"""The object catalog: 30 EMIL toys as data (``catalog.toml``), loaded and checked.

Each entry holds category, shape, dimensions, mass, friction, restitution, softness,
colour, texture, acoustic material and the label words. ``object_spec(name)`` raises one
clear error listing the valid names for an unknown object.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..urdf_builder import HAND_OPENING

CATALOG_PATH = Path(__file__).with_name("catalog.toml")
CATEGORIES = ("ball", "cube", "die", "sponge", "tissues", "fruit", "car", "animal")
SHAPES = ("sphere", "box", "ellipsoid", "fruit", "banana", "car", "duck", "fish", "seal")
CHARACTERISTICS = ("heavy", "light", "plush", "big", "small", "medium", "large", "realistic", "aubergine")
TEXTURES = ("plain", "plush", "dots", "wood_grain", "pores", "print", "speckle", "car", "banana", "animal")
EMIL_OBJECT_NAMES: tuple[str, ...] = (
    "blue ball", "blue_plush ball", "red_plush ball", "orange_plush ball", "white cube",
    "big_yellow die", "medium_yellow die", "small_yellow die", "yellow sponge", "green sponge",
    "blue tissues", "pink tissues", "yellow apple", "light_green apple", "heavy_green apple",
    "realistic_green apple", "red car", "blue car", "yellow car", "green car", "light tomato",
    "heavy tomato", "small_red ball", "large_red ball", "small banana", "plush banana",
    "heavy banana", "aubergine banana", "yellow duck", "purple duck", "orange fish", "yellow seal",
)
"""The real EMIL recording's list of 32 objects (the simulation builds 30 of them)."""
BANANA_ARC = 0.9  # radians a banana bends over its length
GRASP_PALM_CLEARANCE = 0.024  # m: how far behind the hand's grasp point an object's rear may reach
HAND_FIT = HAND_OPENING - 0.010  # m: the widest object the open hand closes on (5 mm each side)
# A banana's body is a thin round tube that curves sideways: the fingers close on it below
# its top (a 2.6 cm tube slips out of fingers closing at 2.7 cm), centred across the tube
# where they close (docs/simulation.md, "What it does not do").
BANANA_GRASP_HEIGHT = 0.021  # m above the table


class UnknownObjectError(ValueError):
    """An object name that is not in the catalog."""


@dataclass(frozen=True)
class ObjectSpec:
    """One toy: everything the builder, the sensors and the labels need to know about it."""

    name: str
    category: str
    shape: str
    description: str
    dims: tuple[float, ...]
    mass: float
    lateral_friction: float
    rolling_friction: float
    spinning_friction: float
    restitution: float
    softness: float
    color: tuple[float, float, float]
    texture: str
    material: str
    noun: str
    color_word: str
    characteristic: str

    @property
    def label_words(self) -> tuple[str, ...]:
        """The object's words in its name's order, e.g. ('heavy', 'green', 'apple')."""
        return tuple(self.name.replace("_", " ").split())

    @property
    def size(self) -> float:
        """Characteristic size in metres: the largest extent of the object."""
        return 2.0 * max(self.half_extents)

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half size of the object's bounding box in its own frame (x, y, z)."""
        d = self.dims
        if self.shape == "sphere":
            return (d[0], d[0], d[0])
        if self.shape == "box":
            return (d[0] / 2, d[1] / 2, d[2] / 2)
        if self.shape in ("ellipsoid", "fruit"):
            return (d[0], d[1], d[2])
        if self.shape == "banana":
            r = d[0] / BANANA_ARC
            return (d[0] / 2, (r * (1 - math.cos(BANANA_ARC / 2)) + d[1]) / 2, d[1] / 2)
        if self.shape == "car":
            return (d[0] / 2, d[1] / 2, (d[2] + d[3] * 1.2) / 2)
        return (d[0] / 2, d[1] / 2, d[2] / 2)

    @property
    def grasp_height(self) -> float | None:
        """The grasp point's height above the table (m), where the object's shape fixes it;
        None: from its bounding box (``nico_sim.actions.plan.GRASP_HEIGHT``)."""
        return BANANA_GRASP_HEIGHT if self.shape == "banana" else None

    @property
    def grasped_across_part(self) -> bool:
        """Whether the hand centres across the part it closes on rather than across the whole
        bounding box: a curved banana's tube lies off its box's middle."""
        return self.shape == "banana"

    @property
    def grasp_setback(self) -> float:
        """How far behind its centre the hand grasps the object (long objects by their rear part)."""
        return max(0.0, self.half_extents[0] - GRASP_PALM_CLEARANCE)

    @property
    def turns_freely(self) -> bool:
        """Whether the hand takes the object at any yaw: a round footprint, or a square one
        whose diagonal fits the open hand as its width must (``validate``). A long toy, or a
        square one too wide turned (the big die: 7.8 cm across its corners, 6.8 cm fit), must
        lie front first, about as the hand meets it at the spot (measured in
        docs/simulation.md: turned 20 degrees the tissues are too wide for the open hand,
        turned round the cars and bananas are grasped off their rear)."""
        hx, hy, _ = self.half_extents
        if self.shape in ("sphere", "fruit") or (self.shape == "ellipsoid" and math.isclose(hx, hy)):
            return True
        return self.shape == "box" and math.isclose(hx, hy) and 2 * math.hypot(hx, hy) <= HAND_FIT

    @property
    def rolls(self) -> bool:
        """Balls roll freely and cars roll on their wheels."""
        return self.category in ("ball", "car")


def _spec(entry: dict) -> ObjectSpec:
    lat, roll, spin = entry["friction"]
    return ObjectSpec(
        name=entry["name"], category=entry["category"], shape=entry["shape"],
        description=entry["description"], dims=tuple(float(x) for x in entry["dims"]),
        mass=float(entry["mass"]), lateral_friction=float(lat), rolling_friction=float(roll),
        spinning_friction=float(spin), restitution=float(entry["restitution"]),
        softness=float(entry["softness"]), color=tuple(float(c) for c in entry["color"]),
        texture=entry["texture"], material=entry["material"], noun=entry["noun"],
        color_word=entry["color_word"], characteristic=entry["characteristic"],
    )


def validate(spec: ObjectSpec) -> None:
    """Raise ValueError naming the object and the property that is out of its plausible range."""
    def bad(what: str) -> None:
        raise ValueError(f"catalog entry {spec.name!r}: {what}")

    if spec.name not in EMIL_OBJECT_NAMES:
        bad("name is not in EMIL's object list")
    if spec.category not in CATEGORIES:
        bad(f"category {spec.category!r} not in {CATEGORIES}")
    if spec.shape not in SHAPES:
        bad(f"shape {spec.shape!r} not in {SHAPES}")
    if spec.texture not in TEXTURES:
        bad(f"texture {spec.texture!r} not in {TEXTURES}")
    if not 0.005 <= spec.mass <= 0.5:
        bad(f"mass {spec.mass} kg outside a toy's [0.005, 0.5] kg")
    if not all(0.005 <= d <= 0.2 for d in spec.dims):
        bad(f"dims {spec.dims} outside [0.005, 0.2] m")
    if not 0.1 <= spec.lateral_friction <= 1.5:
        bad(f"lateral friction {spec.lateral_friction} outside [0.1, 1.5]")
    if not (0.0 <= spec.rolling_friction <= 0.05 and 0.0 <= spec.spinning_friction <= 0.05):
        bad("rolling/spinning friction outside [0, 0.05]")
    if not 0.0 <= spec.restitution <= 0.9:
        bad(f"restitution {spec.restitution} outside [0, 0.9]")
    if not 0.0 <= spec.softness <= 1.0:
        bad(f"softness {spec.softness} outside [0, 1]")
    if len(spec.color) != 3 or not all(0.0 <= c <= 1.0 for c in spec.color):
        bad(f"color {spec.color} is not RGB in [0, 1]")
    if spec.characteristic and spec.characteristic not in CHARACTERISTICS:
        bad(f"characteristic {spec.characteristic!r} not in {CHARACTERISTICS}")
    words = spec.label_words
    if words[-1] != spec.noun or (spec.color_word and spec.color_word not in words):
        bad(f"label words {words} disagree with noun {spec.noun!r} / color {spec.color_word!r}")
    if len(words) > 3:
        bad(f"name has {len(words)} words; with the action a label may have at most 4")
    grasp_width = 2 * spec.half_extents[1]
    if grasp_width > HAND_FIT:
        bad(f"width across the hand {grasp_width:.3f} m leaves under 5 mm each side of the hand's "
            f"{HAND_OPENING:.3f} m opening")


@lru_cache(maxsize=1)
def catalog() -> dict[str, ObjectSpec]:
    """All 30 objects by name, in catalog order, validated."""
    with open(CATALOG_PATH, "rb") as f:
        entries = tomllib.load(f)["object"]
    specs = {}
    for e in entries:
        s = _spec(e)
        validate(s)
        if s.name in specs:
            raise ValueError(f"catalog entry {s.name!r} appears twice")
        specs[s.name] = s
    return specs


def object_names() -> tuple[str, ...]:
    return tuple(catalog())


def object_spec(name: str) -> ObjectSpec:
    """The catalog entry of an object; an unknown name raises one error listing the valid names."""
    try:
        return catalog()[name]
    except KeyError:
        raise UnknownObjectError(
            f"unknown object {name!r}; valid objects: {', '.join(repr(n) for n in catalog())}"
        ) from None


def name_seed(name: str) -> int:
    """A stable integer from an object name (for deterministic textures), independent of hashing salt."""
    return int.from_bytes(name.encode(), "little") % (2**32 - 1)


def rgb255(spec: ObjectSpec) -> np.ndarray:
    return np.round(np.asarray(spec.color) * 255).astype(np.uint8)
