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
