"""`model evaluate RUN --corpus OTHER`: a finished run's split models tested on every sample
of another corpus (sim-to-real), with the same metrics as the run's own test."""
from __future__ import annotations

import json

import numpy as np
import pytest

from collect.corpus.synthetic import make_synthetic_corpus
from collect.layout import packed_path
from collect.packed import load_packed, write_packed
from model.cli import main

SPLITS = 2


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("transfer")
    corpus = make_synthetic_corpus(root / "corpus", 40, 0, max_len=60)
    out = root / "run"
    assert main(["train", "--corpus", str(corpus), "--splits", str(SPLITS), "--epochs", "6", "--out", str(out),
                 "--no-progress", "--threads", "1"]) == 0
    return corpus, out


def _subset_corpus(corpus, rows, path):
    packed = load_packed(corpus).subset(np.asarray(rows))
    write_packed(packed_path(path, False), packed)
    return path


def test_on_a_corpus_of_a_splits_test_rows_it_gives_that_splits_test_result(run, tmp_path):
    corpus, out = run
    results = json.loads((out / "results.json").read_text())
    split0 = json.loads((out / "splits.json").read_text())[0]
    other = _subset_corpus(corpus, split0["test"], tmp_path / "test0")
    assert main(["evaluate", str(out), "--corpus", str(other), "--out", str(tmp_path / "e.json")]) == 0
    ev = json.loads((tmp_path / "e.json").read_text())
    assert ev["samples"] == len(split0["test"]) and len(ev["per_split"]) == SPLITS
    for metric, value in ev["per_split"][0].items():  # split 0's model on exactly its test rows
        assert value == pytest.approx(100.0 * results["per_split"][0][metric], abs=1e-9), metric
    assert ev["seen_label_percent_per_split"][0] == pytest.approx(100.0 * results["seen_label_fraction"][0])


def test_on_another_corpus_every_split_is_scored_and_summarised(run, tmp_path, capsys):
    _, out = run
    other = make_synthetic_corpus(tmp_path / "other", 12, 5, max_len=60)
    assert main(["evaluate", str(out), "--corpus", str(other)]) == 0
    ev = json.loads((out / f"evaluation-{other.name}.json").read_text())
    assert ev["samples"] == 12 and ev["trained_on"].endswith("corpus")
    for metric, (mean, se) in ev["summary"].items():
        values = [r[metric] for r in ev["per_split"]]
        assert 0.0 <= min(values) and max(values) <= 100.0
        assert mean == pytest.approx(np.mean(values)) and se == pytest.approx(np.std(values, ddof=1) / np.sqrt(SPLITS))
    printed = capsys.readouterr().out
    assert "symbol_accuracy" in printed and "12 samples" in printed


def test_a_corpus_without_the_runs_modality_is_one_error_line(run, tmp_path, capsys):
    corpus, out = run
    packed = load_packed(corpus)
    packed.vi = None
    write_packed(packed_path(tmp_path / "novi", False), packed)
    assert main(["evaluate", str(out), "--corpus", str(tmp_path / "novi")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no vi stream" in err[0]


def test_an_unfinished_run_is_one_error_line(tmp_path, run, capsys):
    corpus, _ = run
    assert main(["evaluate", str(tmp_path), "--corpus", str(corpus)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a finished run" in err[0]
