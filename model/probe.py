"""What reaches the learner: linear probes of the packed streams.

Each stream (and all of them together) is pooled over each sequence's real steps (the mean
and the standard deviation of every dimension) and a linear classifier (standardised
features, multinomial logistic regression) is trained to decode a property of the sample:
the action, the object, its colour, its category, heavy/light and soft/hard. The splits
are grouped so that a probe cannot pass by recognising the episode: the action is judged on
held-out objects (5 folds of objects), every object property on held-out actions (train on
three actions, test on the fourth). Beside each accuracy stands the chance level of the same
folds: always answering the training folds' most common class.

``heavy`` means a mass of at least ``HEAVY_KG``, ``soft`` a catalog softness of at least
``SOFT_MIN`` (plush toys, sponges, tissues, the seal).
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np

from collect.packed import PackedSet

HEAVY_KG = 0.06
SOFT_MIN = 0.5
PROPERTIES: tuple[str, ...] = ("action", "object", "colour", "category", "heavy/light", "soft/hard")
ACTION_FOLDS = 5


@dataclass(frozen=True)
class ProbeResult:
    """One probe: a stream (or 'all') decoding a property, pooled test accuracy and chance."""

    stream: str
    prop: str
    accuracy: float
    chance: float
    classes: int


def pooled(packed: PackedSet, modality: str) -> np.ndarray:
    """Mean and standard deviation over each row's real steps: [N, 2 d]."""
    x = packed.stream(modality).astype(np.float64)
    lengths = packed.lengths
    out = np.empty((len(lengths), 2 * x.shape[-1]))
    for i, n in enumerate(lengths):
        real = x[i, :int(n)]
        out[i] = np.concatenate([real.mean(0), real.std(0)])
    return out


def property_labels(packed: PackedSet) -> dict[str, np.ndarray]:
    """The properties the corpus annotates (heavy/light and soft/hard need object_mass and
    object_softness; rows without a colour word read 'none')."""
    labels = {"action": packed.action.astype(str), "object": packed.object_name.astype(str),
              "colour": np.where(packed.object_color.astype(str) == "", "none",
                                 packed.object_color.astype(str)),
              "category": packed.object_shape.astype(str)}
    if packed.object_mass is not None and np.isfinite(packed.object_mass).all():
        labels["heavy/light"] = np.where(packed.object_mass >= HEAVY_KG, "heavy", "light")
    if packed.object_softness is not None and np.isfinite(packed.object_softness).all():
        labels["soft/hard"] = np.where(packed.object_softness >= SOFT_MIN, "soft", "hard")
    return labels


def grouped_folds(actions: np.ndarray, object_names: np.ndarray,
                  prop: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) row indices: held-out objects for the action, held-out actions else."""
    if prop == "action":
        names = np.asarray(object_names).astype(str)
        objects = np.unique(names)
        order = np.random.default_rng(0).permutation(len(objects))
        k = min(ACTION_FOLDS, len(objects))
        fold_of = {objects[j]: n % k for n, j in enumerate(order)}
        groups = np.array([fold_of[o] for o in names])
    else:
        groups = np.asarray(actions).astype(str)
    return [(np.flatnonzero(groups != g), np.flatnonzero(groups == g)) for g in np.unique(groups)]


def probe_features(features: np.ndarray, labels: np.ndarray,
                   folds: list[tuple[np.ndarray, np.ndarray]], seed: int = 0) -> tuple[float, float]:
    """Pooled test accuracy of a linear classifier over ``folds``, and its chance level."""
    # scikit-learn on demand: only `model probe` needs it, and it takes a second or more to import
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    correct = chance = total = 0
    for train, test in folds:
        if len(test) == 0 or len(train) == 0:
            continue
        values, counts = np.unique(labels[train], return_counts=True)
        chance += int((labels[test] == values[np.argmax(counts)]).sum())
        total += len(test)
        if len(values) == 1:
            correct += int((labels[test] == values[0]).sum())
            continue
        clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000, random_state=seed))
        clf.fit(features[train], labels[train])
        correct += int((clf.predict(features[test]) == labels[test]).sum())
    return (correct / total, chance / total) if total else (float("nan"), float("nan"))


def probe_corpus(packed: PackedSet, streams: tuple[str, ...] | None = None) -> list[ProbeResult]:
    """Every stream present (and 'all' of them concatenated) against every property."""
    mods = tuple(streams or packed.modalities)
    features = {m: pooled(packed, m) for m in mods}
    if len(mods) > 1:
        features["all"] = np.concatenate([features[m] for m in mods], axis=1)
    labels = property_labels(packed)
    out = []
    for prop, y in labels.items():
        folds = grouped_folds(packed.action, packed.object_name, prop)
        for name, x in features.items():
            accuracy, chance = probe_features(x, y, folds)
            out.append(ProbeResult(name, prop, accuracy, chance, len(np.unique(y))))
    return out


def probe_markdown(results: list[ProbeResult], title: str = "") -> str:
    """Rows: properties; columns: streams; cells: accuracy % (chance %)."""
    streams = list(dict.fromkeys(r.stream for r in results))
    props = list(dict.fromkeys(r.prop for r in results))
    cell = {(r.prop, r.stream): r for r in results}
    lines = [title, ""] if title else []
    lines += ["| property (judged on) | classes | " + " | ".join(streams) + " | chance |",
              "|---|---|" + "---|" * (len(streams) + 1)]
    for p in props:
        first = cell[(p, streams[0])]
        scheme = "held-out objects" if p == "action" else "held-out actions"
        values = [f"{100 * cell[(p, s)].accuracy:.1f}" for s in streams]
        lines.append(f"| {p} ({scheme}) | {first.classes} | " + " | ".join(values)
                     + f" | {100 * first.chance:.1f} |")
    return "\n".join(lines) + "\n"


def probe_csv(results: list[ProbeResult]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["stream", "property", "accuracy", "chance", "classes"])
    for r in results:
        writer.writerow([r.stream, r.prop, f"{r.accuracy:.6f}", f"{r.chance:.6f}", r.classes])
    return out.getvalue()
