"""The decoder variants beyond the paper's: `--decoder-context every-step` (the cell assembly
heard at every step as well as in the initial state; it starts as the paper's model) and
`--decoder-feedback previous` (the symbol of the step before heard on the IO units)."""
from __future__ import annotations

import pytest
import torch

from model.config import ModelConfig
from model.grounding import GroundingModel

pytestmark = pytest.mark.usefixtures("one_thread")


def _streams(config: ModelConfig, E: int, B: int = 3, T: int = 9):
    g = torch.Generator().manual_seed(4)
    streams = {m: torch.randn(E, B, T, config.encoder_sizes(m)[0], generator=g) for m in config.modalities}
    lengths = torch.tensor([[T, T - 2, 4]] * E)
    return streams, lengths


@pytest.mark.parametrize("start", ["lead", "reference", "zero-lead"])
def test_it_starts_as_the_papers_decoder(start):
    paper = GroundingModel(ModelConfig(decoder_start=start, decoder_context="initial", impl="reference"), [3, 4])
    hearing = GroundingModel(ModelConfig(decoder_start=start, decoder_context="every-step", impl="reference"), [3, 4])
    state = hearing.state_dict()
    assert torch.count_nonzero(state.pop("context_W")) == 0
    assert all(torch.equal(v, state[k]) for k, v in paper.state_dict().items())  # same initialisation
    streams, lengths = _streams(paper.config, 2)
    with torch.no_grad():
        a, b = paper(streams, lengths, 6).io, hearing(streams, lengths, 6).io
    assert torch.allclose(a, b, atol=1e-5)


def test_the_context_reaches_every_step_once_learnt():
    model = GroundingModel(ModelConfig(decoder_context="every-step", impl="reference"), [3])
    streams, lengths = _streams(model.config, 1)
    out = model(streams, lengths, 6)
    out.io.sum().backward()
    assert torch.count_nonzero(model.context_W.grad) > 0  # training moves it
    with torch.no_grad():
        before = model.decode(out.csc_out.detach(), 6)
        model.context_W.normal_(0.0, 0.5)
        after = model.decode(out.csc_out.detach(), 6)
        other = model.decode(out.csc_out.detach() + 1.0, 6)
    assert not torch.allclose(before[:, :, -1], after[:, :, -1])  # the last output hears it too
    assert not torch.allclose(after, other)


def test_a_config_without_the_key_is_the_papers_decoder():
    data = ModelConfig().to_dict()
    del data["decoder_context"]
    assert ModelConfig.from_dict(data).decoder_context == "initial"
    assert "context_W" not in GroundingModel(ModelConfig.from_dict(data), [1]).state_dict()


def _feedback_model(start="zero-lead"):
    model = GroundingModel(ModelConfig(decoder_context="every-step", decoder_feedback="previous",
                                       decoder_start=start, impl="reference"), [5])
    with torch.no_grad():
        model.context_W.normal_(0.0, 0.3, generator=torch.Generator().manual_seed(1))
    return model


@pytest.mark.parametrize("start", ["lead", "zero-lead"])
def test_speaking_is_hearing_its_own_words(start):
    model = _feedback_model(start)
    streams, lengths = _streams(model.config, 1)
    with torch.no_grad():
        free = model(streams, lengths, 7).io
        own = free.argmax(-1)  # what it said, fed back as if it were the target
        forced = model(streams, lengths, 7, teacher=own).io
    assert torch.allclose(free, forced, atol=1e-6)


def test_each_output_hears_only_the_symbols_before_it():
    model = _feedback_model()
    streams, lengths = _streams(model.config, 1)
    teacher = torch.randint(0, 44, (1, 3, 7), generator=torch.Generator().manual_seed(2))
    changed = teacher.clone()
    changed[:, :, 3] = (changed[:, :, 3] + 1) % 44
    with torch.no_grad():
        a = model(streams, lengths, 7, teacher=teacher).io
        b = model(streams, lengths, 7, teacher=changed).io
    assert torch.equal(a[:, :, :4], b[:, :, :4])  # outputs 0-3 come before symbol 3 is heard
    assert not torch.allclose(a[:, :, 4], b[:, :, 4])


def test_feedback_needs_the_phonetic_representation():
    from model.errors import ModelError

    with pytest.raises(ModelError, match="phonetic"):
        ModelConfig(representation="word", loss="mse", decoder_feedback="previous")


# --------------------------------------------------------------------- word by word (word-slot)
SIL = 39  # the phonetic inventory's word separator


def _slot_model():
    model = GroundingModel(ModelConfig(decoder_context="word-slot", impl="reference"), [6])
    with torch.no_grad():
        model.slot_W.normal_(0.0, 0.3, generator=torch.Generator().manual_seed(3))
    return model


def _words_teacher(*words: list[int]) -> torch.Tensor:
    """One row per call: symbols of the words, separated by SIL, closed by '.'."""
    symbols = [s for w in words for s in (*w, SIL)][:-1] + [40]
    return torch.tensor(symbols)[None, None, :].expand(1, 3, -1).clone()


def test_a_word_depends_on_its_slot_not_on_the_words_before_it():
    model = _slot_model()
    streams, lengths = _streams(model.config, 1)
    first = _words_teacher([1, 2, 3], [4, 5], [6, 7, 8])
    other = _words_teacher([9, 10, 11], [12, 13], [6, 7, 8])  # other verb and second word, same lengths
    with torch.no_grad():
        a = model(streams, lengths, first.shape[-1], teacher=first).io
        b = model(streams, lengths, first.shape[-1], teacher=other).io
    third = slice(7, first.shape[-1])  # outputs of the third word on (after the second SIL)
    assert torch.allclose(a[:, :, third], b[:, :, third], atol=1e-6)
    assert torch.equal(a[:, :, :4], b[:, :, :4])  # the first word hears no symbol before its SIL
    shifted = _words_teacher([1, 2], [4, 5, 5], [6, 7, 8])  # the same words at other steps
    with torch.no_grad():
        c = model(streams, lengths, first.shape[-1], teacher=shifted).io
    assert torch.allclose(a[:, :, 7:10], c[:, :, 7:10], atol=1e-6)  # word 3 starts at step 7 in both
    assert not torch.allclose(a[:, :, 4:7], c[:, :, 4:7])  # word 2 starts a step later in c


def test_each_slot_has_its_own_projection_of_the_cell_assembly():
    model = _slot_model()
    streams, lengths = _streams(model.config, 1)
    teacher = _words_teacher([1, 2, 3], [4, 5], [6, 7, 8])
    with torch.no_grad():
        a = model(streams, lengths, teacher.shape[-1], teacher=teacher).io
        model.slot_W[:, 2] += 0.5  # the third word's projection only
        b = model(streams, lengths, teacher.shape[-1], teacher=teacher).io
    assert torch.equal(a[:, :, :7], b[:, :, :7])  # the first two words do not hear slot 2
    assert not torch.allclose(a[:, :, 7:], b[:, :, 7:])


def test_a_slot_decoder_speaking_hears_its_own_separators():
    model = _slot_model()
    streams, lengths = _streams(model.config, 1)
    with torch.no_grad():
        model.decoder.b[:, SIL] += 0.05  # it says SIL at once, so every output starts a word
        free = model(streams, lengths, 9).io
        said = free.argmax(-1)
        forced = model(streams, lengths, 9, teacher=said).io
        unbroken = model(streams, lengths, 9, teacher=torch.zeros_like(said)).io
    assert (said == SIL).any()
    assert torch.allclose(free, forced, atol=1e-6)
    assert not torch.allclose(free, unbroken)  # its own separators made it start new words


def test_slots_need_the_phonetic_representation():
    from model.errors import ModelError

    with pytest.raises(ModelError, match="word-slot needs the phonetic"):
        ModelConfig(representation="word", loss="mse", decoder_context="word-slot")


def test_the_defaults_speak_by_word_slot_and_keep_the_most_accurate_weights():
    from model.config import TrainConfig

    assert ModelConfig().decoder_context == "word-slot"
    assert ModelConfig(representation="word", loss="mse").decoder_context == "every-step"
    assert ModelConfig(decoder_context="initial").decoder_context == "initial"  # asked for, kept
    assert TrainConfig(corpus="c").select == "accuracy"
    stored = TrainConfig(corpus="c").to_dict()
    del stored["select"]  # a run stored before the key existed was selected on loss
    assert TrainConfig.from_dict(stored).select == "loss"


def test_a_tables_word_rows_fall_back_from_word_slots():
    from model.config import context_for

    assert context_for("word", "word-slot") == "every-step"
    assert context_for("phonetic", "word-slot") == "word-slot"
    assert context_for("word", "initial") == "initial"
