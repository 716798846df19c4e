"""The paper's Tables 1 and 2 as Markdown and CSV: test accuracy (%) as mean ± standard error.

A cell holds the test accuracy of one protocol (mean over the splits ± standard error, or
over the draws where each cell was trained several times): phoneme accuracy for the
phonetic representation, word accuracy for word embeddings. Cells that were not run read
``–``. A cell whose mean differs from the table's best by no more than the spread between
draws is marked ``≈``: the draws do not tell it from the best. With draws that spread is the
range of the draws' means (the larger of the two cells'); where a cell was trained once, it
is two standard errors of the difference of the two means over their splits, since draws
of one protocol differ by what their splits' test samples say (docs/results.md: the three
draws of ``make train``'s protocol, one-way ANOVA of their splits p = 0.11).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

MISSING = "–"
TIE = " ≈"
TIE_NOTE = ("≈: within the spread between draws of the best cell (the range of the draws' means; "
            "where a cell was trained once, two standard errors of the difference over the "
            "splits): the draws do not tell the two apart.")


def format_mean_se(mean: float, se: float, digits: int = 3) -> str:
    """``43.327 ± 1.025``; ``43.327 ± n/a`` for a single run; ``–`` when not run."""
    if mean is None or math.isnan(mean):
        return MISSING
    spread = "n/a" if se is None or math.isnan(se) else f"{se:.{digits}f}"
    return f"{mean:.{digits}f} ± {spread}"


@dataclass(frozen=True)
class Cell:
    """One table entry: its row and column keys and the accuracy summary (percent)."""

    row: str
    column: str
    mean: float
    se: float
    n: int
    metric: str
    spread: float = float("nan")  # range of the draws' means; NaN for a single draw


def tie_margin(best: Cell, other: Cell) -> float:
    """How far ``other`` may lie below ``best`` and still be within the spread between draws:
    the larger of the two cells' ranges of draw means, or, where either was trained once
    (its spread NaN, its SE over its splits), at least two standard errors of the difference."""
    spreads = [c.spread for c in (best, other) if not math.isnan(c.spread)]
    if len(spreads) < 2:
        spreads.append(2.0 * math.hypot(best.se, other.se))
    return max(spreads)


def within_spread(cells: dict) -> set:
    """Keys of the cells (other than the best) whose mean differs from the best cell's by no
    more than :func:`tie_margin` of the two."""
    ran = {k: c for k, c in cells.items() if c is not None and not math.isnan(c.mean)}
    if not ran:
        return set()
    best_key = max(ran, key=lambda k: ran[k].mean)
    best = ran[best_key]
    return {k for k, c in ran.items() if k != best_key and best.mean - c.mean <= tie_margin(best, c)}


MODEL_ROWS: dict[str, str] = {"ctrnn": "Baseline CTRNNs", "mtrnn": "Optimized MTRNNs",
                              "amtrnn": "AMTRNNs"}
REPRESENTATION_NAMES: dict[str, str] = {"phonetic": "Phonetic", "word": "Word embedding"}
TABLE2_BLOCKS: tuple[tuple[str, ...], ...] = (("au,sm,vi", "au,sm", "au,vi", "sm,vi"),
                                              ("au", "sm", "vi"))


def data_name(corpus: str, teacher: bool) -> str:
    """Row/column label of a data variant, after the paper's "EMILv1 (+ Teacher) data"."""
    return f"{corpus} + Teacher data" if teacher else f"{corpus} data"


def combo_name(modalities: str) -> str:
    return " + ".join(modalities.split(","))


def _value(cells: dict, key, ties: frozenset = frozenset()) -> str:
    cell = cells.get(key)
    return MISSING if cell is None else format_mean_se(cell.mean, cell.se) + (TIE if key in ties else "")


def table1_markdown(corpus: str, cells: dict[tuple[str, str, str], Cell]) -> str:
    """Table 1: rows = model variants; columns = (data variant) x (representation).

    ``cells`` is keyed by (variant, data label, representation).
    """
    datas = [data_name(corpus, False), data_name(corpus, True)]
    reps = list(REPRESENTATION_NAMES)
    lines = ["TABLE 1 | Test accuracy (%) for different CTRNN architectures on phonetic vs. "
             "word representation.", "",
             "| Model characteristic | " + " | | ".join(datas) + " | |",
             "|---|---|---|---|---|",
             "| | " + " | ".join(REPRESENTATION_NAMES[r] for _ in datas for r in reps) + " |"]
    ties = frozenset(within_spread(cells))
    for variant, label in MODEL_ROWS.items():
        values = [_value(cells, (variant, d, r), ties) for d in datas for r in reps]
        lines.append(f"| {label} | " + " | ".join(values) + " |")
    if ties:
        lines += ["", TIE_NOTE]
    return "\n".join(lines) + "\n"


def table2_markdown(corpus: str, cells: dict[tuple[str, str], Cell]) -> str:
    """Table 2: the AMTRNN on restricted sensory input; ``cells`` keyed (data label, combo)."""
    datas = [data_name(corpus, False), data_name(corpus, True)]
    ties = frozenset(within_spread(cells))
    lines = ["TABLE 2 | Test accuracy (%) for training on restricted sensory input.", ""]
    for k, block in enumerate(TABLE2_BLOCKS):
        header = ["Sensory input"] + [combo_name(c) for c in block]
        header += [""] * (len(TABLE2_BLOCKS[0]) - len(block))
        if k == 0:
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + " --- |" * len(header))
        else:
            lines.append("| " + " | ".join(f"**{h}**" if h else "" for h in header) + " |")
        for d in datas:
            values = [_value(cells, (d, c), ties) for c in block]
            values += [""] * (len(TABLE2_BLOCKS[0]) - len(block))
            lines.append(f"| {d} | " + " | ".join(values) + " |")
    if ties:
        lines += ["", TIE_NOTE]
    return "\n".join(lines) + "\n"


DETAIL_METRICS: dict[str, str] = {
    "symbol_accuracy": "phoneme", "verb_accuracy": "verb", "object_accuracy": "object words",
    "word_accuracy": "all words", "exact_match": "exact match"}


def details_markdown(summaries: dict[str, dict[str, tuple[float, float]]],
                     ceilings_text: str = "") -> str:
    """Per cell (keyed by its name), every metric's mean ± SE (%): the verb and object-word
    slots beside phoneme accuracy, so a reader sees whether the objects were grounded."""
    lines = ["Per-slot test metrics (%): verb = the first word, object words = the words after it "
             "(each correct when every phoneme is).", "",
             "| cell | " + " | ".join(DETAIL_METRICS.values()) + " |",
             "|---|" + "---|" * len(DETAIL_METRICS)]
    for name, summary in summaries.items():
        values = [format_mean_se(*summary[m]) if m in summary else MISSING for m in DETAIL_METRICS]
        lines.append(f"| {name} | " + " | ".join(values) + " |")
    if ceilings_text:
        lines += ["", ceilings_text]
    return "\n".join(lines) + "\n"


def cells_csv(cells: list[Cell]) -> str:
    """All cells as CSV: row, column, metric, mean, se, n, formatted."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["row", "column", "metric", "mean", "se", "n", "formatted"])
    for c in cells:
        writer.writerow([c.row, c.column, c.metric, f"{c.mean:.6f}",
                         "" if math.isnan(c.se) else f"{c.se:.6f}", c.n,
                         format_mean_se(c.mean, c.se)])
    return out.getvalue()
