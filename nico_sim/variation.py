"""Seeded scene variation: the knobs a corpus can vary per episode, their ranges, and one
episode's drawn values (``SceneVariation``).

Each knob is drawn from its own stream of the episode's variation seed, so adding a knob to
``--vary`` leaves the values of the others unchanged. Without knobs nothing is drawn and
every code path is the unvaried one (the same corpus, byte for byte).

Knobs and their default ranges (``DEFAULT_RANGES``; a corpus may narrow or widen them within
``LIMITS``):
- ``placement``: where the human puts the object: an offset from the marked spot, uniform in
  ``dx_m`` (away from the robot) and ``dy_m`` (to its left), and a yaw uniform in
  +-``yaw_deg`` (a full turn) for a toy whose footprint is round or square
  (``ObjectSpec.turns_freely``), in +-``long_yaw_deg`` for a long one, which the hand takes
  only front first; replaces the small "about 1 cm, 6 degrees" placement of an unvaried
  episode. The default ranges are where NICO's arm does all four actions (measured in
  docs/simulation.md, "What it does not do"): its hand reaches about 4 cm beyond the marked
  spot at grasp height, so an object put 3 cm beyond it is pushed less than 2 cm; put 1.5 cm
  nearer the robot the big die is pushed aside by the hand's sweep from home (every seed
  tried), and 2-3 cm nearer a banana, a car or the die are no longer pulled (the hand cannot
  come from behind them without turning: 40 degrees at 4.5 cm); across the table 19 of the
  27 misses in 360 episodes lay 2.7-5 cm to the side; and the open hand spans a long toy's
  width, not its length (turned 20 degrees the tissues no longer fit).
- ``lighting``: the lamp's direction (azimuth uniform in +-``azimuth_deg`` around the fixed
  lamp's, elevation in ``elevation_deg``), its diffuse intensity and the ambient term
  (uniform in their ranges), and its colour temperature in kelvin (uniform, converted to
  RGB by ``kelvin_rgb``).
- ``camera``: the head's pose: head_z and head_y offsets (degrees, uniform in +-range) from
  the pose that looks at the marked spot, held by the head motors, so the logged head
  positions show them.
- ``texture``: the table top from a set of procedural textures (``TABLE_TEXTURES``, uniform),
  and each object's colour another shade of its colour name: hue turned by +-``hue_deg``,
  saturation and value scaled by 1 +- ``saturation`` / ``value`` (uniform).
- ``noise``: the read noise an unvaried episode lacks: position jitter of +-1 encoder tick
  (uniform; Dynamixel MX-64: 4096 ticks a turn, 0.088 deg; the SR-SEED56 wrist and finger
  servos taken as 10-bit, 0.35 deg) and microphone background noise (Gaussian, at
  ``mic_dbfs`` dB full scale RMS per channel: a quiet room through NICO's ear microphones,
  an assumption, not a measurement). Currents are noisy in every episode already
  (``nico_sim.current``: the drivers' sensor noise and quantisation). The levels are fixed;
  the noise's seed varies per episode.
- ``room``: a room round the table instead of the white void (``nico_sim.render.room``): the
  wall colour (uniform from ``WALL_COLORS``) and the floor (from ``FLOOR_TEXTURES``), the
  distances of the wall the robot faces (``far_wall_m``), of the wall behind it
  (``back_wall_m``) and of the side walls (``side_wall_m``), uniform in their ranges, and a
  window in the far wall: its centre along the wall uniform in +-``window_y_m`` (kept on the
  wall), its width and sill height uniform in theirs. Visual only: it changes pixels, never
  the physics.
- ``distractors``: ``count`` other catalog objects (a whole number uniform in the range, never
  the episode's object), put down on the table beyond the arm's reach and the object's
  zone, each yawed uniformly in +-``yaw_deg`` (``nico_sim.distractors`` says how the positions
  are chosen). The label and the ground-truth boxes stay the episode's object's.

``SCENE_VARIANTS`` are four fixed scenes (CALVIN-style A-D; A the unvaried one), each a
``SceneVariation`` with its own lamp, head pose and spot on the table.
"""
from __future__ import annotations

import colorsys
import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from .distractors import Distractor, draw_distractors
from .objects.catalog import object_spec
from .render.room import FLOOR_TEXTURES, WALL_COLORS, Room
from .render.table_textures import TABLE_TEXTURES

# where the arm does all four actions (measured: docs/simulation.md), and what may be asked
PLACEMENT_NEAR, PLACEMENT_FAR = -0.01, 0.02  # m along x (away from the robot) from the marked spot
PLACEMENT_SIDE = 0.025  # m either side (y)
PLACEMENT_LONG_YAW = 10.0  # deg a long toy may be turned from front first
PLACEMENT_LIMIT = 0.08  # m: the largest offset a range may ask for, on either axis

KNOBS = ("placement", "lighting", "camera", "noise", "texture", "room", "distractors")

DEFAULT_RANGES: dict[str, dict[str, object]] = {
    "placement": {"dx_m": [PLACEMENT_NEAR, PLACEMENT_FAR], "dy_m": [-PLACEMENT_SIDE, PLACEMENT_SIDE], "yaw_deg": 180.0,
                  "long_yaw_deg": PLACEMENT_LONG_YAW},
    "lighting": {"azimuth_deg": 60.0, "elevation_deg": [35.0, 80.0], "diffuse": [0.2, 0.5],
                 "ambient": [0.45, 0.75], "kelvin": [2700.0, 6500.0]},
    "camera": {"head_z_deg": 4.0, "head_y_deg": 4.0},
    "noise": {"mic_dbfs": -60.0},
    "texture": {"hue_deg": 6.0, "saturation": 0.12, "value": 0.12},
    "room": {"far_wall_m": [1.6, 2.4], "back_wall_m": [0.6, 1.2], "side_wall_m": [1.2, 2.0],
             "window_y_m": 0.6, "window_width_m": [0.6, 1.2], "sill_m": [0.2, 0.5]},
    "distractors": {"count": [1.0, 2.0], "yaw_deg": 180.0},
}
# what a range may be set to (a `--vary-config` outside these is refused)
LIMITS: dict[str, dict[str, tuple[float, float]]] = {
    "placement": {"dx_m": (-PLACEMENT_LIMIT, PLACEMENT_LIMIT), "dy_m": (-PLACEMENT_LIMIT, PLACEMENT_LIMIT),
                  "yaw_deg": (0.0, 180.0), "long_yaw_deg": (0.0, 180.0)},
    "lighting": {"azimuth_deg": (0.0, 180.0), "elevation_deg": (10.0, 90.0), "diffuse": (0.0, 1.0),
                 "ambient": (0.0, 1.0), "kelvin": (1500.0, 10000.0)},
    "camera": {"head_z_deg": (0.0, 15.0), "head_y_deg": (0.0, 15.0)},
    "noise": {"mic_dbfs": (-100.0, -20.0)},
    "texture": {"hue_deg": (0.0, 15.0), "saturation": (0.0, 0.3), "value": (0.0, 0.3)},
    # walls beyond the arm, the table and the caregiver's camera, within the cameras' far plane
    "room": {"far_wall_m": (1.5, 3.0), "back_wall_m": (0.5, 2.0), "side_wall_m": (1.0, 2.5),
             "window_y_m": (0.0, 2.0), "window_width_m": (0.3, 2.0), "sill_m": (0.0, 1.0)},
    "distractors": {"count": (1.0, 3.0), "yaw_deg": (0.0, 180.0)},
}
WHOLE_NUMBERS = {("distractors", "count")}  # ranges that take whole numbers only

MX64_TICK_DEG = 360.0 / 4096
SR_TICK_DEG = 360.0 / 1024
# the fixed lamp (nico_sim.render.renderers.LIGHT): direction (0.6, 0.5, 2.0)
_LAMP_AZIMUTH_DEG = math.degrees(math.atan2(0.5, 0.6))


class VariationError(ValueError):
    """An unknown knob, or a range outside what the knob allows."""


def check_knobs(knobs) -> tuple[str, ...]:
    """The knobs in canonical order; a VariationError naming an unknown one."""
    knobs = tuple(knobs)
    for k in knobs:
        if k not in KNOBS:
            raise VariationError(f"unknown --vary knob {k!r}: allowed {', '.join(KNOBS)}")
    return tuple(k for k in KNOBS if k in knobs)


def check_ranges(ranges: dict | None) -> dict[str, dict[str, object]]:
    """The default ranges updated with ``ranges`` (knob -> {name: value}); a VariationError
    naming any unknown knob or name, or a value outside LIMITS."""
    out = {k: dict(v) for k, v in DEFAULT_RANGES.items()}
    for knob, values in (ranges or {}).items():
        if knob not in KNOBS:
            raise VariationError(f"unknown knob {knob!r} in the variation ranges: allowed {', '.join(KNOBS)}")
        for name, value in dict(values).items():
            if name not in LIMITS[knob]:
                raise VariationError(f"{knob}.{name}: unknown range; allowed {', '.join(LIMITS[knob])}")
            lo, hi = LIMITS[knob][name]
            vals = list(value) if isinstance(value, (list, tuple)) else [value]
            if not all(isinstance(v, (int, float)) and lo <= v <= hi for v in vals) or \
                    len(vals) != (2 if isinstance(DEFAULT_RANGES[knob][name], list) else 1) or \
                    (len(vals) == 2 and vals[0] > vals[1]):
                shape = "[low, high]" if isinstance(DEFAULT_RANGES[knob][name], list) else "a number"
                raise VariationError(f"{knob}.{name} = {value!r}: must be {shape} within [{lo}, {hi}]")
            if (knob, name) in WHOLE_NUMBERS and any(v != int(v) for v in vals):
                raise VariationError(f"{knob}.{name} = {value!r}: must be whole numbers within [{lo}, {hi}]")
            out[knob][name] = [float(v) for v in vals] if len(vals) == 2 else float(vals[0])
    return out


@dataclass(frozen=True)
class Light:
    """The lamp of one episode, in PyBullet's getCameraImage terms."""

    direction: tuple[float, float, float]
    color: tuple[float, float, float]
    diffuse: float
    ambient: float
    kelvin: float

    def render_kw(self, base: dict) -> dict:
        return {**base, "lightDirection": self.direction, "lightColor": self.color,
                "lightDiffuseCoeff": self.diffuse, "lightAmbientCoeff": self.ambient}


@dataclass(frozen=True)
class SceneVariation:
    """One episode's drawn values; a knob not varied is None."""

    placement: tuple[float, float, float] | None = None  # dx, dy (m), yaw (rad)
    light: Light | None = None
    head_offset_deg: tuple[float, float] | None = None  # head_z, head_y
    noise_seed: int | None = None
    mic_dbfs: float | None = None
    placement_shift: tuple[float, float] | None = None  # dx, dy (m) added to the human placement
    table_texture: str | None = None  # one of nico_sim.render.table_textures.TABLE_TEXTURES
    object_tint: tuple[float, float, float] | None = None  # hue shift (deg), saturation and value factors
    scene_variant: str | None = None  # the preset (SCENE_VARIANTS) these values come from
    room: Room | None = None  # floor, walls and window round the table (nico_sim.render.room)
    distractors: tuple[Distractor, ...] | None = None  # other objects on the table (nico_sim.distractors)

    @property
    def empty(self) -> bool:
        return self == SceneVariation()

    def as_record(self) -> dict:
        """Plain data for a sample's manifest (only the knobs varied)."""
        out: dict = {}
        if self.placement is not None:
            dx, dy, yaw = self.placement
            out["placement"] = {"dx_m": dx, "dy_m": dy, "yaw_deg": math.degrees(yaw)}
        if self.light is not None:
            out["lighting"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.light).items()}
        if self.head_offset_deg is not None:
            out["camera"] = {"head_z_offset_deg": self.head_offset_deg[0], "head_y_offset_deg": self.head_offset_deg[1]}
        if self.noise_seed is not None:
            out["noise"] = {"seed": self.noise_seed, "position_ticks": 1, "mic_dbfs": self.mic_dbfs}
        if self.table_texture is not None:
            out["texture"] = {"table": self.table_texture, "object_hue_deg": self.object_tint[0],
                              "object_saturation_factor": self.object_tint[1],
                              "object_value_factor": self.object_tint[2]}
        if self.placement_shift is not None:
            out["placement_shift"] = {"dx_m": self.placement_shift[0], "dy_m": self.placement_shift[1]}
        if self.room is not None:
            out["room"] = self.room.as_record()
        if self.distractors is not None:
            out["distractors"] = [d.as_record() for d in self.distractors]
        if self.scene_variant is not None:
            out["scene_variant"] = self.scene_variant
        return out

    def merged(self, other: SceneVariation) -> SceneVariation:
        """These values, with ``other``'s wherever it sets one."""
        return replace(self, **{f.name: getattr(other, f.name) for f in fields(other)
                                if getattr(other, f.name) is not None})


def kelvin_rgb(kelvin: float) -> tuple[float, float, float]:
    """An RGB colour (max component 1) of black-body light at ``kelvin``, from Planck's law
    integrated against rough R, G, B bands (600, 550, 450 nm), normalised to 6500 K = white."""
    def planck(lam_nm: float, t: float) -> float:
        lam = lam_nm * 1e-9
        return 1.0 / (lam ** 5 * (math.exp(1.4388e-2 / (lam * t)) - 1.0))

    bands = (600.0, 550.0, 450.0)
    ref = [planck(b, 6500.0) for b in bands]
    rgb = [planck(b, kelvin) / r for b, r in zip(bands, ref)]
    top = max(rgb)
    return tuple(round(c / top, 6) for c in rgb)


def _uniform(rng, spec) -> float:
    if isinstance(spec, list):
        return float(rng.uniform(spec[0], spec[1]))
    return float(rng.uniform(-spec, spec))


def draw_variation(knobs, seed: int, ranges: dict | None = None, object_name: str | None = None) -> SceneVariation:
    """The values of ``knobs`` for an episode with variation seed ``seed``; ``object_name``:
    the episode's object, which the distractors are never and keep clear of (None: any
    catalog object may be drawn, and they keep clear of the largest)."""
    knobs = check_knobs(knobs)
    ranges = check_ranges(ranges)
    # one stream per knob, spawned in a fixed order: a knob added later takes the next child
    streams = dict(zip(KNOBS, np.random.SeedSequence(int(seed)).spawn(len(KNOBS))))
    values: dict = {}
    if "placement" in knobs:
        values["placement"] = _draw_placement(np.random.default_rng(streams["placement"]),
                                              ranges["placement"], object_name)
    if "lighting" in knobs:
        rng, r = np.random.default_rng(streams["lighting"]), ranges["lighting"]
        az = math.radians(_LAMP_AZIMUTH_DEG + _uniform(rng, r["azimuth_deg"]))
        el = math.radians(_uniform(rng, r["elevation_deg"]))
        direction = (round(math.cos(el) * math.cos(az), 6), round(math.cos(el) * math.sin(az), 6),
                     round(math.sin(el), 6))
        diffuse, ambient, kelvin = (_uniform(rng, r["diffuse"]), _uniform(rng, r["ambient"]),
                                    _uniform(rng, r["kelvin"]))
        values["light"] = Light(direction, kelvin_rgb(kelvin), diffuse, ambient, kelvin)
    if "camera" in knobs:
        rng, r = np.random.default_rng(streams["camera"]), ranges["camera"]
        values["head_offset_deg"] = (_uniform(rng, r["head_z_deg"]), _uniform(rng, r["head_y_deg"]))
    if "noise" in knobs:
        values["noise_seed"] = int(streams["noise"].generate_state(1)[0])
        values["mic_dbfs"] = float(ranges["noise"]["mic_dbfs"])
    if "texture" in knobs:
        rng, r = np.random.default_rng(streams["texture"]), ranges["texture"]
        values["table_texture"] = TABLE_TEXTURES[int(rng.integers(len(TABLE_TEXTURES)))]
        values["object_tint"] = (_uniform(rng, r["hue_deg"]), 1.0 + _uniform(rng, r["saturation"]),
                                 1.0 + _uniform(rng, r["value"]))
    if "room" in knobs:
        values["room"] = _draw_room(np.random.default_rng(streams["room"]), ranges["room"])
    if "distractors" in knobs:
        rng, r = np.random.default_rng(streams["distractors"]), ranges["distractors"]
        values["distractors"] = draw_distractors(rng, object_name, r["count"], r["yaw_deg"],
                                                 PLACEMENT_LIMIT)
    return SceneVariation(**values)


def _draw_placement(rng, r: dict, object_name: str | None) -> tuple[float, float, float]:
    """dx, dy (m) and yaw (rad): a toy that turns freely (or none named) any yaw in
    +-yaw_deg, a long one within +-long_yaw_deg of front first."""
    dx, dy = _uniform(rng, r["dx_m"]), _uniform(rng, r["dy_m"])
    free = object_name is None or object_spec(object_name).turns_freely
    return dx, dy, math.radians(_uniform(rng, r["yaw_deg"] if free else min(r["yaw_deg"], r["long_yaw_deg"])))


def _draw_room(rng, r: dict) -> Room:
    wall = list(WALL_COLORS)[int(rng.integers(len(WALL_COLORS)))]
    floor = FLOOR_TEXTURES[int(rng.integers(len(FLOOR_TEXTURES)))]
    far, back, side = _uniform(rng, r["far_wall_m"]), _uniform(rng, r["back_wall_m"]), _uniform(rng, r["side_wall_m"])
    width = min(_uniform(rng, r["window_width_m"]), 2.0 * side)
    room_y = side - width / 2  # the window stays on its wall
    window_y = float(np.clip(_uniform(rng, r["window_y_m"]), -room_y, room_y))
    return Room(wall, floor, far, back, side, window_y, width, _uniform(rng, r["sill_m"]))


def tinted(rgb: tuple[float, float, float], tint: tuple[float, float, float]) -> tuple[float, float, float]:
    """An RGB colour (0..1) with its hue turned by tint[0] degrees and its saturation and
    value scaled by tint[1] and tint[2] (clipped to [0, 1]): the same colour name, another shade."""
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    h = (h + tint[0] / 360.0) % 1.0
    return tuple(round(c, 6) for c in colorsys.hsv_to_rgb(h, min(1.0, s * tint[1]), min(1.0, v * tint[2])))


def tick_deg(motor_is_mx64: np.ndarray) -> np.ndarray:
    """Per motor, one encoder tick in degrees (MX-64 or SR-SEED56)."""
    return np.where(motor_is_mx64, MX64_TICK_DEG, SR_TICK_DEG)


def add_position_noise(pos_deg: np.ndarray, mx64: np.ndarray, seed: int) -> np.ndarray:
    """Position readings [T, motors] with a jitter of +-1 encoder tick (uniform)."""
    rng = np.random.default_rng([int(seed), 1])
    return pos_deg + rng.uniform(-1.0, 1.0, pos_deg.shape) * tick_deg(mx64)[None, :]


def add_mic_noise(audio: np.ndarray, dbfs: float, seed: int) -> np.ndarray:
    """Stereo audio with independent Gaussian background noise at ``dbfs`` RMS per channel."""
    rng = np.random.default_rng([int(seed), 2])
    sigma = 10.0 ** (dbfs / 20.0)
    return (audio + rng.normal(0.0, sigma, audio.shape)).astype(audio.dtype)


# CALVIN-style fixed scenes (`collect run --scene-variant A,B,C,D`): each differs from the
# others in the lamp, the head's pose and where on the table the object is put (the human's
# small placement noise on top; the spots lie across the table, where the arm does all four
# actions: within 0.5 cm of the mark along x); A is the unvaried scene. The knobs a variant fixes cannot be
# drawn by --vary as well.
SCENE_VARIANTS: dict[str, SceneVariation] = {
    "A": SceneVariation(scene_variant="A"),
    "B": SceneVariation(light=Light((-0.55, 0.55, 0.63), kelvin_rgb(3000.0), 0.30, 0.55, 3000.0),
                        head_offset_deg=(3.0, 0.0), placement_shift=(0.0, 0.01), scene_variant="B"),
    "C": SceneVariation(light=Light((0.15, 0.0, 0.99), kelvin_rgb(6500.0), 0.45, 0.70, 6500.0),
                        head_offset_deg=(0.0, -3.0), placement_shift=(0.005, -0.01), scene_variant="C"),
    "D": SceneVariation(light=Light((0.35, -0.75, 0.56), kelvin_rgb(4200.0), 0.25, 0.50, 4200.0),
                        head_offset_deg=(-3.0, 2.0), placement_shift=(-0.005, 0.005), scene_variant="D"),
}
VARIANT_KNOBS = ("placement", "lighting", "camera")  # what the variants fix


def check_scene_variants(names, knobs=()) -> tuple[str, ...]:
    """The variants named (in the order given); a VariationError for an unknown or repeated
    one, or a --vary knob that the variants fix."""
    names = tuple(names)
    for v in names:
        if v not in SCENE_VARIANTS:
            raise VariationError(f"unknown --scene-variant {v!r}: allowed {', '.join(SCENE_VARIANTS)}")
    if len(set(names)) != len(names):
        raise VariationError(f"--scene-variant {','.join(names)}: a variant named twice")
    clash = [k for k in knobs if k in VARIANT_KNOBS]
    if names and clash:
        raise VariationError(f"--vary {','.join(clash)} with --scene-variant: the variants fix "
                             f"{', '.join(VARIANT_KNOBS)}; vary only {', '.join(k for k in KNOBS if k not in VARIANT_KNOBS)}")
    return names
