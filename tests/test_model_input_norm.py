"""Input standardisation (training rows only, saved with the model) and the decoder's start."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from collect.corpus.synthetic import make_synthetic_corpus
from collect.packed import load_packed
from model.checkpoint import load_state
from model.config import ModelConfig, TrainConfig
from model.grounding import GroundingModel
from model.input_norm import member_statistics, stream_statistics
from model.protocol import load_member, train_run

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 24, seed=5, max_len=20,
                                 teacher_variants=0)


def test_statistics_count_real_steps_of_the_given_rows_only():
    stream = np.zeros((3, 4, 2), np.float32)
    stream[0, :2] = [[1, 5], [3, 5]]       # length 2: the padding after it must not count
    stream[1, :4] = [[2, 7], [2, 7], [2, 7], [2, 7]]
    stream[2, :1] = [[100, 100]]
    lengths = np.array([2, 4, 1])
    mean, std = stream_statistics(stream, lengths, np.array([0, 1]))
    assert np.allclose(mean, [(1 + 3 + 8) / 6, (10 + 28) / 6])
    assert std[0] == pytest.approx(np.std([1, 3, 2, 2, 2, 2]))
    assert std[1] == pytest.approx(np.std([5, 5, 7, 7, 7, 7]))
    constant, scale = stream_statistics(stream, lengths, np.array([1]))
    assert np.allclose(constant, [2, 7]) and np.allclose(scale, [1, 1])  # only centred


def test_changing_validation_and_test_rows_leaves_the_statistics_unchanged(corpus):
    packed = load_packed(corpus)
    train = [np.arange(0, 16), np.arange(8, 24)]
    streams = {m: packed.stream(m).copy() for m in packed.modalities}
    before = member_statistics(streams, packed.lengths, train)
    streams["au"][16:] += 1000.0  # rows member 0 does not train on
    after = member_statistics(streams, packed.lengths, train)
    for m in packed.modalities:
        assert np.array_equal(before[m][0][0], after[m][0][0])
        assert np.array_equal(before[m][1][0], after[m][1][0])
    assert not np.array_equal(before["au"][0][1], after["au"][0][1])  # member 1 trains on them


def test_standardised_inputs_reach_the_encoder(corpus):
    packed = load_packed(corpus)
    model = GroundingModel(ModelConfig(), [0])
    stats = member_statistics({m: packed.stream(m) for m in packed.modalities}, packed.lengths,
                              [np.arange(packed.n_pairs)])
    model.set_input_statistics(stats)
    streams = {m: torch.from_numpy(packed.stream(m)[None]) for m in packed.modalities}
    X = model.encoder_inputs(streams)  # [T, E*M, B, IO]
    first = X[:, 0, :, :13].numpy()  # au of member 0, [T, N, 13]
    real = np.concatenate([first[:n, i] for i, n in enumerate(packed.lengths)])
    assert np.allclose(real.mean(0), 0, atol=1e-4) and np.allclose(real.std(0), 1, atol=1e-3)
    raw = GroundingModel(ModelConfig(input_norm="none"), [0])
    raw.set_input_statistics(stats)
    assert torch.equal(raw.encoder_inputs(streams)[:, 0, :, :13],
                       streams["au"][0].permute(1, 0, 2))


def test_statistics_come_from_each_split_and_round_trip_through_the_run(corpus, tmp_path):
    config = TrainConfig(corpus=str(corpus), splits=2, epochs=2, patience=50, checkpoint_every=1,
                         model=ModelConfig(variant="mtrnn"))
    train_run(config, tmp_path / "run", progress=False)
    splits = json.loads((tmp_path / "run" / "splits.json").read_text())
    packed = load_packed(corpus)
    for k, split in enumerate(splits):
        mean, std = stream_statistics(packed.stream("au"), packed.lengths, np.array(split["train"]))
        member, _ = load_member(tmp_path / "run", k)
        assert torch.allclose(member.input_mean_au[0], torch.from_numpy(mean).float())
        assert torch.allclose(member.input_scale_au[0], torch.from_numpy(1 / std).float())
    state = load_state(tmp_path / "run" / "checkpoint.pt")
    assert state["model"]["input_mean_vi"].shape == (2, 19)
    assert not torch.equal(state["model"]["input_mean_vi"][0], state["model"]["input_mean_vi"][1])


def test_reference_decoder_start_has_no_lead_and_input_free_first_outputs():
    config = ModelConfig(decoder_start="reference", output_steps=6)
    model = GroundingModel(config, [2])
    csc = torch.randn(1, 3, 12)
    io = model.decode(csc, 6)
    assert io.shape == (1, 3, 6, 44)
    # y0 = 0: the first two IO states cannot depend on the context; the third does
    assert torch.allclose(io[0, 0, :2], io[0, 1, :2]) and torch.allclose(io[0, 1, :2], io[0, 2, :2])
    assert not torch.allclose(io[0, 0, 2], io[0, 1, 2])
    # the same weights with the default start: one lead step, the first output depends on it
    lead = GroundingModel(dataclasses.replace(config, decoder_start="lead"), [2])
    lead.load_state_dict(model.state_dict())
    out = lead.decode(csc, 6)
    assert not torch.allclose(out[0, 0, 0], out[0, 1, 0])
    assert lead.decode(csc, 6, all_states=True).shape[2] == 7
    assert model.decode(csc, 6, all_states=True).shape[2] == 6


def test_zero_lead_start_is_the_reference_recurrence_with_two_lead_steps():
    config = ModelConfig(decoder_start="reference", output_steps=6)
    reference = GroundingModel(config, [2])
    zero = GroundingModel(dataclasses.replace(config, decoder_start="zero-lead"), [2])
    zero.load_state_dict(reference.state_dict())
    csc = torch.randn(1, 3, 12)
    io = zero.decode(csc, 6)
    # y0 = 0 as in the authors' code, but the outputs start where the context reaches IO
    assert torch.allclose(io, reference.decode(csc, 8)[:, :, 2:])
    assert not torch.allclose(io[0, 0, 0], io[0, 1, 0])
    assert zero.decoder_lead_steps == 2 and zero.decode(csc, 6, all_states=True).shape[2] == 8
