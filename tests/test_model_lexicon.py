"""Lexicon decoding: the decoder's words read as the training vocabulary's (model/lexicon.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from model.cli import main
from model.lexicon import Lexicon, choose_words, lexicon_predict, training_lexicon
from model.targets import phonetic_coding, spoken_words, target_sequences

pytestmark = pytest.mark.usefixtures("one_thread")
SEP, END, D, STEPS = 0, 9, 10, 8


def fixed_log_probs(favoured: list[dict[int, float]]):
    """A decoder that ignores what it hears: position p gives ``favoured[p]`` (symbol ->
    probability, the rest shared evenly)."""
    table = np.zeros((STEPS, D))
    for p in range(STEPS):
        spec = favoured[p] if p < len(favoured) else {END: 0.9}
        rest = (1.0 - sum(spec.values())) / (D - len(spec))
        table[p] = [spec.get(s, rest) for s in range(D)]
    logp = np.log(table)
    return lambda teacher: np.broadcast_to(logp, teacher.shape + (D,)).copy()


def test_a_labels_words_are_the_runs_between_separators():
    coding = phonetic_coding()
    sep, end = coding.separator, coding.symbols.index(".")
    row = np.array([3, 4, sep, 5, end, -1, -1])
    assert spoken_words(row, sep, coding.ignored) == [(3, 4), (5,)]
    targets = np.array([[3, 4, sep, 5, end, -1], [6, sep, 7, 8, end, -1]])
    lexicon = training_lexicon(targets, np.array([0]), coding)
    assert lexicon.words == ((3, 4), (5,)) and (6,) not in lexicon.words  # row 1 is not training
    assert (lexicon.separator, lexicon.end) == (sep, end)


def test_a_non_word_is_read_as_the_known_word_the_decoder_scores_highest():
    # argmax spells 1 7 . (no such word); of the known words 1 2 scores highest
    log_probs = fixed_log_probs([{1: 0.9}, {7: 0.4, 2: 0.35, 3: 0.1}, {END: 0.9}])
    lexicon = Lexicon(((1, 2), (1, 3), (4,)), SEP, END)
    said = choose_words(log_probs, 2, lexicon, STEPS)
    assert said.tolist() == [[1, 2, END] + [-1] * 5] * 2


def test_an_utterance_continues_where_the_separator_outscores_the_end():
    log_probs = fixed_log_probs([{4: 0.9}, {SEP: 0.6, END: 0.3}, {1: 0.8}, {2: 0.8}, {END: 0.9}])
    lexicon = Lexicon(((1, 2), (4,)), SEP, END)
    assert choose_words(log_probs, 1, lexicon, STEPS).tolist() == [[4, SEP, 1, 2, END, -1, -1, -1]]


def test_each_word_is_scored_with_the_words_chosen_before_it():
    """A decoder that hears its teacher: after a separator it favours the previous word's
    symbol + 1. Scored without the chosen first word, the second would be 1 again."""
    def log_probs(teacher: np.ndarray) -> np.ndarray:
        out = np.full(teacher.shape + (D,), np.log(0.01))
        out[:, :, 0, 1] = np.log(0.9)
        for index in np.ndindex(teacher.shape[:2]):
            row = teacher[index]
            for p in range(1, STEPS):
                favoured = row[p - 2] + 1 if p >= 2 and row[p - 1] == SEP else (SEP if row[p - 1] == 1 else END)
                out[index + (p, int(favoured) % D)] = np.log(0.9)
        return out

    lexicon = Lexicon(((1,), (2,), (3,)), SEP, END)
    assert choose_words(log_probs, 1, lexicon, STEPS).tolist()[0][:4] == [1, SEP, 2, END]


@pytest.fixture(scope="module")
def run(synthetic_run):
    assert (synthetic_run / "lexicon.json").is_file()
    assert "test, read lexicon" in (synthetic_run / "train.log").read_text()
    return synthetic_run


def test_the_argmax_reading_is_the_runs_test_result_and_the_lexicon_says_only_training_words(run, capsys):
    from collect.packed import load_packed
    from model.config import TrainConfig
    from model.data import TensorCorpus, pad_rows
    from model.protocol import METRICS, load_member

    assert main(["lexicon", str(run)]) == 0
    assert "lexicon " in capsys.readouterr().out
    result = json.loads((run / "lexicon.json").read_text())
    results = json.loads((run / "results.json").read_text())
    for k, split in enumerate(result["per_split"]):
        for m in METRICS:
            assert split["argmax"][m] == pytest.approx(results["per_split"][k][m], nan_ok=True)
    packed = load_packed(TrainConfig.load(run / "config.json").corpus)
    splits = json.loads((run / "splits.json").read_text())
    model, coding = load_member(run, 0)
    targets = target_sequences(coding, packed)
    lexicon = training_lexicon(targets, np.asarray(splits[0]["train"]), coding)
    test = np.asarray(splits[0]["test"])
    batch = TensorCorpus(packed, tuple(model.config.modalities),
                         np.zeros((packed.n_pairs, 1), dtype=np.int64)).batch(*pad_rows([test]))
    out = model(batch.streams, batch.lengths, int(model.config.output_steps))
    said = lexicon_predict(model, out.csc_out[:, :len(test)].detach(), lexicon, coding,
                           int(model.config.output_steps))
    words = [w for row in said for w in spoken_words(row, coding.separator, coding.ignored)]
    assert words and set(words) <= set(lexicon.words)


def test_a_run_that_has_not_finished_is_one_error_line(tmp_path, capsys):
    (tmp_path / "half").mkdir()
    assert main(["lexicon", str(tmp_path / "half")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a finished run" in err[0]
    assert not (tmp_path / "half" / "lexicon.json").exists()
