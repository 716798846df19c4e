"""Where a finished run loses what its test rows need (``python -m model diagnose RUN``).

For every split of a run, each property of a test row (the action, the object's colour word,
its noun, the whole object) is read at four stages of the model, always trained on the
split's training rows and judged on its test rows:

- ``inputs``: a linear probe (:func:`model.probe.probe_features`' classifier) of the pooled
  input streams (the mean and standard deviation of every dimension over the real steps);
- ``encoders``: the same probe of the encoder contexts (the Csc states of every modality's
  encoder at its sequence's end, concatenated);
- ``cell assembly``: the same probe of the decoder's initial Csc state;
- ``decoder``: the run's own output, the word of that property produced entirely right at its
  position (the verb, the colour word, the noun, every object word), as ``model.metrics``
  counts words;
- ``decoder, word slots``: the same words, each compared with the word the decoder said in
  its slot (its k-th word, between separators), wherever it begins: "heavy green apple" said
  for "light green apple" has the colour and the noun right, though a word of another length
  before them moves them off their positions.

Only test rows whose value occurs among the split's training rows count at every stage (a
linear probe cannot name a class it never saw; a new object's *name* is such a class, its
colour and noun are not). A property that falls from one stage to the next is lost there:
under ``--holdout object`` the inputs carry a new object's colour and noun far better than the
decoder names them, which says what stops compositional naming.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from collect.packed import PackedSet
from model.data import TensorCorpus, pad_rows
from model.metrics import mean_se, word_spans
from model.probe import pooled, probe_features
from model.protocol import finished_run, load_member
from model.targets import reverse_object_words, spoken_words, target_sequences

STAGES: tuple[str, ...] = ("inputs", "encoders", "cell assembly", "decoder", "decoder, word slots")
PROPERTIES: tuple[str, ...] = ("action", "colour", "noun", "object")


def row_properties(packed: PackedSet) -> dict[str, np.ndarray]:
    """Per row: the action performed, the colour word ('' where the label names none), the noun (the label's last
    word) and the object's words (the label after its verb)."""
    labels = [str(x).split() for x in packed.labels]
    colours = [str(c) if str(c) in w[1:] else "" for c, w in zip(packed.object_color, labels)]
    return {"action": packed.action.astype(str),
            "colour": np.asarray(colours),
            "noun": np.asarray([w[-1] if len(w) > 1 else "" for w in labels]),
            "object": np.asarray([" ".join(w[1:]) for w in labels])}


def judged_rows(values: np.ndarray, train: np.ndarray, test: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(training rows with a value, test rows whose value occurs among them); '' = no value."""
    fit = train[values[train] != ""]
    known = np.unique(values[fit])
    return fit, test[(values[test] != "") & np.isin(values[test], known)]


def decoder_hits(predicted: np.ndarray, target: np.ndarray, label_words: list[list[str]],
                 colours: np.ndarray, separator: int | None, ignored: tuple[int, ...],
                 by_slot: bool = False, noun_first: bool = False) -> dict[str, np.ndarray]:
    """Per row and property: the word (or words) produced entirely right at its position, or
    with ``by_slot`` the k-th word said equal to the target's k-th word (phonetic coding);
    ``noun_first``: rows in the label's order from a decoder that said them noun first, their
    slots counted in the order said.

    ``label_words`` are the rows' label words; a row whose word count differs from its
    target's word spans (cannot happen with the project's codings) counts as wrong."""
    n = len(target)
    hits = {p: np.zeros(n, dtype=bool) for p in PROPERTIES}
    for row, spans in enumerate(word_spans(target, separator, ignored)):
        words = label_words[row]
        if len(spans) != len(words) or not spans:
            continue
        if by_slot:
            wanted = [tuple(int(s) for s in target[row, a:b]) for a, b in spans]
            if noun_first:  # in the order said, then back to the label's
                said = spoken_words(reverse_object_words(predicted[row], separator, ignored), separator, ignored)
                right = [k < len(said) and said[k] == w for k, w in enumerate(wanted[:1] + wanted[:0:-1])]
                right = right[:1] + right[:0:-1]
            else:
                said = spoken_words(predicted[row], separator, ignored)
                right = [k < len(said) and said[k] == w for k, w in enumerate(wanted)]
        else:
            right = [bool(np.all(predicted[row, a:b] == target[row, a:b])) for a, b in spans]
        hits["action"][row] = right[0]
        hits["noun"][row] = len(right) > 1 and right[-1]
        hits["object"][row] = len(right) > 1 and all(right[1:])
        colour = str(colours[row])
        hits["colour"][row] = bool(colour) and any(r for w, r in zip(words[1:], right[1:]) if w == colour)
    return hits


def _stage_features(model, packed: PackedSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Encoder contexts [N, M * csc], cell assembly [N, csc] and the decoder's IO states."""
    modalities = tuple(model.config.modalities)
    corpus = TensorCorpus(packed, modalities, np.zeros((packed.n_pairs, 1), dtype=np.int64))
    contexts, assembly, io = [], [], []
    for start in range(0, packed.n_pairs, 60):
        rows = np.arange(start, min(packed.n_pairs, start + 60))
        index, weights = pad_rows([rows])
        batch = corpus.batch(index, weights)
        with torch.no_grad():
            out = model(batch.streams, batch.lengths, int(model.config.output_steps))
        contexts.append(out.csc_in[0].permute(1, 0, 2).reshape(len(rows), -1).numpy())
        assembly.append(out.csc_out[0].numpy())
        io.append(out.io[0])
    return np.concatenate(contexts), np.concatenate(assembly), torch.cat(io)


def diagnose_run(run_dir: str | Path, corpus: str | Path | None = None) -> dict:
    """Per split and on average, each property's accuracy at each stage (see the module
    docstring); ``corpus`` defaults to the run's own (its splits index its rows)."""
    run_dir = Path(run_dir)
    config, packed, splits = finished_run(run_dir, corpus)
    corpus = Path(corpus or config.corpus)
    props = row_properties(packed)
    words = [str(x).split() for x in packed.labels]
    inputs = np.concatenate([pooled(packed, m) for m in config.model.modalities], axis=1)
    targets = None  # the run's coding is shared by its splits
    per_split = []
    for k, split in enumerate(splits):
        model, coding = load_member(run_dir, k)
        targets = target_sequences(coding, packed) if targets is None else targets
        contexts, assembly, io = _stage_features(model, packed)
        train, test = np.asarray(split["train"]), np.asarray(split["test"])
        predicted = coding.predict(io[torch.from_numpy(test)]).numpy()
        target = targets[test][:, :predicted.shape[1]]
        hit_args = (predicted, target, [words[i] for i in test], props["colour"][test],
                    coding.separator, coding.ignored)
        hits = decoder_hits(*hit_args)
        slot_hits = (decoder_hits(*hit_args, by_slot=True, noun_first=coding.word_order == "noun-first")
                     if coding.separator is not None else None)
        figures = {}
        for prop in PROPERTIES:
            y = props[prop]
            fit, rows = judged_rows(y, train, test)
            cell = {"rows": int(len(rows))}
            if len(rows):
                folds = [(fit, rows)]
                for stage, x in (("inputs", inputs), ("encoders", contexts), ("cell assembly", assembly)):
                    accuracy, chance = probe_features(x, y, folds)
                    cell[stage] = 100.0 * accuracy
                judged = np.isin(test, rows)
                cell["decoder"] = 100.0 * float(hits[prop][judged].mean())
                if slot_hits is not None:
                    cell["decoder, word slots"] = 100.0 * float(slot_hits[prop][judged].mean())
                cell["chance"] = 100.0 * chance  # the same folds at every stage
            figures[prop] = cell
        per_split.append(figures)
    summary = {}
    for prop in PROPERTIES:
        summary[prop] = {"rows": int(sum(s[prop]["rows"] for s in per_split))}
        for stage in STAGES + ("chance",):
            values = [s[prop][stage] for s in per_split if stage in s[prop]]
            summary[prop][stage] = list(mean_se(values)) if values else [math.nan, math.nan]
    return {"run": str(run_dir), "corpus": str(corpus), "holdout": config.holdout,
            "splits": len(splits), "per_split": per_split, "summary": summary}


def diagnose_markdown(result: dict) -> str:
    """Rows: properties; columns: the stages and chance; cells: mean ± SE % over the splits."""
    lines = [f"Where {result['run']} (holdout {result['holdout']}, {result['splits']} splits) loses "
             f"its test rows' properties: accuracy % (mean ± SE over splits) on test rows whose "
             f"value occurs in training", "",
             "| property | test rows | " + " | ".join(STAGES) + " | chance |",
             "|---|---|" + "---|" * (len(STAGES) + 1)]
    for prop in PROPERTIES:
        cell = result["summary"][prop]
        if not cell["rows"]:
            lines.append(f"| {prop} | 0 (none seen in training) |" + " |" * (len(STAGES) + 1))
            continue
        values = []
        for stage in STAGES + ("chance",):
            mean, se = cell[stage]
            values.append(f"{mean:.1f}" + (f" ± {se:.1f}" if not math.isnan(se) else ""))
        lines.append(f"| {prop} | {cell['rows']} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"
