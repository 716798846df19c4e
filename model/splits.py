"""Sub-sampling into train / validation / test under a hold-out protocol.

Three protocols (``HOLDOUTS``), each drawing ``round(0.75 G)`` groups for training and
``round(0.125 G)`` for validation, the rest for test (each part at least one group):

- ``sample`` (the paper's): a group is a recorded sample (``sample_id``: a scene and its
  teacher variants), drawn at random. EMIL records each (action, object) pair twice, so most
  test samples have their twin in training: this measures recall of seen scenes as much as
  grounding. :func:`make_split` is this protocol; its rows never change.
- ``pair`` (combinatorial, as VIMA-Bench's and Language-Table's split by combination): a
  group is an (action, object) pair; every held-out pair's action and object occur in
  training in other pairs.
- ``object`` (novel object, compositional naming): a group is an object, with all its
  actions; every word of a held-out object's name occurs in the training labels of other
  objects ("red car" after "red ball" and "blue car").

A fourth, ``variant:V`` (CALVIN's ABC->D), needs a corpus recorded with ``collect run
--scene-variant``: the test part is every row of scene variant V, training and validation
are the other variants' samples drawn at random (validation 1/7 of them, as 12.5 % of the
whole is of the 87.5 % outside test); ``unknown`` lists test label words never in training.

For ``pair`` and ``object`` the held-out parts (validation and test alike: validation
chooses the weights, so it asks the same question as test) are drawn again, with the same
seed's generator, until every held-out group's parts are known from training; where no draw
within ``MAX_ATTEMPTS`` manages that, the best one is kept and :attr:`Split.unknown` lists
what cannot be known. :attr:`Split.seen_label_fraction` is the share of test rows whose
label occurs verbatim among the training rows' labels.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from model.errors import ModelError

HOLDOUTS: tuple[str, ...] = ("sample", "pair", "object")
VARIANT_HOLDOUT = "variant:"  # + a scene variant's name: that variant is the test part
MAX_ATTEMPTS = 1000  # draws of the held-out groups before the best one is kept
_PARTS = ("val", "test")


@dataclass(frozen=True)
class Split:
    """Row indices of the three parts, the seed that drew them and what was held out."""

    seed: int
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    holdout: str = "sample"
    held_out: dict[str, list[str]] = field(default_factory=dict)  # part -> group names
    unknown: dict[str, list[str]] = field(default_factory=dict)  # part -> unseen actions/objects/words
    attempts: int = 1
    seen_label_fraction: float = float("nan")

    def to_dict(self) -> dict:
        data = {"seed": self.seed, "train": self.train.tolist(), "val": self.val.tolist(),
                "test": self.test.tolist(), "holdout": self.holdout,
                "seen_label_fraction": self.seen_label_fraction}
        if self.holdout != "sample":
            data.update(held_out=self.held_out, unknown=self.unknown, attempts=self.attempts)
        return data

    def describe(self) -> str:
        """One line: what this split holds out and whether all of it can be known."""
        text = f"split seed {self.seed} ({self.holdout}): test labels seen in training " \
               f"{100 * self.seen_label_fraction:.1f} %"
        if self.holdout == "sample":
            return text
        text += f"; test {', '.join(self.held_out.get('test', []))}"
        missing = sorted({w for part in _PARTS for w in self.unknown.get(part, [])})
        return text + (f"; not seen in training: {', '.join(missing)}" if missing
                       else "; every held-out part seen in training")


@dataclass(frozen=True)
class SplitKeys:
    """What the protocols group and check by, one entry per row of a packed set."""

    sample_id: np.ndarray
    action: np.ndarray
    object_name: np.ndarray
    object_words: tuple[tuple[str, ...], ...]  # the label's words after the verb
    labels: np.ndarray
    scene_variant: np.ndarray | None = None  # corpora recorded with --scene-variant

    @classmethod
    def of(cls, packed) -> SplitKeys:
        """The keys of a :class:`collect.packed.PackedSet`."""
        words = tuple(tuple(str(w) for w in row[1:] if str(w)) for row in packed.words)
        variant = getattr(packed, "scene_variant", None)
        return cls(np.asarray(packed.sample_id).astype(str), np.asarray(packed.action).astype(str),
                   np.asarray(packed.object_name).astype(str), words,
                   np.asarray(packed.labels).astype(str), None if variant is None else np.asarray(variant).astype(str))


def check_holdout(holdout: str) -> None:
    """A ModelError unless ``holdout`` is one of HOLDOUTS or ``variant:<name>``."""
    if holdout in HOLDOUTS or (holdout.startswith(VARIANT_HOLDOUT) and len(holdout) > len(VARIANT_HOLDOUT)):
        return
    raise ModelError(f"unknown hold-out protocol {holdout!r}; allowed: {', '.join(HOLDOUTS)}, "
                     f"or {VARIANT_HOLDOUT}V (a scene variant as the test part)")


def _variant_split(keys: SplitKeys, holdout: str, seed: int, fractions: tuple[float, float, float]) -> Split:
    variant = holdout[len(VARIANT_HOLDOUT):]
    if keys.scene_variant is None:
        raise ModelError(f"--holdout {holdout}: the corpus has no scene variants (record it with "
                         "`collect run --scene-variant A,B,C,D`)")
    present = sorted(set(keys.scene_variant.tolist()))
    if variant not in present or len(present) < 2:
        raise ModelError(f"--holdout {holdout}: the corpus's scene variants are {', '.join(present)}; "
                         "name one of them, with at least one other to train on")
    test_rows = keys.scene_variant == variant
    rest = np.flatnonzero(~test_rows)
    groups, inverse = np.unique(keys.sample_id[rest], return_inverse=True)
    n = len(groups)
    n_val = max(1, int(round(fractions[1] / (1.0 - fractions[2]) * n)))
    if n - n_val < 1:
        raise ModelError(f"--holdout {holdout}: too few samples outside variant {variant} to train on")
    order = np.random.default_rng(seed).permutation(n)
    val_groups = np.zeros(n, dtype=bool)
    val_groups[order[:n_val]] = True
    val = rest[val_groups[inverse]]
    train = rest[~val_groups[inverse]]
    test = np.flatnonzero(test_rows)
    known = {w for i in train for w in keys.object_words[i]} | set(keys.action[train].tolist())
    unseen = sorted({w for i in test for w in (keys.action[i], *keys.object_words[i])} - known)
    return Split(int(seed), train, val, test, holdout,
                 {"val": [f"{len(val)} samples of {', '.join(v for v in present if v != variant)}"],
                  "test": [f"variant {variant}"]},
                 {"val": [], "test": unseen}, 1, seen_label_fraction(keys.labels, train, test))


def _counts(n: int, fractions: tuple[float, float, float]) -> tuple[int, int]:
    """(train, validation) group counts for ``n`` groups; test gets the rest (>= 1)."""
    if n < 3:
        raise ModelError(f"need at least 3 distinct samples to split, the corpus has {n}")
    n_train = max(1, int(round(fractions[0] * n)))
    n_val = max(1, int(round(fractions[1] * n)))
    return min(n_train, n - n_val - 1), n_val


def make_split(sample_ids: np.ndarray, seed: int,
               fractions: tuple[float, float, float] = (0.75, 0.125, 0.125)) -> Split:
    """Draw one split of the rows of a packed set with ``seed`` (the ``sample`` protocol)."""
    groups, inverse = np.unique(np.asarray(sample_ids).astype(str), return_inverse=True)
    n = len(groups)
    n_train, n_val = _counts(n, fractions)
    order = np.random.default_rng(seed).permutation(n)
    part = np.empty(n, dtype=np.int8)
    part[order[:n_train]] = 0
    part[order[n_train:n_train + n_val]] = 1
    part[order[n_train + n_val:]] = 2
    rows = part[inverse]
    return Split(seed=int(seed), train=np.flatnonzero(rows == 0), val=np.flatnonzero(rows == 1),
                 test=np.flatnonzero(rows == 2))


def seen_label_fraction(labels: np.ndarray, train: np.ndarray, test: np.ndarray) -> float:
    """Share of ``test`` rows whose label occurs verbatim among the ``train`` rows' labels."""
    if len(test) == 0:
        return float("nan")
    seen = set(np.asarray(labels)[train].tolist())
    return float(np.mean([label in seen for label in np.asarray(labels)[test].tolist()]))


def _groups(keys: SplitKeys, holdout: str) -> tuple[list[str], np.ndarray, list[frozenset[str]]]:
    """Group names, each row's group index, and what each group needs known from training."""
    if holdout == "pair":
        names = [f"{a} {o}" for a, o in zip(keys.action, keys.object_name)]
        needs_of = {f"{a} {o}": frozenset({f"action {a}", f"object {o}"})
                    for a, o in zip(keys.action, keys.object_name)}
    else:
        names = keys.object_name.tolist()
        needs_of: dict[str, set[str]] = {}
        for name, words in zip(names, keys.object_words):
            needs_of.setdefault(name, set()).update(f"word {w}" for w in words)
    groups, inverse = np.unique(np.asarray(names), return_inverse=True)
    return groups.tolist(), inverse, [frozenset(needs_of[g]) for g in groups.tolist()]


def _unknown(needs: list[frozenset[str]], parts: np.ndarray) -> dict[str, list[str]]:
    """Per held-out part, what its groups need that no training group provides."""
    known = set().union(*(needs[g] for g in np.flatnonzero(parts == 0)))
    return {name: sorted(set().union(*(needs[g] for g in np.flatnonzero(parts == k))) - known)
            for k, name in enumerate(_PARTS, start=1)}


def make_holdout_split(keys: SplitKeys, holdout: str, seed: int,
                       fractions: tuple[float, float, float] = (0.75, 0.125, 0.125),
                       max_attempts: int = MAX_ATTEMPTS) -> Split:
    """Draw one split of the rows under ``holdout`` (one of :data:`HOLDOUTS`) with ``seed``."""
    check_holdout(holdout)
    if holdout.startswith(VARIANT_HOLDOUT):
        return _variant_split(keys, holdout, seed, fractions)
    if holdout == "sample":
        split = make_split(keys.sample_id, seed, fractions)
        return Split(split.seed, split.train, split.val, split.test,
                     seen_label_fraction=seen_label_fraction(keys.labels, split.train, split.test))
    groups, inverse, needs = _groups(keys, holdout)
    n = len(groups)
    n_train, n_val = _counts(n, fractions)
    n_held = n - n_train
    # a group can be held out only if every part it needs occurs in some other group
    eligible = np.array([bool(needs[g] <= set().union(*(needs[h] for h in range(n) if h != g)))
                         for g in range(n)])
    rng = np.random.default_rng(seed)
    best, best_missing, attempts = None, None, 0
    for attempts in range(1, max_attempts + 1):
        order = rng.permutation(n)
        order = np.concatenate([order[eligible[order]], order[~eligible[order]]])
        parts = np.zeros(n, dtype=np.int8)
        parts[order[:n_val]] = 1
        parts[order[n_val:n_held]] = 2
        missing = sum(len(v) for v in _unknown(needs, parts).values())
        if best is None or missing < best_missing:
            best, best_missing = parts, missing
        if missing == 0:
            break
    rows = best[inverse]
    train = np.flatnonzero(rows == 0)
    test = np.flatnonzero(rows == 2)
    held = {name: [groups[g] for g in np.flatnonzero(best == k)] for k, name in enumerate(_PARTS, 1)}
    return Split(int(seed), train, np.flatnonzero(rows == 1), test, holdout, held,
                 _unknown(needs, best), attempts, seen_label_fraction(keys.labels, train, test))
