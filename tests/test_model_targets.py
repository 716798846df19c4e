"""Output codings: the GloVe loader, word vectors, losses and decoding; the metrics."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from collect.language import PHONEME_INDEX
from model.errors import ModelError
from model.metrics import evaluate, exact_match, mean_se, slot_accuracies, symbol_accuracy, word_accuracy
from model.targets import GloveError, load_glove, phonetic_coding, word_coding


def write_glove(path, rows):
    path.write_text("".join(f"{w} {' '.join(str(v) for v in vec)}\n" for w, vec in rows))
    return path


def test_glove_loader_reads_the_requested_words(tmp_path):
    path = write_glove(tmp_path / "g.txt", [("push", [0.5, -1.0, 2.0]), ("ball", [1, 2, 3]),
                                             ("red", [0.0, 0.25, -4.0]), ("other", [9, 9, 9])])
    table = load_glove(path, ["push", "red"])
    assert set(table) == {"push", "red"}
    assert np.array_equal(table["red"], np.array([0.0, 0.25, -4.0], dtype=np.float32))
    assert set(load_glove(path)) == {"push", "ball", "red", "other"}


@pytest.mark.parametrize("text, message", [
    ("a 1 2 3\nb 1 2\n", r"line 2: 2 numbers, expected 3"),
    ("a 1 2 3\nb 1 x 3\n", r"line 2: not a number"),
    ("a\n", r"line 1: expected a word followed by numbers"),
    ("a 1 nan 3\n", r"line 1: non-finite"),
    ("", r"is empty"),
])
def test_malformed_glove_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(GloveError, match=message):
        load_glove(path, None if "empty" in message else ["a", "b"])


def test_missing_words_and_files(tmp_path):
    path = write_glove(tmp_path / "g.txt", [("push", [1.0, 2.0])])
    with pytest.raises(GloveError, match="has no vector for: ball"):
        load_glove(path, ["push", "ball"])
    with pytest.raises(GloveError, match="not found"):
        load_glove(tmp_path / "none.txt", ["push"])
    with pytest.raises(ModelError, match="needs --glove PATH"):
        word_coding(["push"], None)


def test_word_coding_scales_and_decodes_to_the_nearest_word(tmp_path):
    rows = [("push", [0.5, -1.0, 2.0]), ("ball", [1.0, 2.0, 3.0]), ("red", [0.0, 0.25, -4.0])]
    coding = word_coding(["ball", "push", "red"], write_glove(tmp_path / "g.txt", rows))
    assert coding.output_dim == 3 and coding.vectors.abs().max() == 1.0
    assert torch.allclose(coding.vectors[0], torch.tensor([0.25, 0.5, 0.75]))
    io = torch.atanh(coding.vectors[[2, 0, 1]].clamp(-0.999, 0.999) * 0.95)[None, None]
    assert coding.predict(io).tolist() == [[[2, 0, 1]]]
    target = torch.tensor([[[2, 0, -1]]])
    perfect = torch.atanh(coding.vectors[[2, 0, 0]].clamp(-0.999999, 0.999999))[None, None]
    assert coding.loss(perfect, target, torch.ones(1, 1), "mse").item() < 1e-6


def test_phonetic_losses_mask_padding_and_rows():
    coding = phonetic_coding()
    target = torch.tensor([[[3, 5, -1], [7, -1, -1]]])
    io = torch.zeros(1, 2, 3, 44)
    io[0, 0, 0, 3] = io[0, 0, 1, 5] = io[0, 1, 0, 7] = 30.0
    io[0, 0, 2] = torch.randn(44)  # padding: must not count
    assert coding.loss(io, target, torch.ones(1, 2), "ce").item() < 1e-6
    io[0, 1, 0, 7] = -30.0  # wrong, but in a row of weight 0
    assert coding.loss(io, target, torch.tensor([[1.0, 0.0]]), "ce").item() < 1e-6
    assert coding.loss(io, target, torch.ones(1, 2), "ce").item() > 1.0
    mse = coding.loss(torch.full((1, 2, 3, 44), 20.0), target, torch.ones(1, 2), "mse")
    assert torch.isclose(mse, torch.tensor([43.0 / 44.0]))
    assert coding.predict(io)[0, 0, :2].tolist() == [3, 5]


def test_metrics_count_real_positions_words_and_utterances():
    sil, dot = PHONEME_INDEX["SIL"], PHONEME_INDEX["."]
    target = np.array([[1, 2, sil, 3, 4, dot, -1], [5, sil, 6, dot, -1, -1, -1]])
    predicted = np.array([[1, 2, sil, 3, 9, dot, 0], [5, sil, 6, dot, 8, 8, 8]])
    assert symbol_accuracy(predicted, target) == pytest.approx(9 / 10)
    assert exact_match(predicted, target) == 0.5
    coding = phonetic_coding()
    # words: [1 2] [3 4] | [5] [6] -> the second word of row 0 is wrong
    assert word_accuracy(predicted, target, coding.separator, coding.ignored) == 0.75
    assert evaluate(target.clip(0), target, coding.separator, coding.ignored) == {
        "symbol_accuracy": 1.0, "exact_match": 1.0, "word_accuracy": 1.0,
        "verb_accuracy": 1.0, "object_accuracy": 1.0}
    # word representation: one symbol per word
    assert word_accuracy(np.array([[1, 2, 0]]), np.array([[1, 3, -1]]), None) == 0.5


def test_per_slot_metrics_separate_the_verb_from_the_object_words():
    sil, dot = PHONEME_INDEX["SIL"], PHONEME_INDEX["."]
    coding = phonetic_coding()
    # "verb adj noun ." x 3 rows: row 0 all right; row 1 verb wrong; row 2 noun wrong
    target = np.array([[1, 2, sil, 3, sil, 4, 5, dot]] * 3)
    predicted = target.copy()
    predicted[1, 1] = 9
    predicted[2, 6] = 9
    verb, obj = slot_accuracies(predicted, target, coding.separator, coding.ignored)
    assert verb == pytest.approx(2 / 3)
    assert obj == pytest.approx(5 / 6)
    # a learner that gets only the verbs right: verb 100 %, object words 0 %
    verbs_only = target.copy()
    verbs_only[:, 3:7] = 9
    assert slot_accuracies(verbs_only, target, coding.separator, coding.ignored) == (1.0, 0.0)
    # word representation: slot 0 is the verb
    assert slot_accuracies(np.array([[1, 2, 7]]), np.array([[1, 2, 3]]), None) == (1.0, 0.5)


def test_mean_and_standard_error():
    mean, se = mean_se([40.0, 42.0, 44.0, 46.0])
    assert mean == 43.0
    assert se == pytest.approx(np.std([40, 42, 44, 46], ddof=1) / 2)
    assert np.isnan(mean_se([5.0])[1])
