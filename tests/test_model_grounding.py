"""The grounding model: encoders, cell assembly, decoder, modality subsets, members."""
from __future__ import annotations

import pytest
import torch

from model.config import ModelConfig
from model.errors import ModelError
from model.grounding import GroundingModel

DIMS = {"au": 13, "sm": 16, "vi": 19}


pytestmark = pytest.mark.usefixtures("one_thread")


def batch(members: int, lengths: list[int], steps: int, modalities=("au", "sm", "vi"), seed=0):
    g = torch.Generator().manual_seed(seed)
    streams = {m: torch.randn(members, len(lengths), steps, DIMS[m], generator=g) for m in modalities}
    lens = torch.tensor([lengths] * members)
    for s in streams.values():
        for b, n in enumerate(lengths):
            s[:, b, n:] = 0
    return streams, lens


def test_encoder_output_ignores_padding_after_the_end():
    model = GroundingModel(ModelConfig(), [3])
    streams, lengths = batch(1, [30, 12, 21], 30)
    before = model.encode(streams, lengths)
    noisy = {m: s.clone() for m, s in streams.items()}
    for s in noisy.values():
        s[0, 1, 12:] = 9.0
        s[0, 2, 21:] = -4.0
    assert torch.equal(model.encode(noisy, lengths), before)
    longer = {m: torch.cat([s, torch.full_like(s, 2.0)], 2) for m, s in streams.items()}
    assert torch.allclose(model.encode(longer, lengths), before, atol=1e-6)
    # but the content before the end does matter
    changed = {m: s.clone() for m, s in streams.items()}
    changed["vi"][0, 1, 5] += 1.0
    assert not torch.equal(model.encode(changed, lengths)[0, :, 1], before[0, :, 1])


def test_encoder_output_is_the_csc_state_at_each_last_step():
    model = GroundingModel(ModelConfig(variant="mtrnn"), [1])
    streams, lengths = batch(1, [15, 9], 15)
    states = model.encode(streams, lengths, all_states=True)  # [E, M, B, T, H]
    csc = model.encode(streams, lengths)
    for i, m in enumerate(model.config.modalities):
        idx = model.unit_index(m)[-12:]
        assert torch.allclose(csc[0, i, 0], states[0, i, 0, 14, idx])
        assert torch.allclose(csc[0, i, 1], states[0, i, 1, 8, idx])


@pytest.mark.parametrize("steps", [1, 7, 25])
def test_decoder_output_length_is_as_asked(steps):
    model = GroundingModel(ModelConfig(), [0])
    streams, lengths = batch(1, [10, 6], 10)
    out = model(streams, lengths, steps)
    assert out.io.shape == (1, 2, steps, 44)
    assert out.csc_in.shape == (1, 3, 2, 12) and out.csc_out.shape == (1, 2, 12)


def test_decoder_starts_from_the_cell_assembly():
    model = GroundingModel(ModelConfig(decoder_start="lead"), [0])
    csc = torch.randn(1, 2, 12)
    states = model.decode(csc, 5, all_states=True)  # lead step included
    a, c, V = model.decoder.coefficients()
    z0 = torch.cat([torch.zeros(1, 2, 135), csc], -1)
    first = a * z0 + c * model.decoder.b + torch.tanh(z0) @ V[0]
    assert torch.allclose(states[:, :, 0], first, atol=1e-6)
    other = model.decode(torch.randn(1, 2, 12), 5)
    assert not torch.allclose(other, model.decode(csc, 5))


@pytest.mark.parametrize("modalities", [("vi",), ("au", "sm"), ("sm", "vi"), ("au", "sm", "vi")])
def test_any_subset_of_modalities(modalities):
    model = GroundingModel(ModelConfig(modalities=modalities), [0, 1])
    streams, lengths = batch(2, [8, 5], 8, modalities)
    out = model(streams, lengths)
    assert out.csc_in.shape == (2, len(modalities), 2, 12)
    assert model.assembly_W.shape == (2, 12 * len(modalities), 12)
    out.io.sum().backward()
    assert all(p.grad is not None for p in model.parameters())


def test_unknown_modality_and_variant_are_refused():
    with pytest.raises(ModelError, match="unknown modality 'ir'"):
        ModelConfig(modalities=("au", "ir"))
    with pytest.raises(ModelError, match="unknown model 'lstm'"):
        ModelConfig(variant="lstm")


def test_ensemble_member_equals_single_model():
    ensemble = GroundingModel(ModelConfig(), [4, 9])
    single = GroundingModel(ModelConfig(), [9])
    assert torch.equal(ensemble.member_state(1)["decoder.W"], single.state_dict()["decoder.W"])
    streams, lengths = batch(1, [12, 7], 12)
    both = {m: torch.cat([torch.randn_like(s), s]) for m, s in streams.items()}
    out_e = ensemble(both, torch.cat([lengths, lengths]))
    out_s = single(streams, lengths)
    assert torch.allclose(out_e.io[1], out_s.io[0], atol=1e-5)


def test_reference_implementation_agrees():
    fused = GroundingModel(ModelConfig(), [2])
    plain = GroundingModel(ModelConfig(impl="reference"), [2])
    streams, lengths = batch(1, [20, 11], 20)
    a, b = fused(streams, lengths), plain(streams, lengths)
    assert torch.allclose(a.io, b.io, atol=1e-4)
    a.io.pow(2).sum().backward()
    b.io.pow(2).sum().backward()
    for (name, p), q in zip(fused.named_parameters(), plain.parameters()):
        assert torch.allclose(p.grad, q.grad, rtol=1e-3, atol=1e-5), name


@pytest.mark.parametrize("norm", ["standard", "none"])
@pytest.mark.parametrize("modalities", [("au", "sm", "vi"), ("sm",)])
def test_compiled_encoder_inputs_are_the_python_path_bit_for_bit(norm, modalities):
    # the one-pass C++ input block (standardise, time-major, IO padding) against the Python ops
    model = GroundingModel(ModelConfig(modalities=modalities, input_norm=norm), [0, 1])
    g = torch.Generator().manual_seed(4)
    for m in modalities:
        mean, scale = getattr(model, f"input_mean_{m}"), getattr(model, f"input_scale_{m}")
        mean.copy_(torch.randn(mean.shape, generator=g))
        scale.copy_(0.5 + torch.rand(scale.shape, generator=g))
    streams, _ = batch(2, [9, 4, 7], 9, modalities, seed=2)
    compiled = model.encoder_inputs(streams)
    model.config = ModelConfig(modalities=modalities, input_norm=norm, impl="fused")
    python = model.encoder_inputs(streams)
    assert compiled.shape == python.shape == (9, 2 * len(modalities), 3, model.io_width)
    assert torch.equal(compiled, python)
    m = modalities[-1]  # member 1's last network, row 2, step 5
    x = streams[m][1, 2, 5]
    if norm == "standard":
        x = (x - getattr(model, f"input_mean_{m}")[1]) * getattr(model, f"input_scale_{m}")[1]
    assert torch.equal(compiled[5, 2 * len(modalities) - 1, 2, :x.numel()], x)
    assert not compiled[:, 0, :, DIMS[modalities[0]]:].any()  # au's padding to vi's 19 IO units
