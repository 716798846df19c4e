"""A synthetic corpus in the packed format (``collect.packed``), for tests and quick runs:
its streams actually carry the label (the action in the motor trajectories and sounds, the
object's shape, colour and identity in the visual features, its weight in the motor
currents); the teacher set adds verb synonyms and sigma 0.01 noise. No simulation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from collect.language import ACTIONS, EMIL_OBJECT_NAMES, label_words
from collect.layout import packed_path
from collect.packed import MODALITIES, STREAM_DIMS, CorpusError, pack_rows, write_packed

# Per EMIL object (EMIL_OBJECT_NAMES, in that order): shape category, colour, heavy?
_PROPERTIES: dict[str, tuple[str, str, bool]] = {
    "blue ball": ("ball", "blue", False), "blue_plush ball": ("ball", "blue", False),
    "red_plush ball": ("ball", "red", False), "orange_plush ball": ("ball", "orange", False),
    "white cube": ("cube", "white", False), "big_yellow die": ("die", "yellow", True),
    "medium_yellow die": ("die", "yellow", False), "small_yellow die": ("die", "yellow", False),
    "yellow sponge": ("sponge", "yellow", False), "green sponge": ("sponge", "green", False),
    "blue tissues": ("tissues", "blue", False), "pink tissues": ("tissues", "pink", False),
    "yellow apple": ("fruit", "yellow", True), "light_green apple": ("fruit", "green", False),
    "heavy_green apple": ("fruit", "green", True), "realistic_green apple": ("fruit", "green", True),
    "red car": ("car", "red", True), "blue car": ("car", "blue", True),
    "yellow car": ("car", "yellow", True), "green car": ("car", "green", True),
    "light tomato": ("fruit", "red", False), "heavy tomato": ("fruit", "red", True),
    "small_red ball": ("ball", "red", False), "large_red ball": ("ball", "red", True),
    "small banana": ("fruit", "yellow", False), "plush banana": ("fruit", "yellow", False),
    "heavy banana": ("fruit", "yellow", True), "aubergine banana": ("fruit", "purple", True),
    "yellow duck": ("animal", "yellow", False), "purple duck": ("animal", "purple", False),
    "orange fish": ("animal", "orange", False), "yellow seal": ("animal", "yellow", False),
}
assert tuple(_PROPERTIES) == EMIL_OBJECT_NAMES
# (object name as EMIL writes it, shape category, colour, heavy?)
SYNTHETIC_OBJECTS: tuple[tuple[str, str, str, bool], ...] = tuple((n, *_PROPERTIES[n]) for n in EMIL_OBJECT_NAMES)
# action synonyms for the synthetic teacher variants (verbs only; all pronounceable)
_TEACHER_SYNONYMS: dict[str, tuple[str, ...]] = {
    "push": ("press", "shove"), "pull": ("draw", "tug"),
    "lift": ("raise", "hoist"), "scoot": ("slide", "glide"),
}
_SHAPES = tuple(sorted({o[1] for o in SYNTHETIC_OBJECTS}))
_COLORS = tuple(sorted({o[2] for o in SYNTHETIC_OBJECTS}))


def _structure(seed: int) -> dict[str, np.ndarray]:
    """The fixed 'world' of the synthetic corpus: key poses, sound and visual signatures."""
    rng = np.random.default_rng([seed, 7919])
    return {
        "poses": rng.uniform(0.15, 0.85, size=(len(ACTIONS), 4, 8)),  # 4 key poses x 8 joints
        "sound": rng.normal(0.0, 1.0, size=(len(ACTIONS), 13)),
        "shape_vis": rng.normal(0.0, 1.0, size=(len(_SHAPES), 19)),
        "color_vis": rng.normal(0.0, 1.0, size=(len(_COLORS), 19)),
        "object_vis": rng.normal(0.0, 0.5, size=(len(SYNTHETIC_OBJECTS), 19)),
        "motion_vis": rng.normal(0.0, 1.0, size=(len(ACTIONS), 19)),
        "friction": rng.normal(0.0, 0.7, size=(len(SYNTHETIC_OBJECTS), 13)),
    }


def _streams(world: dict[str, np.ndarray], action: int, obj: int, length: int,
             steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample's au, sm, vi streams, zero after ``length``."""
    s = np.linspace(0.0, 1.0, length)
    heavy = SYNTHETIC_OBJECTS[obj][3]
    # sensorimotor: smooth interpolation through the action's key poses, currents by weight
    poses = world["poses"][action]
    knots = np.linspace(0.0, 1.0, len(poses))
    pos = np.stack([np.interp(s, knots, poses[:, j]) for j in range(8)], axis=1)
    velocity = np.abs(np.gradient(pos, axis=0)) * length / 4.0
    contact = np.exp(-((s - 0.5) / 0.2) ** 2)[:, None]
    load = 0.35 if heavy else 0.1
    cur = 0.2 + 0.3 * velocity + load * contact * (1.0 + 0.5 * (np.arange(8) % 3))
    sm = np.concatenate([pos, cur], axis=1) + rng.normal(0.0, 0.02, size=(length, 16))
    sm = np.clip(sm, 0.0, 1.0)
    # auditory: motor sound signature while moving, object friction while in contact
    moving = velocity.mean(axis=1, keepdims=True) / (velocity.mean() + 1e-9)
    au = (0.6 * moving * world["sound"][action] + contact * world["friction"][obj]
          + rng.normal(0.0, 0.3, size=(length, 13)))
    # visual: object appearance (shape, colour, identity) plus the action's motion
    shape = _SHAPES.index(SYNTHETIC_OBJECTS[obj][1])
    color = _COLORS.index(SYNTHETIC_OBJECTS[obj][2])
    look = world["shape_vis"][shape] + world["color_vis"][color] + world["object_vis"][obj]
    vi = (0.5 * look[None, :] + 0.5 * s[:, None] * world["motion_vis"][action]
          + rng.normal(0.0, 0.05, size=(length, 19)))
    out = []
    for array, dim in ((au, 13), (sm, 16), (vi, 19)):
        padded = np.zeros((steps, dim), dtype=np.float32)
        padded[:length] = array
        out.append(padded)
    return out[0], out[1], out[2]


SYNTH_DEFAULTS = {"n_samples": 240, "seed": 0, "max_len": 740, "teacher_variants": 2}  # `model synth`


def make_synthetic_corpus(corpus_dir: str | Path, n_samples: int, seed: int, max_len: int = SYNTH_DEFAULTS["max_len"],
                          min_len: int | None = None, teacher_variants: int = SYNTH_DEFAULTS["teacher_variants"],
                          max_phonemes: int = 25,
                          modalities: tuple[str, ...] = MODALITIES) -> Path:
    """Write ``<corpus_dir>/packed/original.npz`` (and ``teacher.npz`` if ``teacher_variants``).

    ``n_samples`` interactions, each an (action, object) pair drawn with ``seed``, perception
    length uniform in [``min_len`` (default 0.6 ``max_len``), ``max_len``]. The teacher set
    holds every original pair plus ``teacher_variants`` copies with the verb replaced by a
    synonym and Gaussian noise (sigma 0.01) on the perception, sharing the original's
    ``sample_id``. ``modalities`` chooses which streams are written. Returns ``corpus_dir``.
    """
    if n_samples < 1:
        raise CorpusError(f"n_samples must be at least 1, got {n_samples}")
    min_len = max(2, int(0.6 * max_len)) if min_len is None else min_len
    if not 2 <= min_len <= max_len:
        raise CorpusError(f"need 2 <= min_len <= max_len, got {min_len} and {max_len}")
    bad = [m for m in modalities if m not in STREAM_DIMS]
    if bad or not modalities:
        raise CorpusError(f"unknown modality {bad[0] if bad else '(none)'!r}; allowed: "
                          f"{', '.join(MODALITIES)}")
    rng = np.random.default_rng(seed)
    world = _structure(seed)
    actions = rng.integers(0, len(ACTIONS), size=n_samples)
    objects = rng.integers(0, len(SYNTHETIC_OBJECTS), size=n_samples)
    lengths = rng.integers(min_len, max_len + 1, size=n_samples)
    rows = []
    for i in range(n_samples):
        streams = _streams(world, int(actions[i]), int(objects[i]), int(lengths[i]), max_len, rng)
        name, shape, color, heavy = SYNTHETIC_OBJECTS[objects[i]]
        action = ACTIONS[actions[i]]
        soft = "plush" in name or shape == "sponge"
        rows.append(dict(streams=streams, words=label_words(action, name), length=int(lengths[i]),
                         sample_id=f"{action}/{i}", action=action, object_name=name,
                         object_shape=shape, object_color=color, object_mass=0.11 if heavy else 0.03,
                         object_softness=0.85 if soft else 0.1))
    corpus_dir = Path(corpus_dir)
    pack = lambda rs: pack_rows([_chosen(r, modalities) for r in rs], steps=max_len,
                                phoneme_width=max_phonemes)
    write_packed(packed_path(corpus_dir, teacher=False), pack(rows))
    if teacher_variants > 0:
        teacher_rows = []
        for row in rows:
            teacher_rows.append(row)
            synonyms = _TEACHER_SYNONYMS[row["action"]]
            for v in range(teacher_variants):
                noisy = tuple(_noisy(s, row["length"], rng) for s in row["streams"])
                words = [synonyms[v % len(synonyms)]] + row["words"][1:]
                teacher_rows.append(dict(row, streams=noisy, words=words))
        write_packed(packed_path(corpus_dir, teacher=True), pack(teacher_rows))
    return corpus_dir


def _noisy(stream: np.ndarray, length: int, rng: np.random.Generator) -> np.ndarray:
    out = stream.copy()
    out[:length] += rng.normal(0.0, 0.01, size=(length, stream.shape[1])).astype(np.float32)
    return out


def _chosen(row: dict, modalities: tuple[str, ...]) -> dict:
    """A row for `pack_rows`: the chosen modalities' streams, unpadded."""
    return dict(row, streams={m: row["streams"][k][:row["length"]] for k, m in enumerate(MODALITIES)
                              if m in modalities})
