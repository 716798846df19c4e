"""Hold-out protocols (sample / pair / object) and the restart of stalled splits."""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json

import numpy as np
import pytest
import torch

from collect.corpus.synthetic import make_synthetic_corpus
from collect.language import ACTIONS, EMIL_OBJECT_NAMES, label_text, label_words
from collect.packed import load_packed, write_packed
from model import protocol
from model.checkpoint import load_state
from model.config import ModelConfig, TrainConfig
from model.errors import ModelError
from model.grounding import GroundingModel
from model.protocol import make_splits, stall_line, train_run
from model.splits import SplitKeys, make_holdout_split, make_split, seen_label_fraction

pytestmark = pytest.mark.usefixtures("one_thread")


def emil_keys(objects=EMIL_OBJECT_NAMES[:30], trials: int = 2) -> SplitKeys:
    """The default corpus's rows by hand: 4 actions x 30 objects x 2 trials, EMIL's names."""
    rows = [(f"{a}/{o}/{t}", a, o) for a in ACTIONS for o in objects for t in range(trials)]
    return SplitKeys(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                     np.array([r[2] for r in rows]),
                     tuple(tuple(label_words(a, o)[1:]) for _, a, o in rows),
                     np.array([label_text(label_words(a, o)) for _, a, o in rows]))


def groups(keys: SplitKeys, rows: np.ndarray, holdout: str) -> set[str]:
    if holdout == "pair":
        return {f"{keys.action[i]} {keys.object_name[i]}" for i in rows}
    return {keys.object_name[i] for i in rows}


def test_sample_protocol_is_the_papers_split_unchanged():
    keys = emil_keys()
    for seed in range(10):
        old = make_split(keys.sample_id, seed)
        new = make_holdout_split(keys, "sample", seed)
        assert all(np.array_equal(getattr(old, p), getattr(new, p)) for p in ("train", "val", "test"))
    # the paper's split of 240 samples, pinned: a change of make_split changes every result
    test_rows = make_split(np.array([f"s{i:03d}" for i in range(240)]), 0).test
    assert hashlib.sha256(test_rows.tobytes()).hexdigest()[:16] == "06ffb09543ad63f5"
    # twins: under the paper's split most test samples have their other trial in training
    seen = [make_holdout_split(keys, "sample", s).seen_label_fraction for s in range(10)]
    assert 0.6 < np.mean(seen) < 0.85


@pytest.mark.parametrize("holdout, counts", [("pair", (90, 15, 15)), ("object", (22, 4, 4))])
def test_holdouts_keep_groups_on_one_side_and_their_parts_known(holdout, counts):
    keys = emil_keys()
    tests = []
    for seed in range(10):
        split = make_holdout_split(keys, holdout, seed)
        parts = [groups(keys, getattr(split, p), holdout) for p in ("train", "val", "test")]
        assert tuple(map(len, parts)) == counts
        assert not (parts[0] & parts[1]) and not (parts[0] & parts[2]) and not (parts[1] & parts[2])
        assert sorted(np.concatenate([split.train, split.val, split.test])) == list(range(240))
        train = split.train
        if holdout == "pair":
            for i in np.concatenate([split.val, split.test]):  # action and object both seen
                assert keys.action[i] in set(keys.action[train])
                assert keys.object_name[i] in set(keys.object_name[train])
        else:
            train_words = {w for i in train for w in keys.object_words[i]}
            for i in np.concatenate([split.val, split.test]):
                assert set(keys.object_words[i]) <= train_words, keys.object_name[i]
        assert split.unknown == {"val": [], "test": []}
        assert split.seen_label_fraction == 0.0  # no test label is said in training
        assert sorted(split.held_out["test"]) == sorted(parts[2])
        assert "every held-out part seen in training" in split.describe()
        tests.append(frozenset(parts[2]))
    assert len(set(tests)) == 10  # each seed draws its own
    again = make_holdout_split(keys, holdout, 3)
    assert np.array_equal(again.test, make_holdout_split(keys, holdout, 3).test)


def test_object_holdout_lists_the_words_that_cannot_be_known():
    keys = emil_keys(objects=("white cube", "red car", "blue ball", "yellow seal"), trials=1)
    split = make_holdout_split(keys, "object", 0, max_attempts=20)
    missing = split.unknown["val"] + split.unknown["test"]
    assert missing and all(m.startswith("word ") for m in missing)
    assert "not seen in training" in split.describe()
    with pytest.raises(ModelError, match="unknown hold-out protocol 'scene'"):
        make_holdout_split(keys, "scene", 0)


def test_seen_label_fraction_counts_verbatim_labels():
    labels = np.array(["push red car", "push red car", "lift blue ball", "pull red car"])
    assert seen_label_fraction(labels, np.array([0]), np.array([1, 2, 3])) == pytest.approx(1 / 3)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 24, seed=11, max_len=24,
                                 teacher_variants=0)


def stall_config(corpus, **changes) -> TrainConfig:
    base = TrainConfig(corpus=str(corpus), splits=2, epochs=12, patience=2, checkpoint_every=1,
                       restarts=2, model=ModelConfig(variant="mtrnn"))
    return dataclasses.replace(base, **changes)


def test_restart_member_starts_it_as_a_fresh_model_and_leaves_the_others(corpus):
    from model.data import TensorCorpus
    from model.targets import phonetic_coding, target_sequences
    from model.training import EnsembleTrainer

    packed = load_packed(corpus)
    coding = phonetic_coding()
    targets = target_sequences(coding, packed)
    config = ModelConfig(variant="mtrnn", output_steps=targets.shape[1])
    trainer = EnsembleTrainer(GroundingModel(config, [0, 1]), coding,
                              TensorCorpus(packed, config.modalities, targets), "ce")
    trainer.train_epoch([np.arange(12), np.arange(12, 24)], [0, 1], 1, np.array([True, True]))
    other = trainer.model.member_state(0)
    trainer.restart_member(1, 77)
    fresh = GroundingModel(config, [77]).member_state(0)
    restarted = trainer.model.member_state(1)
    for name, _ in trainer.model.named_parameters():
        assert torch.equal(restarted[name], fresh[name]), name
        assert torch.equal(trainer.model.member_state(0)[name], other[name]), name
        assert not trainer.optimizer.square[name][1].any() and trainer.optimizer.square[name][0].any()


@pytest.fixture
def one_line_reached(monkeypatch):
    """Split 0's stall line at 0 (reached at once), split 1's at 1 (never): split 1 stalls on
    a line that another split of its run has shown to be within reach."""
    lines = itertools.cycle([0.0, 1.0])
    monkeypatch.setattr(protocol, "stall_line", lambda packed, rows: next(lines))


def test_stall_lines_lie_between_the_label_ceilings(corpus):
    packed = load_packed(corpus)
    lines = [stall_line(packed, s.train) for s in make_splits(packed, stall_config(corpus))]
    assert all(0.0 < line < 1.0 for line in lines)


def test_stalled_splits_restart_and_keep_their_best_weights(corpus, tmp_path, one_line_reached):
    result = train_run(stall_config(corpus), tmp_path / "run", progress=False)
    assert result.restarts[0] == 0 and result.restarts[1] == 2  # split 1 never reaches 100 %
    log = (tmp_path / "run" / "train.log").read_text()
    assert log.count("stalled (best validation accuracy") == sum(result.restarts)
    none = train_run(stall_config(corpus, restarts=0), tmp_path / "none", progress=False)
    assert none.restarts == [0, 0] and "stalled" not in (tmp_path / "none" / "train.log").read_text()


def test_no_split_restarts_where_no_split_reaches_its_stall_line(corpus, tmp_path, monkeypatch):
    monkeypatch.setattr(protocol, "stall_line", lambda packed, rows: 1.0)
    result = train_run(stall_config(corpus), tmp_path / "run", progress=False)
    log = (tmp_path / "run" / "train.log").read_text()
    assert result.restarts == [0, 0] and "stalled (best validation accuracy" not in log
    assert log.count("no split has reached its line: not restarted") == 2
    assert not protocol.line_reached([[0.5, np.nan], [0.7, 0.2]], [0.8, 0.3])
    assert protocol.line_reached([[0.5, np.nan], [0.7, 0.3]], [0.8, 0.3])


def test_which_splits_restart_depends_on_validation_only(corpus, tmp_path, monkeypatch):
    """Scrambling every test row (its perception and its label) leaves the restarts, the
    validation losses and so the chosen weights as they were; only the test figures move.
    One split (its test rows are no other split's training rows), as if another split of
    its run had reached the stall line."""
    monkeypatch.setattr(protocol, "line_reached", lambda val_accuracy, stall: True)
    config = stall_config(corpus, splits=1)
    packed = load_packed(corpus)
    test = make_splits(packed, config)[0].test
    scrambled = dataclasses.replace(packed)
    rng = np.random.default_rng(5)
    real = np.arange(packed.max_steps)[None, :] < packed.lengths[test][:, None]  # padding stays 0
    for m in packed.modalities:
        stream = packed.stream(m).copy()
        noise = rng.normal(0, 3, stream[test].shape).astype(stream.dtype)
        stream[test] = np.where(real[..., None], noise, 0)
        scrambled = dataclasses.replace(scrambled, **{m: stream})
    phonemes, lengths = packed.phonemes.copy(), packed.phoneme_lengths.copy()
    phonemes[test], lengths[test] = phonemes[test[::-1]], lengths[test[::-1]]  # labels swapped
    other = tmp_path / "scrambled"
    write_packed(other / "packed" / "original.npz",
                 dataclasses.replace(scrambled, phonemes=phonemes, phoneme_lengths=lengths))
    a = train_run(config, tmp_path / "a", progress=False)
    b = train_run(dataclasses.replace(config, corpus=str(other)), tmp_path / "b", progress=False)
    assert a.restarts == b.restarts and sum(a.restarts) > 0
    assert a.best_epochs == b.best_epochs and a.epochs == b.epochs
    va = torch.load(tmp_path / "a" / "history.pt")["val_loss"]
    vb = torch.load(tmp_path / "b" / "history.pt")["val_loss"]
    assert torch.equal(va, vb)
    assert a.per_split != b.per_split


def test_cli_trains_draws_under_a_holdout_and_records_it(corpus, tmp_path, capsys):
    from model.cli import main

    out = tmp_path / "run"
    argv = ["train", "--corpus", str(corpus), "--model", "mtrnn", "--splits", "2", "--epochs", "2",
            "--holdout", "pair", "--draws", "2", "--out", str(out), "--no-progress", "--threads", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "over 2 draws" in printed and "holdout pair: test labels seen verbatim in training 0.0 %" in printed
    draws = json.loads((out / "draws.json").read_text())
    assert draws["seeds"] == [0, 2] and draws["holdout"] == "pair"
    for d in range(2):
        config = json.loads((out / f"draw_{d:02d}" / "config.json").read_text())
        assert config["holdout"] == "pair" and config["seed"] == 2 * d
        splits = json.loads((out / f"draw_{d:02d}" / "splits.json").read_text())
        assert all(s["holdout"] == "pair" and s["held_out"]["test"] for s in splits)
        results = json.loads((out / f"draw_{d:02d}" / "results.json").read_text())
        assert results["holdout"] == "pair" and results["seen_label_percent"] == 0.0
    assert main(argv) == 2  # the draws are there: --resume or another --out
    assert "already holds draws" in capsys.readouterr().err
    assert main(argv + ["--resume"]) == 0  # finished draws are read back, not trained again
    assert main(["train", "--corpus", str(corpus), "--holdout", "scene"]) == 2


def test_generalisation_table_rows_per_protocol_and_inputs(corpus, tmp_path, capsys):
    from model.cli import main

    out = tmp_path / "g"
    assert main(["generalisation", "--corpus", str(corpus), "--splits", "1", "--epochs", "1",
                 "--holdouts", "sample,object", "--out", str(out), "--no-progress"]) == 0
    text, lexicon_text = (out / "generalisation.md").read_text().split("Read through the training vocabulary")
    assert "over 2 draws" in text and "label ceilings" in text
    for part in (text, lexicon_text):
        rows = [line for line in part.splitlines() if line.startswith(("| sample |", "| object |"))]
        assert [r.split(" | ")[1] for r in rows] == ["au + sm + vi", "vi", "au + sm"] * 2
    rows = [line for line in text.splitlines() if line.startswith("| object |")]
    assert all(r.split(" | ")[-2] == "0.0" for r in rows)  # no label seen
    assert (out / "object_au+sm" / "draw_01" / "results.json").is_file()
    # the lexicon table's phonemes: the mean of the two draws' lexicon readings
    draws = [json.loads((out / "object_vi" / f"draw_0{k}" / "lexicon.json").read_text()) for k in (0, 1)]
    mean = sum(d["summary_percent"]["lexicon"]["symbol_accuracy"][0] for d in draws) / 2
    row = next(r for r in lexicon_text.splitlines() if r.startswith("| object | vi |"))
    assert row.split(" | ")[2].startswith(f"{mean:.3f} ± ")
    assert main(["generalisation", "--corpus", str(corpus), "--holdouts", "pair,scene"]) == 2
    assert "unknown hold-out protocol 'scene' in --holdouts" in capsys.readouterr().err


def test_a_run_with_restarts_resumes_to_the_same_result(corpus, tmp_path, one_line_reached):
    straight = train_run(stall_config(corpus), tmp_path / "straight", progress=False)
    assert sum(straight.restarts) > 0
    train_run(stall_config(corpus, epochs=7), tmp_path / "resumed", progress=False)
    resumed = train_run(stall_config(corpus), tmp_path / "resumed", resume=True, progress=False)
    assert resumed.restarts == straight.restarts and resumed.per_split == straight.per_split
    assert resumed.best_epochs == straight.best_epochs


@pytest.mark.parametrize("select", ["loss", "accuracy"])
def test_the_kept_weights_are_those_of_the_selected_validation_figure(corpus, tmp_path, select):
    """--select loss keeps each split's epoch of lowest validation loss, --select accuracy
    its epoch of highest validation phoneme accuracy (ties to the lower loss); both read the
    validation part only, and the kept weights give the validation figure recorded then."""
    config = stall_config(corpus, restarts=0, patience=4, select=select)
    result = train_run(config, tmp_path / select, progress=False)
    history = load_state(tmp_path / select / "history.pt")
    loss, acc = history["val_loss"].numpy(), history["val_accuracy"].numpy()
    for k, best in enumerate(result.best_epochs):
        row = best - 1  # history row i is epoch i + 1
        if select == "loss":
            assert loss[row, k] == np.nanmin(loss[:, k])
        else:
            assert acc[row, k] == np.nanmax(acc[:, k])
            assert loss[row, k] == np.nanmin(loss[acc[:, k] == acc[row, k], k])
    assert json.loads((tmp_path / select / "config.json").read_text())["select"] == select


def test_an_unknown_selection_is_one_clear_error(corpus):
    with pytest.raises(ModelError, match="unknown selection 'recall'; allowed: loss, accuracy"):
        stall_config(corpus, select="recall")
