"""`model diagnose RUN`: where a run loses its test rows' action, colour, noun and object."""
from __future__ import annotations

import json

import numpy as np
import pytest

from model.cli import main
from model.diagnose import decoder_hits, judged_rows

pytestmark = pytest.mark.usefixtures("one_thread")
SEP = 0


def test_decoder_hits_count_each_word_right_at_its_position():
    # "push red car" as symbols: push = 1 2, red = 3, car = 4 5 (SEP between words)
    target = np.array([[1, 2, SEP, 3, SEP, 4, 5, -1],
                       [1, 2, SEP, 3, SEP, 4, 5, -1],
                       [1, 2, SEP, 3, SEP, 4, 5, -1]])
    predicted = np.array([[1, 2, SEP, 3, SEP, 4, 5, 9],    # all right (after the end: not scored)
                          [1, 7, SEP, 3, SEP, 4, 6, 0],    # verb and noun wrong, colour right
                          [1, 2, SEP, 3, SEP, 4, 5, 0]])
    words = [["push", "red", "car"]] * 3
    hits = decoder_hits(predicted, target, words, np.array(["red", "red", ""]), SEP, ())
    assert hits["action"].tolist() == [True, False, True]
    assert hits["colour"].tolist() == [True, True, False]  # no colour word named: never a hit
    assert hits["noun"].tolist() == [True, False, True]
    assert hits["object"].tolist() == [True, False, True]


def test_word_slot_hits_compare_each_word_said_with_the_targets_word_in_that_slot():
    # "lift light green apple" said as "lift heavy green apple": light = 3 4, heavy = 6 7 8
    END = 9
    target = np.array([[1, SEP, 3, 4, SEP, 5, SEP, 2, 2, END, -1, -1]])
    predicted = np.array([[1, SEP, 6, 7, 8, SEP, 5, SEP, 2, 2, END, 5]])
    words, colours = [["lift", "light", "green", "apple"]], np.array(["green"])
    at_position = decoder_hits(predicted, target, words, colours, SEP, (END,))
    by_slot = decoder_hits(predicted, target, words, colours, SEP, (END,), by_slot=True)
    assert at_position["colour"].tolist() == [False] and at_position["noun"].tolist() == [False]
    assert by_slot["action"].tolist() == [True]
    assert by_slot["colour"].tolist() == [True] and by_slot["noun"].tolist() == [True]
    assert by_slot["object"].tolist() == [False]  # "heavy" is not "light"
    short = np.array([[1, SEP, 3, 4, END, 0, 0, 0, 0, 0, 0, 0]])  # stops after two words
    assert not decoder_hits(short, target, words, colours, SEP, (END,), by_slot=True)["colour"][0]


def test_noun_first_slots_count_in_the_order_said():
    # "lift light green apple" said noun first as "lift apple green" (put back: "lift green apple")
    END = 9
    target = np.array([[1, SEP, 3, 4, SEP, 5, SEP, 2, 2, END, -1, -1]])
    predicted = np.array([[1, SEP, 5, SEP, 2, 2, END, 0, 0, 0, 0, 0]])
    words, colours = [["lift", "light", "green", "apple"]], np.array(["green"])
    from_front = decoder_hits(predicted, target, words, colours, SEP, (END,), by_slot=True)
    said_order = decoder_hits(predicted, target, words, colours, SEP, (END,), by_slot=True, noun_first=True)
    assert not from_front["noun"][0] and not from_front["colour"][0]
    assert said_order["action"][0] and said_order["noun"][0] and said_order["colour"][0]
    assert not said_order["object"][0]  # "light" was not said


def test_only_test_values_seen_in_training_are_judged():
    values = np.array(["red", "blue", "", "red", "green", "blue", ""])
    fit, rows = judged_rows(values, np.array([0, 1, 2]), np.array([3, 4, 5, 6]))
    assert fit.tolist() == [0, 1] and rows.tolist() == [3, 5]  # green unseen, '' has no value


@pytest.fixture(scope="module")
def run(synthetic_run):
    return synthetic_run


def test_the_decoder_stage_is_the_runs_own_test_result(run, capsys):
    assert main(["diagnose", str(run)]) == 0
    printed = capsys.readouterr().out
    result = json.loads((run / "diagnosis.json").read_text())
    results = json.loads((run / "results.json").read_text())
    splits = json.loads((run / "splits.json").read_text())
    assert (run / "diagnosis.md").read_text() == printed.split("written:")[0]
    for k, figures in enumerate(result["per_split"]):
        # every action occurs in training: the decoder's action figure is the run's verb accuracy
        assert figures["action"]["rows"] == len(splits[k]["test"])
        assert figures["action"]["decoder"] == pytest.approx(100.0 * results["per_split"][k]["verb_accuracy"])
        for prop, cell in figures.items():
            if cell["rows"]:
                assert all(0.0 <= cell[s] <= 100.0 for s in ("inputs", "encoders", "cell assembly", "decoder",
                                                             "decoder, word slots"))
    assert "| action |" in printed and "cell assembly" in printed


def test_a_run_that_has_not_finished_is_one_error_line(tmp_path, capsys):
    (tmp_path / "half").mkdir()
    assert main(["diagnose", str(tmp_path / "half")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a finished run" in err[0]
    assert not (tmp_path / "half" / "diagnosis.md").exists()
