"""The packed training set: round trip, validation errors, and the synthetic corpus."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from collect.corpus.synthetic import make_synthetic_corpus
from collect.language import PHONEME_INVENTORY
from collect.packed import CorpusError, load_packed, packed_path, write_packed


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 24, seed=5, max_len=40,
                                 teacher_variants=2)


def test_round_trip_keeps_every_array(corpus, tmp_path):
    packed = load_packed(corpus)
    path = write_packed(tmp_path / "packed" / "original.npz", packed)
    again = load_packed(tmp_path)
    assert path.is_file()
    for field in dataclasses.fields(packed):
        a, b = getattr(packed, field.name), getattr(again, field.name)
        if isinstance(a, np.ndarray):
            assert a.dtype.kind == b.dtype.kind and np.array_equal(a, b), field.name
        else:
            assert a == b, field.name
    assert again.modalities == ("au", "sm", "vi")
    assert tuple(again.phoneme_inventory) == PHONEME_INVENTORY
    assert again.au.dtype == np.float32 and again.lengths.dtype == np.int32
    assert again.phonemes.dtype == np.int16


def test_no_temp_file_left_behind(corpus):
    leftovers = [p.name for p in (corpus / "packed").iterdir() if p.name.startswith(".tmp-")]
    assert leftovers == []


def test_missing_corpus_and_missing_file(tmp_path):
    with pytest.raises(CorpusError, match="corpus directory not found"):
        load_packed(tmp_path / "nowhere")
    with pytest.raises(CorpusError, match="no original packed set"):
        load_packed(tmp_path)
    with pytest.raises(CorpusError, match="no teacher packed set"):
        load_packed(tmp_path, teacher=True)


def test_missing_modality_is_named(tmp_path):
    make_synthetic_corpus(tmp_path, 6, seed=1, max_len=20, teacher_variants=0, modalities=("au", "sm"))
    packed = load_packed(tmp_path)
    assert packed.modalities == ("au", "sm")
    with pytest.raises(CorpusError, match=r"no 'vi' stream \(it has: au, sm\)"):
        packed.require(("sm", "vi"))
    with pytest.raises(CorpusError, match="unknown modality 'xx'"):
        packed.stream("xx")


def test_inconsistent_shapes_are_refused(corpus, tmp_path):
    packed = load_packed(corpus)
    bad = dataclasses.replace(packed, sm=packed.sm[:, :, :15])
    with pytest.raises(CorpusError, match="stream 'sm' has shape"):
        write_packed(tmp_path / "x.npz", bad)
    bad = dataclasses.replace(packed, lengths=packed.lengths[:-1])
    with pytest.raises(CorpusError, match=r"has shape \(24, 40, 13\); expected \[23, T, 13\]"):
        write_packed(tmp_path / "x.npz", bad)
    padded = packed.au.copy()
    padded[0, packed.lengths[0]:] = 1.0
    if packed.lengths[0] < packed.max_steps:
        with pytest.raises(CorpusError, match="not zero after lengths"):
            write_packed(tmp_path / "x.npz", dataclasses.replace(packed, au=padded))
    phonemes = packed.phonemes.copy()
    phonemes[0, -1] = 3 if packed.phoneme_lengths[0] < phonemes.shape[1] else 99
    with pytest.raises(CorpusError, match="phoneme"):
        write_packed(tmp_path / "x.npz", dataclasses.replace(packed, phonemes=phonemes))
    assert not (tmp_path / "x.npz").exists()


def test_unreadable_file_gives_corpus_error(tmp_path):
    path = packed_path(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    with pytest.raises(CorpusError, match="cannot read packed set"):
        load_packed(tmp_path)


def test_synthetic_corpus_is_seeded(tmp_path):
    a = load_packed(make_synthetic_corpus(tmp_path / "a", 10, seed=3, max_len=30, teacher_variants=0))
    b = load_packed(make_synthetic_corpus(tmp_path / "b", 10, seed=3, max_len=30, teacher_variants=0))
    c = load_packed(make_synthetic_corpus(tmp_path / "c", 10, seed=4, max_len=30, teacher_variants=0))
    assert np.array_equal(a.vi, b.vi) and np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.vi, c.vi)


def test_teacher_variants_share_sample_ids_and_change_verbs(corpus):
    original, teacher = load_packed(corpus), load_packed(corpus, teacher=True)
    assert teacher.n_pairs == 3 * original.n_pairs
    assert set(teacher.sample_id) == set(original.sample_id)
    first = np.flatnonzero(teacher.sample_id == original.sample_id[0])
    verbs = {teacher.words[i, 0] for i in first}
    assert len(verbs) == 3 and original.words[0, 0] in verbs
    noise = teacher.sm[first[1]] - teacher.sm[first[0]]
    assert 0.001 < np.abs(noise[:teacher.lengths[first[0]]]).mean() < 0.05


def _nearest_mean_accuracy(features: np.ndarray, labels: np.ndarray) -> float:
    """Leave-one-out nearest class mean."""
    correct = 0
    for i in range(len(labels)):
        keep = np.arange(len(labels)) != i
        means = {c: features[keep & (labels == c)].mean(0) for c in set(labels[keep])}
        guess = min(means, key=lambda c: np.linalg.norm(features[i] - means[c]))
        correct += guess == labels[i]
    return correct / len(labels)


def test_synthetic_streams_carry_the_label(tmp_path):
    packed = load_packed(make_synthetic_corpus(tmp_path, 80, seed=2, max_len=60, teacher_variants=0))
    steps = np.arange(packed.max_steps)[None, :, None] < packed.lengths[:, None, None]
    mean = lambda x: (x * steps).sum(1) / packed.lengths[:, None]
    # the action is in the sensorimotor trajectories, the object's colour in the visual features
    assert _nearest_mean_accuracy(mean(packed.sm[:, :, :8]), packed.action) > 0.9
    assert _nearest_mean_accuracy(mean(packed.vi), packed.object_color) > 0.8
    # and a label always matches its words and phonemes
    assert all(packed.labels[i] == " ".join(w for w in packed.words[i] if w) for i in range(80))
    assert all(packed.phonemes[i, packed.phoneme_lengths[i] - 1] == PHONEME_INVENTORY.index(".")
               for i in range(80))
