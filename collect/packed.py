"""The packed training set: the contract between the corpus tools (``collect``) and the trainer.

A packed set is one ``.npz`` file per data variant, ``<corpus>/packed/original.npz`` and
``<corpus>/packed/teacher.npz``, holding one row per (perception, description) pair:
zero-padded perception streams ``au`` [N, T, 13], ``sm`` [N, T, 16] and ``vi`` [N, T, 19]
with their common ``lengths``, the phoneme sequence (indices into the 44-symbol inventory,
``-1`` padded), the label words and the bookkeeping columns (``sample_id``, action, object
name, shape and colour). A corpus may lack a stream (for example ``vi`` when it was
collected without visual features); :attr:`PackedSet.modalities` says which are present.

`pack_rows` pads rows into a set: the one padding of both the recorded corpus's sets
(``collect.corpus.packing``) and the synthetic ones (``collect.corpus.synthetic``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from collect import atomic
from collect.language import MAX_WORDS, PHONEME_INVENTORY, phoneme_indices
from collect.layout import packed_path

FORMAT_VERSION = 1
STREAM_DIMS: dict[str, int] = {"au": 13, "sm": 16, "vi": 19}
MODALITIES: tuple[str, ...] = tuple(STREAM_DIMS)
_STRING_FIELDS = ("labels", "sample_id", "action", "object_name", "object_shape", "object_color")
# per-row strings only some corpora have: the scene variant of a corpus recorded with --scene-variant
_OPTIONAL_STRING_FIELDS = ("scene_variant",)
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
    scene_variant: np.ndarray | None = None  # [N] str, corpora recorded with --scene-variant only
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
        for name in _STRING_FIELDS + _PROPERTY_FIELDS + _OPTIONAL_STRING_FIELDS:
            value = getattr(self, name)
            if value is not None and value.shape != (n,):
                raise CorpusError(f"{name} has shape {tuple(value.shape)}; expected [{n}]")
        vocabulary = set(str(w) for w in self.vocabulary)
        unknown = sorted(set(str(w) for w in self.words.ravel() if w) - vocabulary)
        if unknown:
            raise CorpusError(f"words not in vocabulary: {', '.join(unknown[:5])}")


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
    for name in _OPTIONAL_STRING_FIELDS:
        if getattr(packed, name) is not None:
            arrays[name] = getattr(packed, name).astype(str)
    for m in packed.modalities:
        arrays[m] = getattr(packed, m).astype(np.float32)
    with atomic.atomic_file(path) as tmp, open(tmp, "wb") as handle:
        np.savez_compressed(handle, **arrays)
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
    for m in MODALITIES + _PROPERTY_FIELDS + _OPTIONAL_STRING_FIELDS:
        fields[m] = arrays.get(m)
    packed = PackedSet(**fields)
    try:
        packed.validate()
    except CorpusError as exc:
        raise CorpusError(f"{path}: {exc}") from None
    return packed


def pack_rows(rows: list[dict], vocabulary: Sequence[str] = (), steps: int | None = None,
              phoneme_width: int | None = None) -> PackedSet:
    """Pad rows into a PackedSet. A row: ``streams`` {modality: float [length, dim]} (unpadded),
    ``words``, ``length``, ``sample_id``, ``action``, ``object_name``, ``object_shape``,
    ``object_color``, ``object_mass``, ``object_softness``. Streams are zero-padded to
    ``steps`` (default: the longest row), phonemes -1-padded to ``phoneme_width`` (default:
    the longest); the vocabulary is ``vocabulary`` plus the words used, sorted."""
    n = len(rows)
    steps = max(r["length"] for r in rows) if steps is None else steps
    seqs = [phoneme_indices(r["words"]) for r in rows]
    width = max(len(s) for s in seqs) if phoneme_width is None else phoneme_width
    phon = np.full((n, width), -1, dtype=np.int16)
    words = np.full((n, MAX_WORDS), "", dtype="<U32")
    for i, (row, seq) in enumerate(zip(rows, seqs)):
        if len(seq) > width:
            raise CorpusError(f"utterance {' '.join(row['words'])!r} has {len(seq)} phonemes; "
                              f"at most {width} fit")
        phon[i, :len(seq)] = seq
        if len(row["words"]) > MAX_WORDS:
            raise ValueError(f"label {row['words']} has more than {MAX_WORDS} words")
        words[i, :len(row["words"])] = row["words"]
    streams = {}
    for m in rows[0]["streams"]:
        dim = rows[0]["streams"][m].shape[1]
        arr = np.zeros((n, steps, dim), dtype=np.float32)
        for i, row in enumerate(rows):
            arr[i, :row["length"]] = row["streams"][m]
        streams[m] = arr
    col = lambda key: np.array([r[key] for r in rows])
    used = {w for r in rows for w in r["words"]}
    vocab = sorted(set(vocabulary) | used)
    return PackedSet(
        lengths=np.array([r["length"] for r in rows], dtype=np.int32), phonemes=phon,
        phoneme_lengths=np.array([len(s) for s in seqs], dtype=np.int32), words=words,
        labels=np.array([" ".join(r["words"]) for r in rows]), sample_id=col("sample_id"),
        action=col("action"), object_name=col("object_name"), object_shape=col("object_shape"),
        object_color=col("object_color"), vocabulary=np.array(vocab),
        au=streams.get("au"), sm=streams.get("sm"), vi=streams.get("vi"),
        object_mass=col("object_mass").astype(np.float32),
        object_softness=col("object_softness").astype(np.float32),
        scene_variant=col("scene_variant") if any(r.get("scene_variant") for r in rows) else None)
