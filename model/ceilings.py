"""What an accuracy means: the label ceilings of a corpus.

A decoder that knows only some facts about a sample (nothing, the verb, the verb and the
object's colour, the verb and the noun, the verb and the object) can do no better at each
output position than the phoneme most common there among the utterances that share those
facts. Its pooled phoneme accuracy over the corpus's own labels is that knowledge's
*ceiling*: a learner at or below the verb-only ceiling has grounded the verbs and none of
the objects. On the EMIL labels the ceilings are 29.3 % (nothing), 46.4 % (verb), 69.8 %
(verb + colour), 67.3 % (verb + noun) and 100 % (verb + object).

"The verb" is the action performed (what the senses can tell), not the word spoken: on the
original labels the two are one to one; on the teacher set, where the caregiver says one of
several synonyms for an action, "verb + object" stays below 100 %, because no input tells
which synonym was said.
"""
from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np

from collect.packed import PackedSet

CEILINGS: tuple[str, ...] = ("nothing", "verb", "verb + colour", "verb + noun", "verb + object")


def majority_accuracy(phonemes: np.ndarray, keys: list) -> float:
    """Pooled accuracy of predicting, at each position, the most common phoneme among the
    rows with the same key (``phonemes`` [N, S], -1 padded; ties go to the smaller index)."""
    groups: dict = defaultdict(list)
    for i, key in enumerate(keys):
        groups[key].append(i)
    correct = total = 0
    for rows in groups.values():
        block = phonemes[rows]
        for column in block.T:
            real = column[column >= 0]
            if real.size:
                counts = Counter(real.tolist())
                correct += max(counts.values())
                total += real.size
    return correct / total if total else float("nan")


def _noun(words: np.ndarray) -> str:
    filled = [str(w) for w in words if str(w)]
    return filled[-1] if filled else ""


def label_ceilings(packed: PackedSet, rows: np.ndarray | None = None) -> dict[str, float]:
    """The ceilings (fractions) of the packed set's own phoneme labels (of ``rows`` only, if given)."""
    rows = np.arange(packed.n_pairs) if rows is None else np.asarray(rows, dtype=np.int64)
    verbs = [str(a) for a in packed.action[rows]]
    colours = [str(c) for c in packed.object_color[rows]]
    nouns = [_noun(w) for w in packed.words[rows]]
    objects = [str(o) for o in packed.object_name[rows]]
    keys = {"nothing": [0] * len(verbs), "verb": verbs,
            "verb + colour": list(zip(verbs, colours)), "verb + noun": list(zip(verbs, nouns)),
            "verb + object": list(zip(verbs, objects))}
    phonemes = packed.phonemes[rows].astype(np.int64)
    return {name: majority_accuracy(phonemes, keys[name]) for name in CEILINGS}


def ceilings_line(ceilings: dict[str, float]) -> str:
    """One line: ``label ceilings (phoneme accuracy knowing only ...): nothing 29.3 %, ...``."""
    parts = ", ".join(f"{name} {100 * value:.1f} %" for name, value in ceilings.items())
    return f"label ceilings (phoneme accuracy knowing only ...): {parts}"
