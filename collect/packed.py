"""The packed training set: the contract between the corpus tools (``collect``) and the trainer.

A packed set is one ``.npz`` file per data variant, ``<corpus>/packed/original.npz`` and
``<corpus>/packed/teacher.npz``, holding one row per (perception, description) pair:
zero-padded perception streams ``au`` [N, T, 13], ``sm`` [N, T, 16] and ``vi`` [N, T, 19]
with their common ``lengths``, the phoneme sequence (indices into the 44-symbol inventory,
``-1`` padded), the label words and the bookkeeping columns (``sample_id``, action, object
name, shape and colour). A corpus may lack a stream (for example ``vi`` when it was
collected without visual features); :attr:`PackedSet.modalities` says which are present.

:func:`make_synthetic_corpus` writes a small corpus in this format whose streams actually
carry the label (action in the motor trajectories and sounds, object shape, colour and
identity in the visual features, weight in the motor currents), for tests and quick runs.
"""
from __future__ import annotations

import dataclasses
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from collect.language import PHONEME_INVENTORY, label_words, phoneme_indices

FORMAT_VERSION = 1
STREAM_DIMS: dict[str, int] = {"au": 13, "sm": 16, "vi": 19}
MODALITIES: tuple[str, ...] = tuple(STREAM_DIMS)
MAX_WORDS = 4
VARIANT_FILES: dict[bool, str] = {False: "original.npz", True: "teacher.npz"}
_STRING_FIELDS = ("labels", "sample_id", "action", "object_name", "object_shape", "object_color")
# Optional per-row object properties (float [N]; absent in sets written before they existed):
# the mass in kg and the softness in [0, 1] of the object, from the catalog.
_PROPERTY_FIELDS = ("object_mass", "object_softness")


class CorpusError(ValueError):
    """A corpus or packed set that cannot be used; the message is one line naming the problem."""


@dataclass
class PackedSet:
    """All arrays of one packed set (see the module docstring for shapes and meaning)."""

    lengths: np.ndarray
    phonemes: np.ndarray
    phoneme_lengths: np.ndarray
    words: np.ndarray
    labels: np.ndarray
    sample_id: np.ndarray
    action: np.ndarray
    object_name: np.ndarray
    object_shape: np.ndarray
    object_color: np.ndarray
    vocabulary: np.ndarray
    au: np.ndarray | None = None
    sm: np.ndarray | None = None
    vi: np.ndarray | None = None
    object_mass: np.ndarray | None = None
    object_softness: np.ndarray | None = None
    phoneme_inventory: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array(PHONEME_INVENTORY))
    format_version: int = FORMAT_VERSION

    @property
    def modalities(self) -> tuple[str, ...]:
        """The perception streams present, in the canonical order au, sm, vi."""
        return tuple(m for m in MODALITIES if getattr(self, m) is not None)

    @property
    def n_pairs(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def max_steps(self) -> int:
        """T, the padded perception length."""
        return int(getattr(self, self.modalities[0]).shape[1]) if self.modalities else 0

    def stream(self, modality: str) -> np.ndarray:
        """The [N, T, dim] array of one modality; a clear error if unknown or absent."""
        if modality not in STREAM_DIMS:
            raise CorpusError(f"unknown modality {modality!r}; allowed: {', '.join(MODALITIES)}")
        array = getattr(self, modality)
        if array is None:
            have = ", ".join(self.modalities) or "none"
            raise CorpusError(f"the packed set has no {modality!r} stream (it has: {have})")
        return array

    def require(self, modalities: tuple[str, ...] | list[str]) -> None:
        """Raise :class:`CorpusError` unless every modality asked for is present."""
        for m in modalities:
            self.stream(m)

    def subset(self, rows: np.ndarray) -> PackedSet:
        """A new set holding only ``rows`` (vocabulary and inventory unchanged)."""
        per_row = {f.name for f in dataclasses.fields(self)} - {
            "vocabulary", "phoneme_inventory", "format_version"}
        changes = {name: (None if getattr(self, name) is None else getattr(self, name)[rows])
                   for name in per_row}
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        """Check shapes, dtypes and value ranges; raise :class:`CorpusError` on the first problem."""
        n = self.n_pairs
        if self.format_version != FORMAT_VERSION:
            raise CorpusError(f"packed format_version {self.format_version} is not supported "
                              f"(this reader knows version {FORMAT_VERSION})")
        if not self.modalities:
            raise CorpusError("the packed set holds no perception stream (need at least one "
                              f"of {', '.join(MODALITIES)})")
        if n == 0:
            raise CorpusError("the packed set holds no pairs")
        steps = None
        for m in self.modalities:
            array = getattr(self, m)
            if array.ndim != 3 or array.shape[0] != n or array.shape[2] != STREAM_DIMS[m]:
                raise CorpusError(f"stream {m!r} has shape {tuple(array.shape)}; expected "
                                  f"[{n}, T, {STREAM_DIMS[m]}]")
            if steps is not None and array.shape[1] != steps:
                raise CorpusError(f"stream {m!r} has {array.shape[1]} steps but another stream "
                                  f"has {steps}; all streams share T")
            steps = array.shape[1]
            if not np.isfinite(array).all():
                raise CorpusError(f"stream {m!r} contains NaN or infinite values")
        if self.lengths.shape != (n,):
            raise CorpusError(f"lengths has shape {tuple(self.lengths.shape)}; expected [{n}]")
        if self.lengths.min() < 1 or self.lengths.max() > steps:
            raise CorpusError(f"lengths must lie in [1, {steps}]; found "
                              f"[{self.lengths.min()}, {self.lengths.max()}]")
        for m in self.modalities:
            array = getattr(self, m)
            after_end = np.arange(steps)[None, :] >= self.lengths[:, None]
            if np.any(array[after_end] != 0):
                raise CorpusError(f"stream {m!r} is not zero after lengths[i] (padding must be 0)")
        inventory = tuple(str(p) for p in self.phoneme_inventory)
        if inventory != PHONEME_INVENTORY:
            raise CorpusError("phoneme_inventory differs from collect.language.PHONEME_INVENTORY "
                              f"({len(inventory)} symbols; expected {len(PHONEME_INVENTORY)})")
        if self.phonemes.ndim != 2 or self.phonemes.shape[0] != n:
            raise CorpusError(f"phonemes has shape {tuple(self.phonemes.shape)}; expected [{n}, P]")
        if self.phoneme_lengths.shape != (n,):
            raise CorpusError(f"phoneme_lengths has shape {tuple(self.phoneme_lengths.shape)}; "
                              f"expected [{n}]")
        width = self.phonemes.shape[1]
        if self.phoneme_lengths.min() < 1 or self.phoneme_lengths.max() > width:
            raise CorpusError(f"phoneme_lengths must lie in [1, {width}]")
        real = np.arange(width)[None, :] < self.phoneme_lengths[:, None]
        if np.any(self.phonemes[real] < 0) or np.any(self.phonemes[real] >= len(PHONEME_INVENTORY)):
            raise CorpusError(f"phoneme indices must lie in [0, {len(PHONEME_INVENTORY) - 1}]")
        if np.any(self.phonemes[~real] != -1):
            raise CorpusError("phonemes must be padded with -1 after phoneme_lengths[i]")
        if self.words.ndim != 2 or self.words.shape[0] != n:
            raise CorpusError(f"words has shape {tuple(self.words.shape)}; expected [{n}, {MAX_WORDS}]")
        for name in _STRING_FIELDS + _PROPERTY_FIELDS:
            value = getattr(self, name)
            if value is not None and value.shape != (n,):
                raise CorpusError(f"{name} has shape {tuple(value.shape)}; expected [{n}]")
        vocabulary = set(str(w) for w in self.vocabulary)
        unknown = sorted(set(str(w) for w in self.words.ravel() if w) - vocabulary)
        if unknown:
            raise CorpusError(f"words not in vocabulary: {', '.join(unknown[:5])}")


def packed_path(corpus_dir: str | Path, teacher: bool = False) -> Path:
    """Where the original (or teacher) packed set of a corpus lives."""
    return Path(corpus_dir) / "packed" / VARIANT_FILES[bool(teacher)]


def write_packed(path: str | Path, packed: PackedSet) -> Path:
    """Validate ``packed`` and write it to ``path`` atomically (temp file, then rename)."""
    packed.validate()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {
        "lengths": packed.lengths.astype(np.int32),
        "phonemes": packed.phonemes.astype(np.int16),
        "phoneme_lengths": packed.phoneme_lengths.astype(np.int32),
        "words": packed.words.astype(str),
        "vocabulary": packed.vocabulary.astype(str),
        "phoneme_inventory": np.asarray(packed.phoneme_inventory).astype(str),
        "format_version": np.array(packed.format_version, dtype=np.int64),
    }
    for name in _STRING_FIELDS:
        arrays[name] = getattr(packed, name).astype(str)
    for name in _PROPERTY_FIELDS:
        if getattr(packed, name) is not None:
            arrays[name] = getattr(packed, name).astype(np.float32)
    for m in packed.modalities:
        arrays[m] = getattr(packed, m).astype(np.float32)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez_compressed(handle, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_packed(corpus_dir: str | Path, teacher: bool = False) -> PackedSet:
    """Read ``<corpus_dir>/packed/{original,teacher}.npz``; :class:`CorpusError` if unusable."""
    corpus_dir = Path(corpus_dir)
    if not corpus_dir.is_dir():
        raise CorpusError(f"corpus directory not found: {corpus_dir}")
    path = packed_path(corpus_dir, teacher)
    if not path.is_file():
        kind = "teacher" if teacher else "original"
        raise CorpusError(f"no {kind} packed set at {path} (pack the corpus first, or write a "
                          "synthetic one with `python -m model synth --out DIR`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError) as exc:
        raise CorpusError(f"cannot read packed set {path}: {exc}") from None
    required = ("lengths", "phonemes", "phoneme_lengths", "words", "vocabulary",
                "phoneme_inventory", "format_version") + _STRING_FIELDS
    missing = [name for name in required if name not in arrays]
    if missing:
        raise CorpusError(f"packed set {path} lacks array(s): {', '.join(missing)}")
    fields = {name: arrays[name] for name in required if name != "format_version"}
    fields["format_version"] = int(arrays["format_version"])
    for m in MODALITIES + _PROPERTY_FIELDS:
        fields[m] = arrays.get(m)
    packed = PackedSet(**fields)
    try:
        packed.validate()
    except CorpusError as exc:
        raise CorpusError(f"{path}: {exc}") from None
    return packed


# --------------------------------------------------------------------------- synthetic corpus

ACTIONS: tuple[str, ...] = ("push", "pull", "lift", "scoot")
# (object name as EMIL writes it, shape category, colour, heavy?)
SYNTHETIC_OBJECTS: tuple[tuple[str, str, str, bool], ...] = (
    ("blue ball", "ball", "blue", False), ("blue_plush ball", "ball", "blue", False),
    ("red_plush ball", "ball", "red", False), ("orange_plush ball", "ball", "orange", False),
    ("white cube", "cube", "white", False), ("big_yellow die", "die", "yellow", True),
    ("medium_yellow die", "die", "yellow", False), ("small_yellow die", "die", "yellow", False),
    ("yellow sponge", "sponge", "yellow", False), ("green sponge", "sponge", "green", False),
    ("blue tissues", "tissues", "blue", False), ("pink tissues", "tissues", "pink", False),
    ("yellow apple", "fruit", "yellow", True), ("light_green apple", "fruit", "green", False),
    ("heavy_green apple", "fruit", "green", True), ("realistic_green apple", "fruit", "green", True),
    ("red car", "car", "red", True), ("blue car", "car", "blue", True),
    ("yellow car", "car", "yellow", True), ("green car", "car", "green", True),
    ("light tomato", "fruit", "red", False), ("heavy tomato", "fruit", "red", True),
    ("small_red ball", "ball", "red", False), ("large_red ball", "ball", "red", True),
    ("small banana", "fruit", "yellow", False), ("plush banana", "fruit", "yellow", False),
    ("heavy banana", "fruit", "yellow", True), ("aubergine banana", "fruit", "purple", True),
    ("yellow duck", "animal", "yellow", False), ("purple duck", "animal", "purple", False),
    ("orange fish", "animal", "orange", False), ("yellow seal", "animal", "yellow", False),
)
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


def make_synthetic_corpus(corpus_dir: str | Path, n_samples: int, seed: int, max_len: int = 740,
                          min_len: int | None = None, teacher_variants: int = 2,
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
    original = _pack_rows(rows, max_len, max_phonemes, modalities)
    write_packed(packed_path(corpus_dir, teacher=False), original)
    if teacher_variants > 0:
        teacher_rows = []
        for row in rows:
            teacher_rows.append(row)
            synonyms = _TEACHER_SYNONYMS[row["action"]]
            for v in range(teacher_variants):
                noisy = tuple(_noisy(s, row["length"], rng) for s in row["streams"])
                words = [synonyms[v % len(synonyms)]] + row["words"][1:]
                teacher_rows.append(dict(row, streams=noisy, words=words))
        write_packed(packed_path(corpus_dir, teacher=True),
                     _pack_rows(teacher_rows, max_len, max_phonemes, modalities))
    return corpus_dir


def _noisy(stream: np.ndarray, length: int, rng: np.random.Generator) -> np.ndarray:
    out = stream.copy()
    out[:length] += rng.normal(0.0, 0.01, size=(length, stream.shape[1])).astype(np.float32)
    return out


def _pack_rows(rows: list[dict], steps: int, max_phonemes: int,
               modalities: tuple[str, ...]) -> PackedSet:
    n = len(rows)
    phonemes = np.full((n, max_phonemes), -1, dtype=np.int16)
    phoneme_lengths = np.zeros(n, dtype=np.int32)
    words = np.full((n, MAX_WORDS), "", dtype="<U16")
    for i, row in enumerate(rows):
        seq = phoneme_indices(row["words"])
        if len(seq) > max_phonemes:
            raise CorpusError(f"utterance {' '.join(row['words'])!r} has {len(seq)} phonemes; "
                              f"max_phonemes is {max_phonemes}")
        phonemes[i, :len(seq)] = seq
        phoneme_lengths[i] = len(seq)
        words[i, :len(row["words"])] = row["words"]
    streams = {m: np.stack([row["streams"][k] for row in rows])
               for k, m in enumerate(MODALITIES) if m in modalities}
    vocabulary = np.array(sorted({w for row in rows for w in row["words"]}))
    column = lambda key: np.array([row[key] for row in rows])  # noqa: E731
    return PackedSet(
        lengths=np.array([row["length"] for row in rows], dtype=np.int32),
        phonemes=phonemes, phoneme_lengths=phoneme_lengths, words=words,
        labels=np.array([" ".join(row["words"]) for row in rows]),
        sample_id=column("sample_id"), action=column("action"),
        object_name=column("object_name"), object_shape=column("object_shape"),
        object_color=column("object_color"), vocabulary=vocabulary,
        au=streams.get("au"), sm=streams.get("sm"), vi=streams.get("vi"),
        object_mass=column("object_mass").astype(np.float32),
        object_softness=column("object_softness").astype(np.float32),
    )
