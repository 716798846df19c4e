"""What the decoder must produce: phonetic or word-embedding targets, the loss and decoding.

Both representations are sequences of *symbol indices* (``-1`` padded): the 44 phonemes of
``collect.language.PHONEME_INVENTORY`` or the corpus vocabulary. They differ in the output
coding:

- ``phonetic`` (default): one output unit per phoneme. Loss ``ce`` (default) is softmax
  cross-entropy with the decoder IO units' *internal states* z as logits (the tanh outputs
  are bounded to [-1, 1], which would cap the softmax at about 15 % for 44 symbols); loss
  ``mse`` is the mean squared error between the tanh outputs y = tanh(z) and the one-hot
  code. Decoding is the argmax.
- ``word``: one output unit per embedding dimension, targets the GloVe vectors of the words
  divided by the largest absolute component over the vocabulary (so they lie in [-1, 1],
  the range of tanh); loss ``mse`` on the tanh outputs; decoding is the nearest vocabulary
  vector (Euclidean).

Losses average over the real target positions only (padding after a target's length is
neither trained nor scored).

Word order (phonetic only): ``label`` says the words as the label has them; ``noun-first``
says the verb, then the object's words last to first ("lift die yellow big" for "lift big
yellow die"), so the noun is always the second word said and a colour most often the third
(a word-slot decoder then has one slot for nouns, one mostly for colours, whatever the
name's length). The loss compares the output with the target in that spoken order, and
:meth:`OutputCoding.predict` puts what was said back into the label's order, so every
metric and prediction is in the label's order as before.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from collect.language import PHONEME_INVENTORY
from collect.packed import PackedSet
from model.errors import ModelError


class GloveError(ModelError):
    """A GloVe-format file that cannot be used."""


def load_glove(path: str | Path, words: list[str] | None = None) -> dict[str, np.ndarray]:
    """Read a GloVe text file (one ``word v1 ... vd`` per line, space separated).

    Every line is checked for the same number of fields; only the vectors of ``words`` (all
    words when None) are parsed and kept. Raises :class:`GloveError` on a missing or
    malformed file, naming the file and line, or when a requested word has no vector.
    """
    path = Path(path)
    if not path.is_file():
        raise GloveError(f"GloVe file not found: {path}")
    wanted = None if words is None else {w.lower() for w in words}
    vectors: dict[str, np.ndarray] = {}
    dim = None
    try:
        with path.open(encoding="utf-8") as handle:
            for number, line in enumerate(handle, start=1):
                fields = line.rstrip("\n").rstrip(" ").split(" ")
                if fields == [""]:
                    continue
                if dim is None:
                    dim = len(fields) - 1
                    if dim < 1:
                        raise GloveError(f"malformed GloVe file {path} line {number}: expected a "
                                         "word followed by numbers")
                if len(fields) - 1 != dim:
                    raise GloveError(f"malformed GloVe file {path} line {number}: {len(fields) - 1} "
                                     f"numbers, expected {dim} like line 1")
                word = fields[0]
                if (wanted is None or word in wanted) and word not in vectors:
                    try:
                        vectors[word] = np.array(fields[1:], dtype=np.float32)
                    except ValueError:
                        raise GloveError(f"malformed GloVe file {path} line {number}: not a "
                                         "number among the vector components") from None
                    if not np.isfinite(vectors[word]).all():
                        raise GloveError(f"malformed GloVe file {path} line {number}: "
                                         "non-finite vector component")
    except UnicodeDecodeError:
        raise GloveError(f"malformed GloVe file {path}: not UTF-8 text") from None
    if dim is None:
        raise GloveError(f"GloVe file {path} is empty")
    if wanted is not None:
        missing = sorted(wanted - set(vectors))
        if missing:
            raise GloveError(f"GloVe file {path} has no vector for: {', '.join(missing[:8])}"
                             + (" ..." if len(missing) > 8 else ""))
    return vectors


@dataclass
class OutputCoding:
    """Symbols, their output code and the loss for one representation."""

    representation: str
    symbols: list[str]
    vectors: torch.Tensor | None = None  # [S, d] word codes (scaled), None for phonetic
    separator: int | None = None         # SIL index: word boundaries in phonetic sequences
    ignored: tuple[int, ...] = ()        # symbols that belong to no word (punctuation)
    word_order: str = "label"            # model.config.WORD_ORDERS: the order words are said in

    @property
    def output_dim(self) -> int:
        return len(self.symbols) if self.vectors is None else int(self.vectors.shape[1])

    def loss(self, io: torch.Tensor, target: torch.Tensor, row_weight: torch.Tensor,
             kind: str) -> torch.Tensor:
        """Per-member mean loss over real target positions of weighted rows: [E].

        ``io`` [E, B, S, D] decoder IO internal states, ``target`` [E, B, S] symbol indices
        (-1 padded), ``row_weight`` [E, B] (0 for padding rows of a short batch).
        """
        total, count = self.loss_terms(io, target, row_weight, kind)
        return total / count.clamp(min=1e-12)

    def loss_terms(self, io: torch.Tensor, target: torch.Tensor, row_weight: torch.Tensor,
                   kind: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-member summed loss and number of scored positions, each [E]."""
        target = self.spoken(target)
        mask = (target >= 0).to(io.dtype) * row_weight[:, :, None]
        safe = target.clamp(min=0)
        if kind == "ce":
            if self.vectors is not None:
                raise ModelError("cross-entropy needs the phonetic representation")
            per = F.cross_entropy(io.reshape(-1, io.shape[-1]), safe.reshape(-1),
                                  reduction="none").reshape(target.shape)
        elif kind == "mse":
            code = (F.one_hot(safe, io.shape[-1]).to(io.dtype) if self.vectors is None
                    else self.vectors.to(io)[safe])
            per = ((torch.tanh(io) - code) ** 2).mean(-1)
        else:
            raise ModelError(f"unknown loss {kind!r}; allowed: ce, mse")
        return (per * mask).sum((1, 2)), mask.sum((1, 2))

    def predict(self, io: torch.Tensor) -> torch.Tensor:
        """Symbol indices [..., S] from IO states [..., S, D]: argmax or nearest word vector, in
        the label's word order."""
        if self.vectors is None:
            return self.spoken(io.argmax(-1))
        y = torch.tanh(io)
        distances = torch.cdist(y.reshape(-1, y.shape[-1]), self.vectors.to(y))
        return distances.argmin(-1).reshape(io.shape[:-1])

    def spoken(self, sequences: torch.Tensor) -> torch.Tensor:
        """Symbol sequences [..., S] between the label's word order and the spoken one (the
        reordering is its own inverse): with ``noun-first`` the words after the first, up to
        the first punctuation or padding, in reverse; the rest of the row unchanged."""
        if self.word_order == "label":
            return sequences
        flat = sequences.reshape(-1, sequences.shape[-1]).cpu().numpy()
        out = np.array([reverse_object_words(row, self.separator, self.ignored) for row in flat])
        return torch.from_numpy(out.reshape(sequences.shape)).to(sequences.device)

    def to_dict(self) -> dict:
        return {"representation": self.representation, "symbols": list(self.symbols),
                "vectors": None if self.vectors is None else self.vectors.tolist(),
                "separator": self.separator, "ignored": list(self.ignored),
                "word_order": self.word_order}

    @classmethod
    def from_dict(cls, data: dict) -> OutputCoding:
        vectors = None if data["vectors"] is None else torch.tensor(data["vectors"])
        return cls(data["representation"], list(data["symbols"]), vectors, data["separator"],
                   tuple(data["ignored"]), data.get("word_order", "label"))


def reverse_object_words(row: np.ndarray, separator: int, ignored: tuple[int, ...]) -> np.ndarray:
    """``row`` with its words after the first in reverse order: the words are the runs
    between separators before the first ignored symbol or padding (< 0); the rest stays."""
    stops = np.flatnonzero((row < 0) | np.isin(row, ignored))
    end = int(stops[0]) if len(stops) else len(row)
    cuts = np.flatnonzero(row[:end] == separator).tolist()
    if len(cuts) < 2:  # fewer than three words: nothing to reorder
        return row.copy()
    bounds = [-1, *cuts, end]
    words = [row[bounds[k] + 1:bounds[k + 1]] for k in range(len(bounds) - 1)]
    parts = [words[0]]
    for word in reversed(words[1:]):
        parts += [np.array([separator], dtype=row.dtype), word]
    return np.concatenate([*parts, row[end:]])


def spoken_words(row: np.ndarray, separator: int, ignored: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The words of one symbol row: the symbols between separators, up to the first ignored
    symbol (the utterance's end) or padding."""
    words, current = [], []
    for symbol in (int(s) for s in row):
        if symbol < 0 or symbol in ignored:
            break
        if symbol == separator:
            words.append(tuple(current))
            current = []
        else:
            current.append(symbol)
    return words + [tuple(current)] if current else words


def phonetic_coding(word_order: str = "label") -> OutputCoding:
    inventory = list(PHONEME_INVENTORY)
    punctuation = tuple(i for i, p in enumerate(inventory) if not p[0].isalpha())
    return OutputCoding("phonetic", inventory, None, inventory.index("SIL"), punctuation, word_order)


def word_coding(vocabulary: list[str], glove_path: str | Path | None) -> OutputCoding:
    """Word code from a GloVe-format file (the vectors divided by their largest magnitude)."""
    if glove_path is None:
        raise ModelError("the word representation needs --glove PATH, a GloVe-format text file "
                         "(one word and its vector per line); GloVe itself is not shipped here")
    table = load_glove(glove_path, vocabulary)
    vectors = torch.tensor(np.stack([table[w.lower()] for w in vocabulary]))
    scale = vectors.abs().max().clamp(min=1e-12)
    return OutputCoding("word", list(vocabulary), vectors / scale)


def make_coding(representation: str, packed: PackedSet, glove_path: str | Path | None,
                word_order: str = "label") -> OutputCoding:
    if representation == "phonetic":
        return phonetic_coding(word_order)
    if representation == "word":
        return word_coding([str(w) for w in packed.vocabulary], glove_path)
    raise ModelError(f"unknown representation {representation!r}; allowed: phonetic, word")


def target_sequences(coding: OutputCoding, packed: PackedSet) -> np.ndarray:
    """Symbol index sequences [N, S] (-1 padded) of a packed set for ``coding``."""
    if coding.representation == "phonetic":
        return packed.phonemes.astype(np.int64)
    index = {w: i for i, w in enumerate(coding.symbols)}
    out = np.full(packed.words.shape, -1, dtype=np.int64)
    for (i, k), word in np.ndenumerate(packed.words):
        if word:
            out[i, k] = index[str(word)]
    return out
