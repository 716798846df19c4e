"""The protocol: splits, learnability, ensemble training, checkpoints and resume."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from collect.corpus.synthetic import make_synthetic_corpus
from collect.packed import load_packed
from model.checkpoint import load_state, save_state
from model.config import ModelConfig, TrainConfig
from model.data import TensorCorpus
from model.errors import ModelError
from model.grounding import GroundingModel
from model.protocol import load_member, patience_epochs, train_run
from model.splits import make_split
from model.targets import phonetic_coding, target_sequences
from model.training import EnsembleTrainer

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 24, seed=11, max_len=24,
                                 teacher_variants=2)


def trainer_for(packed, seeds, variant="amtrnn", decoder_start="reference"):
    coding = phonetic_coding()
    targets = target_sequences(coding, packed)
    config = ModelConfig(variant=variant, output_steps=targets.shape[1], decoder_start=decoder_start)
    model = GroundingModel(config, seeds)
    return EnsembleTrainer(model, coding, TensorCorpus(packed, config.modalities, targets), "ce")


def test_splits_are_disjoint_grouped_and_seeded(corpus):
    teacher = load_packed(corpus, teacher=True)
    split = make_split(teacher.sample_id, seed=3)
    parts = [set(split.train), set(split.val), set(split.test)]
    assert sum(map(len, parts)) == teacher.n_pairs and len(set.union(*parts)) == teacher.n_pairs
    ids = [set(teacher.sample_id[list(p)]) for p in parts]
    assert not (ids[0] & ids[1]) and not (ids[0] & ids[2]) and not (ids[1] & ids[2])
    assert [len(i) for i in ids] == [18, 3, 3]  # 24 samples: 75 / 12.5 / 12.5 %
    assert np.array_equal(make_split(teacher.sample_id, 3).test, split.test)
    assert not np.array_equal(make_split(teacher.sample_id, 4).test, split.test)
    big = make_split(np.array([f"s{i}" for i in range(240)]), 0)
    assert (len(big.train), len(big.val), len(big.test)) == (180, 30, 30)
    with pytest.raises(ModelError, match="at least 3 distinct samples"):
        make_split(np.array(["a", "a", "b"]), 0)


def test_amtrnn_learns_eight_samples_perfectly(tmp_path):
    packed = load_packed(make_synthetic_corpus(tmp_path, 8, seed=3, max_len=40, teacher_variants=0))
    # the lead start: with y0 = 0 (the reference start) the first two phonemes cannot depend
    # on the input, so eight utterances with different verbs cannot all be produced exactly
    trainer = trainer_for(packed, [0], decoder_start="lead")
    rows = [np.arange(8)]
    accuracy, epoch = 0.0, 0
    for epoch in range(1, 1501):
        trainer.train_epoch(rows, [0], epoch, np.array([True]))
        if epoch % 25 == 0:
            accuracy = trainer.evaluate(rows)[0]["symbol_accuracy"]
            if accuracy == 1.0:
                break
    assert accuracy == 1.0, f"phoneme accuracy {accuracy:.3f} after {epoch} epochs"
    assert trainer.evaluate(rows)[0]["exact_match"] == 1.0


def test_ensemble_members_train_as_they_would_alone(corpus):
    packed = load_packed(corpus)
    splits = [make_split(packed.sample_id, s) for s in (5, 6)]
    together = trainer_for(packed, [5, 6])
    alone = trainer_for(packed, [6])
    for epoch in (1, 2):
        together.train_epoch([s.train for s in splits], [5, 6], epoch, np.array([True, True]))
        alone.train_epoch([splits[1].train], [6], epoch, np.array([True]))
    a, b = together.model.member_state(1), alone.model.member_state(0)
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-4), key
    # a member told not to train stays exactly where it is
    frozen = together.model.member_state(0)
    together.train_epoch([s.train for s in splits], [5, 6], 3, np.array([False, True]))
    assert all(torch.equal(frozen[k], together.model.member_state(0)[k]) for k in frozen)


def test_checkpoint_round_trip_reproduces_outputs(corpus, tmp_path):
    packed = load_packed(corpus)
    trainer = trainer_for(packed, [1])
    trainer.train_epoch([np.arange(12)], [1], 1, np.array([True]))
    save_state(tmp_path / "m.pt", trainer.model.member_state(0))
    again = GroundingModel(trainer.model.config, [99])
    again.load_state_dict(load_state(tmp_path / "m.pt"))
    batch = trainer.corpus.batch(np.arange(6)[None], np.ones((1, 6)))
    with torch.no_grad():
        assert torch.equal(again(batch.streams, batch.lengths).io,
                           trainer.model(batch.streams, batch.lengths).io)


def small_config(corpus, **changes) -> TrainConfig:
    base = TrainConfig(corpus=str(corpus), splits=2, epochs=4, patience=50, checkpoint_every=1,
                       restarts=0, model=ModelConfig(variant="mtrnn"))
    return dataclasses.replace(base, **changes)


def test_resume_continues_from_the_stored_epoch(corpus, tmp_path):
    straight = train_run(small_config(corpus), tmp_path / "straight", progress=False)
    first = train_run(small_config(corpus, epochs=2), tmp_path / "resumed", progress=False)
    assert first.epochs == [2, 2]
    assert load_state(tmp_path / "resumed" / "checkpoint.pt")["epoch"] == 2
    resumed = train_run(small_config(corpus), tmp_path / "resumed", resume=True, progress=False)
    assert resumed.epochs == [4, 4]
    log = (tmp_path / "resumed" / "train.log").read_text()
    assert "at epoch 2" in log and "epoch 3 " in log
    assert "epoch 1 " not in log.split("resume")[1]  # epochs 1-2 were not trained again
    for k in range(2):
        a = load_state(tmp_path / "straight" / f"split_{k:02d}" / "model.pt")
        b = load_state(tmp_path / "resumed" / f"split_{k:02d}" / "model.pt")
        assert all(torch.equal(a[key], b[key]) for key in a)
    assert resumed.per_split == straight.per_split
    history = load_state(tmp_path / "resumed" / "history.pt")
    assert history["train_loss"].shape == (4, 2)
    with pytest.raises(ModelError, match="already holds a run"):
        train_run(small_config(corpus), tmp_path / "resumed", progress=False)
    with pytest.raises(ModelError, match="only --epochs may change"):
        train_run(small_config(corpus, patience=3), tmp_path / "resumed", resume=True, progress=False)


def test_run_directory_contents_and_early_stopping(corpus, tmp_path):
    result = train_run(small_config(corpus, patience=1, epochs=30), tmp_path / "run", progress=False)
    run = tmp_path / "run"
    for name in ("config.json", "coding.json", "splits.json", "checkpoint.pt", "train.log",
                 "results.json", "history.pt", "split_00/model.pt", "split_01/model.json"):
        assert (run / name).is_file(), name
    assert all(e < 30 for e in result.epochs)  # patience 1 stops early
    assert all(b <= e for b, e in zip(result.best_epochs, result.epochs))
    data = json.loads((run / "results.json").read_text())
    assert set(data["summary_percent"]) == {"symbol_accuracy", "exact_match", "word_accuracy",
                                            "verb_accuracy", "object_accuracy"}
    assert set(data["label_ceilings_percent"]) == {"nothing", "verb", "verb + colour", "verb + noun",
                                                   "verb + object"}
    model, coding = load_member(run, 1)
    assert model.config.variant == "mtrnn" and coding.representation == "phonetic"
    assert 0.0 <= result.per_split[0]["symbol_accuracy"] <= 1.0


def test_patience_counts_passes_over_the_scenes():
    original = np.arange(240)
    teacher = np.repeat(np.arange(240), 12)  # 12 pairs per scene, as in the teacher set
    assert patience_epochs(150, original) == 150
    assert patience_epochs(150, teacher) == 13  # ceil(150 / 12): the same updates waited
    assert patience_epochs(5, teacher) == 1


def test_teacher_run_waits_its_patience_in_scene_passes(corpus, tmp_path):
    # the synthetic teacher set holds 3 pairs per scene: patience 3 scene passes = 1 epoch
    result = train_run(small_config(corpus, teacher=True, patience=3, epochs=40),
                       tmp_path / "teacher", progress=False)
    assert result.patience_epochs == 1
    assert all(e == min(b + 1, 40) for b, e in zip(result.best_epochs, result.epochs))
    assert "(1 epochs, 3.0 rows per scene)" in (tmp_path / "teacher" / "train.log").read_text()
    original = train_run(small_config(corpus, patience=3, epochs=40), tmp_path / "original",
                         progress=False)
    assert original.patience_epochs == 3
    assert all(e == min(b + 3, 40) for b, e in zip(original.best_epochs, original.epochs))
