"""Label ceilings and linear probes: what an accuracy means and what reaches the learner."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from collect.corpus.synthetic import make_synthetic_corpus
from collect.language import phoneme_indices
from collect.packed import load_packed
from model.ceilings import label_ceilings, majority_accuracy
from model.probe import probe_corpus


def test_majority_accuracy_on_hand_made_labels():
    # position 0: key a -> [1, 1, 2] (2 of 3), key b -> [3] (1); position 1: a -> [4, 5, -] (1 of 2)
    phonemes = np.array([[1, 4], [1, 5], [2, -1], [3, 6]])
    assert majority_accuracy(phonemes, ["a", "a", "a", "b"]) == pytest.approx((2 + 1 + 1 + 1) / 7)
    assert majority_accuracy(phonemes, [0, 1, 2, 3]) == 1.0


def test_ceilings_of_a_hand_made_label_set(tmp_path):
    labels = [("push", "red", "ball"), ("push", "red", "car"), ("pull", "blue", "ball"),
              ("pull", "red", "ball")]
    phonemes = _phoneme_rows(labels)
    base = _packed_with_labels(labels, phonemes, tmp_path)
    ceilings = label_ceilings(base)
    assert ceilings["verb + object"] == 1.0
    assert ceilings["nothing"] < ceilings["verb"] < ceilings["verb + colour"] <= 1.0
    # verb alone: the two pushes differ only in the noun; the pulls in the colour word
    expected = majority_accuracy(phonemes.astype(np.int64), ["push", "push", "pull", "pull"])
    assert ceilings["verb"] == pytest.approx(expected)


def test_ceilings_key_on_the_action_not_the_spoken_synonym(tmp_path):
    # teacher-style labels: the same push of the same ball said as "push" and as "shove"
    labels = [("push", "red", "ball"), ("shove", "red", "ball"), ("pull", "red", "ball"),
              ("pull", "red", "ball")]
    phonemes = _phoneme_rows(labels)
    packed = _packed_with_labels(labels, phonemes, tmp_path)
    packed = dataclasses.replace(packed, action=np.array(["push", "push", "pull", "pull"]))
    ceilings = label_ceilings(packed)
    # no input tells which synonym was said: knowing action and object is not enough
    assert ceilings["verb + object"] < 1.0
    expected = majority_accuracy(phonemes.astype(np.int64), ["push", "push", "pull", "pull"])
    assert ceilings["verb + object"] == pytest.approx(expected)


def _phoneme_rows(labels):
    """The labels' phoneme indices, one row each, -1 padded."""
    seqs = [phoneme_indices(list(w)) for w in labels]
    phonemes = np.full((len(seqs), max(len(s) for s in seqs)), -1, dtype=np.int16)
    for i, s in enumerate(seqs):
        phonemes[i, :len(s)] = s
    return phonemes


def _packed_with_labels(labels, phonemes, folder):
    packed = load_packed(make_synthetic_corpus(folder, len(labels), 0, max_len=8, teacher_variants=0))
    names = np.array([f"{c} {n}" for _, c, n in labels])
    words = np.array([list(w) + [""] for w in labels])
    return dataclasses.replace(packed, phonemes=phonemes, words=words, object_name=names,
                               object_color=np.array([c for _, c, _ in labels]),
                               action=np.array([v for v, _, _ in labels]))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return load_packed(make_synthetic_corpus(tmp_path_factory.mktemp("syn"), 240, 0, max_len=120))


def test_probe_decodes_what_the_streams_carry(synthetic):
    results = {(r.stream, r.prop): r for r in probe_corpus(synthetic)}
    # the synthetic corpus puts the action in every stream, colour and shape in vision
    for stream in ("au", "sm", "vi"):
        assert results[(stream, "action")].accuracy > 0.9
    assert results[("vi", "colour")].accuracy > results[("vi", "colour")].chance + 0.3
    assert results[("vi", "category")].accuracy > results[("vi", "category")].chance + 0.3
    assert results[("all", "object")].accuracy > 0.5 > 10 * results[("all", "object")].chance


def test_probe_is_at_chance_with_shuffled_labels(synthetic):
    rng = np.random.default_rng(1)
    order = rng.permutation(synthetic.n_pairs)
    shuffled = dataclasses.replace(synthetic, object_color=synthetic.object_color[order],
                                   object_shape=synthetic.object_shape[order])
    results = {(r.stream, r.prop): r for r in probe_corpus(shuffled, ("vi",))}
    for prop in ("colour", "category"):
        r = results[("vi", prop)]
        assert r.accuracy < r.chance + 0.12
