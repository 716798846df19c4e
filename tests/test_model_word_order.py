"""`--word-order noun-first`: the decoder says the verb, then the object's words last to
first; the loss compares its output with the target in that order, and what it says is put
back into the label's order before anything is scored."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from model.config import ModelConfig
from model.errors import ModelError
from model.targets import OutputCoding, phonetic_coding, reverse_object_words

CODING = phonetic_coding()


def _row(text: str, length: int = 20) -> np.ndarray:
    """'L IH F T | B IH G | D AY .' as symbol indices ('|' the separator), -1 padded."""
    index = {p: i for i, p in enumerate(CODING.symbols)}
    symbols = [index["SIL" if p == "|" else p] for p in text.split()]
    return np.array(symbols + [-1] * (length - len(symbols)), dtype=np.int64)


def test_the_object_words_are_said_last_to_first():
    label = _row("L IH F T | B IH G | Y EH L OW | D AY .")
    said = reverse_object_words(label, CODING.separator, CODING.ignored)
    assert np.array_equal(said, _row("L IH F T | D AY | Y EH L OW | B IH G ."))
    assert np.array_equal(reverse_object_words(said, CODING.separator, CODING.ignored), label)


def test_a_two_word_label_and_what_follows_the_full_stop_stay():
    two = _row("P UH SH | K AA R .")
    assert np.array_equal(reverse_object_words(two, CODING.separator, CODING.ignored), two)
    tail = _row("P UH SH | R EH D | K AA R . K | AA")  # a free decoder's symbols after the end
    assert np.array_equal(reverse_object_words(tail, CODING.separator, CODING.ignored),
                          _row("P UH SH | K AA R | R EH D . K | AA"))


def _saying(rows: np.ndarray) -> torch.Tensor:
    """IO states [1, B, S, D] whose argmax says ``rows`` (padding: symbol 0)."""
    io = torch.full((1, *rows.shape, len(CODING.symbols)), -20.0)
    io[0, ..., :].scatter_(-1, torch.from_numpy(np.clip(rows, 0, None))[..., None], 20.0)
    return io


def test_the_loss_wants_the_spoken_order_and_the_prediction_is_in_the_labels():
    label = np.stack([_row("L IH F T | S M AO L | R EH D | B AO L ."), _row("P UH SH | K AA R .")])
    spoken = np.stack([reverse_object_words(r, CODING.separator, CODING.ignored) for r in label])
    noun_first = phonetic_coding("noun-first")
    target, weight = torch.from_numpy(label)[None], torch.ones(1, 2)
    says_spoken, says_label = _saying(spoken), _saying(label)
    assert noun_first.loss(says_spoken, target, weight, "ce") < 1e-6
    assert noun_first.loss(says_label, target, weight, "ce") > 1.0
    assert CODING.loss(says_label, target, weight, "ce") < 1e-6
    real = label >= 0
    assert np.array_equal(noun_first.predict(says_spoken)[0].numpy()[real], label[real])


def test_the_order_is_stored_with_the_coding():
    coding = phonetic_coding("noun-first")
    assert OutputCoding.from_dict(coding.to_dict()).word_order == "noun-first"
    old = coding.to_dict()
    del old["word_order"]  # a run written before the option
    assert OutputCoding.from_dict(old).word_order == "label"


def test_noun_first_needs_the_phonetic_representation():
    with pytest.raises(ModelError, match="phonetic"):
        ModelConfig(representation="word", loss="mse", word_order="noun-first")
    with pytest.raises(ModelError, match="allowed: label, noun-first"):
        ModelConfig(word_order="backwards")


def test_a_slotted_decoder_in_training_hears_the_spoken_order(tmp_path):
    from collect.corpus.synthetic import make_synthetic_corpus
    from collect.packed import load_packed
    from model.data import TensorCorpus
    from model.grounding import GroundingModel
    from model.targets import target_sequences
    from model.training import EnsembleTrainer

    packed = load_packed(make_synthetic_corpus(tmp_path / "corpus", 8, seed=3, max_len=16))
    coding = phonetic_coding("noun-first")
    targets = target_sequences(coding, packed)
    config = ModelConfig(decoder_context="word-slot", output_steps=targets.shape[1], impl="reference")
    model = GroundingModel(config, [2])
    with torch.no_grad():
        model.slot_W.normal_(0.0, 1.0, generator=torch.Generator().manual_seed(0))
    trainer = EnsembleTrainer(model, coding, TensorCorpus(packed, config.modalities, targets), "ce")
    batch = trainer.corpus.batch(np.arange(8)[None], np.ones((1, 8)))
    spoken = coding.spoken(batch.targets)
    assert not torch.equal(spoken, batch.targets)  # some labels have words of other lengths to swap
    with torch.no_grad():
        heard = trainer.forward([0], batch, training=True).io
        want = model(batch.streams, batch.lengths, targets.shape[1], teacher=spoken).io
        label = model(batch.streams, batch.lengths, targets.shape[1], teacher=batch.targets).io
    assert torch.equal(heard, want)
    assert not torch.equal(heard, label)
