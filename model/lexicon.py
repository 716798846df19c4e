"""Lexicon decoding: the decoder's utterance read as words of the training vocabulary.

The paper reads the phonetic decoder by argmax, one phoneme at a time, so a row can spell a
non-word ("lift P L AH" for "lift purple duck"). The word representation already snaps each
output to the nearest word of its vocabulary; this is the same for phonemes. Word by word,
left to right, the decoder's words are the training labels' words: in each place the word
(followed by a word separator or by the utterance's end) to which the decoder gives the
highest log-probability there, each candidate scored by teacher forcing (the decoder run
with the words chosen so far and the candidate), so it is exact for every decoder variant
(output feedback and word slots hear the chosen words). Greedy over words: a word once
chosen stays. The lexicon holds only words of the split's training labels, so a test word
that training never said cannot be said.

``python -m model lexicon RUN`` reads every split's best model on its test rows both ways
and writes ``lexicon.json`` (per split and mean ± SE over the splits, the metrics of
``model.protocol.METRICS`` for ``argmax``, the run's own test result, and ``lexicon``).
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from model.checkpoint import atomic_write_text
from model.data import TensorCorpus, pad_rows
from model.errors import ModelError
from model.grounding import WORD_SLOTS, GroundingModel
from model.metrics import evaluate, mean_se
from model.protocol import METRICS, finished_run, load_member
from model.targets import OutputCoding, spoken_words, target_sequences

READOUTS: tuple[str, ...] = ("argmax", "lexicon")
END_SYMBOL = "."  # the phonetic labels' last symbol (model.targets.PHONEME_INVENTORY)


@dataclass(frozen=True)
class Lexicon:
    """The words a decoder may say (phoneme index sequences) and the symbols around them."""

    words: tuple[tuple[int, ...], ...]
    separator: int  # between words
    end: int  # after the last word


def training_lexicon(targets: np.ndarray, rows: np.ndarray, coding: OutputCoding) -> Lexicon:
    """Every word of the labels of ``rows`` (a split's training rows) of ``targets`` [N, S]."""
    if coding.representation != "phonetic" or coding.separator is None:
        raise ModelError("lexicon decoding reads phonemes; the word representation already "
                         "says only words of its vocabulary")
    words = sorted({w for i in rows for w in spoken_words(targets[i], coding.separator, coding.ignored)})
    return Lexicon(tuple(words), coding.separator, coding.symbols.index(END_SYMBOL))


def choose_words(log_probs: Callable[[np.ndarray], np.ndarray], rows: int, lexicon: Lexicon,
                 steps: int, max_words: int = WORD_SLOTS) -> np.ndarray:
    """Symbol sequences [rows, steps] (-1 after the utterance) in the order the decoder says
    them, chosen word by word. ``log_probs(teacher)`` maps teacher sequences [rows, C, steps]
    (-1 padded) to the decoder's log-probabilities [rows, C, steps, symbols] under them."""
    candidates = [w + (t,) for w in lexicon.words for t in (lexicon.separator, lexicon.end)]
    width = max(len(c) for c in candidates)
    symbols = np.array([c + (0,) * (width - len(c)) for c in candidates])  # [C, width]
    real = np.array([[j < len(c) for j in range(width)] for c in candidates])
    ends = np.array([c[-1] == lexicon.end for c in candidates])
    said = np.full((rows, steps), -1, dtype=np.int64)
    length = np.zeros(rows, dtype=np.int64)
    done = np.zeros(rows, dtype=bool)
    for place in range(max_words):
        teacher = np.full((rows, len(candidates), steps), -1, dtype=np.int64)
        teacher[:] = said[:, None, :]
        for c, cand in enumerate(candidates):
            for b in range(rows):
                stop = min(steps, length[b] + len(cand))
                teacher[b, c, length[b]:stop] = cand[:stop - length[b]]
        logp = log_probs(teacher)  # [rows, C, steps, D]
        position = np.minimum(length[:, None] + np.arange(width)[None, :], steps - 1)  # [rows, width]
        picked = logp[np.arange(rows)[:, None, None], np.arange(len(candidates))[None, :, None],
                      position[:, None, :], symbols[None, :, :]]  # [rows, C, width]
        score = np.where(real[None], picked, 0.0).sum(-1)  # [rows, C]
        fits = length[:, None] + real.sum(1)[None, :] <= steps
        allowed = fits & (ends[None, :] if place == max_words - 1 else True)
        score = np.where(allowed, score, -np.inf)
        for b in np.flatnonzero(~done):
            if not np.isfinite(score[b]).any():
                done[b] = True
                continue
            cand = candidates[int(np.argmax(score[b]))]
            said[b, length[b]:length[b] + len(cand)] = cand
            length[b] += len(cand)
            done[b] = cand[-1] == lexicon.end
        if done.all():
            break
    return said


def lexicon_predict(model: GroundingModel, csc_out: torch.Tensor, lexicon: Lexicon,
                    coding: OutputCoding, steps: int) -> np.ndarray:
    """One member's lexicon reading [B, steps] of its cell-assembly states ``csc_out``
    [1, B, csc], in the label's word order (as ``coding.predict`` gives the argmax one)."""
    if csc_out.shape[0] != 1:
        raise ModelError(f"lexicon decoding reads one member at a time, not {csc_out.shape[0]}")
    rows = csc_out.shape[1]

    def log_probs(teacher: np.ndarray) -> np.ndarray:
        count = teacher.shape[1]
        with torch.no_grad():
            io = model.decode(csc_out.repeat_interleave(count, dim=1), steps,
                              teacher=torch.from_numpy(teacher.reshape(1, rows * count, steps)))
        return torch.log_softmax(io[0], -1).reshape(rows, count, steps, -1).numpy()

    said = choose_words(log_probs, rows, lexicon, steps)
    return coding.spoken(torch.from_numpy(said)).numpy()


def lexicon_run(run_dir: str | Path, corpus: str | Path | None = None) -> dict:
    """Every split's best model on its test rows, read by argmax and through its training
    lexicon: per split and mean ± SE (percent) of each metric (see the module docstring)."""
    run_dir = Path(run_dir)
    config, packed, splits = finished_run(run_dir, corpus)
    if config.model.representation != "phonetic":
        raise ModelError(f"{run_dir}: a {config.model.representation} run; lexicon decoding "
                         "reads phonemes (the word representation already says only known words)")
    per_split: list[dict[str, dict[str, float]]] = []
    targets = None
    corpus_rows = TensorCorpus(packed, tuple(config.model.modalities),
                               np.zeros((packed.n_pairs, 1), dtype=np.int64))
    for k, split in enumerate(splits):
        model, coding = load_member(run_dir, k)
        model.eval()
        targets = target_sequences(coding, packed) if targets is None else targets
        test = np.asarray(split["test"])
        lexicon = training_lexicon(targets, np.asarray(split["train"]), coding)
        steps = int(model.config.output_steps)
        index, weights = pad_rows([test])
        batch = corpus_rows.batch(index, weights)
        with torch.no_grad():
            out = model(batch.streams, batch.lengths, steps)
        n = len(test)
        target = targets[test][:, :steps]
        readings = {"argmax": coding.predict(out.io[0, :n]).numpy(),
                    "lexicon": lexicon_predict(model, out.csc_out[:, :n], lexicon, coding, steps)}
        per_split.append({name: evaluate(pred, target, coding.separator, coding.ignored)
                          for name, pred in readings.items()})
    summary = {name: {m: list(mean_se([100.0 * s[name][m] for s in per_split])) for m in METRICS}
               for name in READOUTS}
    return {"run": str(run_dir), "holdout": config.holdout, "splits": len(splits),
            "per_split": per_split, "summary_percent": summary}


def reading_figures(result: dict, name: str) -> str:
    """One reading's figures of a ``lexicon.json``: "phonemes 91.2 ± 1.0, verb ... % over N
    splits (holdout)"."""
    s = result["summary_percent"][name]
    figures = ", ".join(f"{label} {s[m][0]:.1f}" + ("" if math.isnan(s[m][1]) else f" ± {s[m][1]:.1f}")
                        for m, label in (("symbol_accuracy", "phonemes"), ("verb_accuracy", "verb"),
                                         ("object_accuracy", "object words"),
                                         ("exact_match", "exact match")))
    return f"{figures} % over {result['splits']} splits ({result['holdout']})"


def lexicon_lines(result: dict) -> list[str]:
    """The two readings' figures, one line each, for the terminal."""
    return [f"{name:8s} {reading_figures(result, name)}" for name in READOUTS]


def write_lexicon(run_dir: str | Path, corpus: str | Path | None = None) -> dict:
    """``lexicon_run`` of a finished run, written to ``RUNDIR/lexicon.json``; returned."""
    result = lexicon_run(run_dir, corpus)
    atomic_write_text(Path(run_dir) / "lexicon.json", json.dumps(result, indent=2) + "\n")
    return result


def stored_lexicon(run_dir: str | Path) -> dict:
    """A finished phonetic run's ``lexicon.json``, computed and written first where it is
    missing (a run finished before lexicon decoding existed)."""
    path = Path(run_dir) / "lexicon.json"
    return json.loads(path.read_text()) if path.is_file() else write_lexicon(run_dir)


def lexicon_summary(results: list[dict]) -> dict[str, tuple[float, float]]:
    """The lexicon reading's metrics (percent) over runs' ``lexicon.json`` contents: one run's
    mean ± SE over its splits, several runs' mean ± SE of their means (draws)."""
    if len(results) == 1:
        return {m: tuple(v) for m, v in results[0]["summary_percent"]["lexicon"].items()}
    return {m: mean_se([r["summary_percent"]["lexicon"][m][0] for r in results]) for m in METRICS}
