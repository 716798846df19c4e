"""Training-time noise (``--input-noise``, ``--context-noise``): seeded per member, epoch and
step, so runs repeat and resume exactly; never applied when evaluating."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from collect.corpus.synthetic import make_synthetic_corpus
from collect.packed import load_packed
from model.checkpoint import load_state
from model.cli import main
from model.config import ModelConfig, TrainConfig
from model.data import TensorCorpus
from model.grounding import GroundingModel
from model.protocol import train_run
from model.splits import make_split
from model.targets import phonetic_coding, target_sequences
from model.training import EnsembleTrainer

pytestmark = pytest.mark.usefixtures("one_thread")
NOISY = {"input_noise": 0.3, "context_noise": 0.5}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 24, seed=11, max_len=24)


def _trainer(packed, seeds, **noise):
    coding = phonetic_coding()
    targets = target_sequences(coding, packed)
    config = ModelConfig(variant="amtrnn", output_steps=targets.shape[1])
    return EnsembleTrainer(GroundingModel(config, seeds), coding,
                           TensorCorpus(packed, config.modalities, targets), "ce", **noise)


def _config(corpus, **changes) -> TrainConfig:
    base = TrainConfig(corpus=str(corpus), splits=2, epochs=4, patience=50, checkpoint_every=1,
                       restarts=0, model=ModelConfig(variant="mtrnn"), **NOISY)
    return dataclasses.replace(base, **changes)


def _weights(run_dir, k):
    return load_state(run_dir / f"split_{k:02d}" / "model.pt")


def test_a_noisy_run_repeats_resumes_exactly_and_differs_from_a_quiet_one(corpus, tmp_path):
    straight = train_run(_config(corpus), tmp_path / "straight", progress=False)
    again = train_run(_config(corpus), tmp_path / "again", progress=False)
    train_run(_config(corpus, epochs=2), tmp_path / "resumed", progress=False)
    resumed = train_run(_config(corpus), tmp_path / "resumed", resume=True, progress=False)
    train_run(_config(corpus, input_noise=0.0, context_noise=0.0), tmp_path / "quiet", progress=False)
    assert again.per_split == straight.per_split and resumed.per_split == straight.per_split
    for k in range(2):
        a, b, q = _weights(tmp_path / "straight", k), _weights(tmp_path / "resumed", k), _weights(tmp_path / "quiet", k)
        assert all(torch.equal(a[key], b[key]) for key in a)
        assert not all(torch.equal(a[key], q[key]) for key in a)  # the noise moved the training
    assert TrainConfig.load(tmp_path / "straight" / "config.json").input_noise == NOISY["input_noise"]


def test_a_members_noise_is_its_own_and_evaluation_has_none(corpus):
    packed = load_packed(corpus)
    splits = [make_split(packed.sample_id, s) for s in (5, 6)]
    together = _trainer(packed, [5, 6], **NOISY)
    alone = _trainer(packed, [6], **NOISY)
    for epoch in (1, 2):
        together.train_epoch([s.train for s in splits], [5, 6], epoch, np.array([True, True]))
        alone.train_epoch([splits[1].train], [6], epoch, np.array([True]))
    a, b = together.model.member_state(1), alone.model.member_state(0)
    assert all(torch.allclose(a[key], b[key], atol=1e-4) for key in a)
    quiet = _trainer(packed, [6])
    quiet.model.load_state_dict(alone.model.state_dict())
    rows = [splits[1].test]
    assert alone.evaluate(rows) == quiet.evaluate(rows)  # the same weights score the same


@pytest.mark.parametrize("flag", ["--input-noise", "--context-noise"])
def test_a_negative_noise_level_is_one_error_line(corpus, tmp_path, capsys, flag):
    assert main(["train", "--corpus", str(corpus), flag, "-0.1", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and "-0.1" in err[0]
    assert not (tmp_path / "r").exists()
