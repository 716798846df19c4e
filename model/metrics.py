"""Evaluation metrics over produced symbol sequences, and their summary over runs.

What counts (the decoder always produces as many steps as the longest target; positions
after a target's own length are not scored):

- ``symbol_accuracy`` (the *phoneme accuracy* of the phonetic representation, the numbers of
  the paper's Tables 1 and 2): correct argmax symbols at the real positions of every target,
  divided by the number of such positions, pooled over all test utterances (micro average);
- ``exact_match``: the share of utterances whose every real position is correct;
- ``word_accuracy``: phonetic: a target word is the run of phonemes between SIL separators
  (punctuation belongs to no word); it counts as correct when every one of its phonemes is
  produced at its position. Word representation: the share of real word positions whose
  nearest vocabulary vector is the target word (the symbol accuracy).
- per slot of the holo-phrase (action first, then the object's words): ``verb_accuracy``,
  the share of utterances whose first word is produced entirely correctly, and
  ``object_accuracy``, the share of the words after it (the object's colour, characteristic
  and noun) produced entirely correctly: a learner that grounds only the verbs scores high
  on the first and near chance on the second.
"""
from __future__ import annotations

import math

import numpy as np


def symbol_accuracy(predicted: np.ndarray, target: np.ndarray) -> float:
    """Pooled share of correct symbols over real (``target >= 0``) positions."""
    real = target >= 0
    return float((predicted[real] == target[real]).sum() / max(1, real.sum()))


def exact_match(predicted: np.ndarray, target: np.ndarray) -> float:
    """Share of rows whose every real position is correct."""
    real = target >= 0
    wrong = (predicted != target) & real
    return float((~wrong.any(axis=1)).mean()) if len(target) else float("nan")


def word_spans(target: np.ndarray, separator: int | None, ignored: tuple[int, ...]) -> list[list[tuple[int, int]]]:
    """Per row, the (start, stop) spans of its words; separator None = one symbol per word."""
    spans = []
    for row in target:
        n = int((row >= 0).sum())
        if separator is None:
            spans.append([(k, k + 1) for k in range(n) if row[k] not in ignored])
            continue
        row_spans, start = [], None
        for k in range(n + 1):
            boundary = k == n or row[k] == separator or row[k] in ignored
            if boundary and start is not None:
                row_spans.append((start, k))
                start = None
            elif not boundary and start is None:
                start = k
        spans.append(row_spans)
    return spans


def word_accuracy(predicted: np.ndarray, target: np.ndarray, separator: int | None,
                  ignored: tuple[int, ...] = ()) -> float:
    """Share of target words produced entirely correctly at their positions."""
    total = correct = 0
    for row, spans in enumerate(word_spans(target, separator, ignored)):
        for start, stop in spans:
            total += 1
            correct += bool(np.all(predicted[row, start:stop] == target[row, start:stop]))
    return correct / total if total else float("nan")


def slot_accuracies(predicted: np.ndarray, target: np.ndarray, separator: int | None,
                    ignored: tuple[int, ...] = ()) -> tuple[float, float]:
    """(verb accuracy, object-word accuracy): the first word of each utterance, and the
    words after it, each counted correct when produced entirely at its positions."""
    verbs = verb_hits = words = word_hits = 0
    for row, spans in enumerate(word_spans(target, separator, ignored)):
        for k, (start, stop) in enumerate(spans):
            hit = bool(np.all(predicted[row, start:stop] == target[row, start:stop]))
            if k == 0:
                verbs, verb_hits = verbs + 1, verb_hits + hit
            else:
                words, word_hits = words + 1, word_hits + hit
    return (verb_hits / verbs if verbs else float("nan"),
            word_hits / words if words else float("nan"))


def evaluate(predicted: np.ndarray, target: np.ndarray, separator: int | None,
             ignored: tuple[int, ...] = ()) -> dict[str, float]:
    """All metrics (as fractions in [0, 1])."""
    verb, obj = slot_accuracies(predicted, target, separator, ignored)
    return {"symbol_accuracy": symbol_accuracy(predicted, target),
            "exact_match": exact_match(predicted, target),
            "word_accuracy": word_accuracy(predicted, target, separator, ignored),
            "verb_accuracy": verb, "object_accuracy": obj}


def mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and standard error (sample std / sqrt(n)); SE is NaN for a single value."""
    data = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    if data.size == 0:
        return float("nan"), float("nan")
    if data.size == 1:
        return float(data[0]), float("nan")
    return float(data.mean()), float(data.std(ddof=1) / math.sqrt(data.size))
