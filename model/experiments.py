"""The protocols behind the paper's Table 1 (model variants x representations x data) and
Table 2 (the AMTRNN on every subset of the input modalities).

Each cell is one :func:`model.protocol.train_run` in its own run directory under ``out``;
a finished cell is reused and an interrupted one resumes, so re-running the command after an
interruption continues where it stopped.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from model.checkpoint import atomic_write_text
from model.config import TrainConfig
from model.ctrnn import VARIANTS
from model.protocol import RunResult, train_run
from model.tables import (TABLE2_BLOCKS, Cell, cells_csv, data_name, table1_markdown,
                          table2_markdown)


def _run(config: TrainConfig, run_dir: Path, progress: bool) -> RunResult:
    return train_run(config, run_dir, resume=(run_dir / "config.json").is_file(), progress=progress)


def _cell(row: str, column: str, result: RunResult, metric: str) -> Cell:
    mean, se = result.summary[metric]
    return Cell(row, column, mean, se, len(result.per_split), metric)


def run_table1(base: TrainConfig, out: str | Path, teacher: bool = False,
               progress: bool = True) -> Path:
    """Train CTRNN, MTRNN and AMTRNN on the phonetic (and, with ``base.glove``, word)
    representation of the original (and, with ``teacher``, teacher) data; write
    ``table1.md`` and ``table1.csv`` in ``out``. Returns the Markdown path."""
    out = Path(out)
    corpus = Path(base.corpus).name
    representations = ["phonetic"] + (["word"] if base.glove else [])
    cells: dict = {}
    for flag in [False] + ([True] if teacher else []):
        for rep in representations:
            for variant in VARIANTS:
                model = replace(base.model, variant=variant, representation=rep,
                                loss="ce" if rep == "phonetic" else "mse")
                config = replace(base, teacher=flag, model=model)
                run_dir = out / f"{'teacher' if flag else 'original'}_{rep}_{variant}"
                result = _run(config, run_dir, progress)
                metric = "symbol_accuracy" if rep == "phonetic" else "word_accuracy"
                key = (variant, data_name(corpus, flag), rep)
                cells[key] = _cell(variant, f"{key[1]} / {rep}", result, metric)
    atomic_write_text(out / "table1.md", table1_markdown(corpus, cells))
    atomic_write_text(out / "table1.csv", cells_csv(list(cells.values())))
    return out / "table1.md"


def run_table2(base: TrainConfig, out: str | Path, teacher: bool = False,
               progress: bool = True) -> Path:
    """Train the phonetic AMTRNN on each of the 7 modality subsets; write ``table2.md/.csv``."""
    out = Path(out)
    corpus = Path(base.corpus).name
    cells: dict = {}
    for flag in [False] + ([True] if teacher else []):
        for combo in [c for block in TABLE2_BLOCKS for c in block]:
            model = replace(base.model, variant="amtrnn", representation="phonetic", loss="ce",
                            modalities=tuple(combo.split(",")))
            config = replace(base, teacher=flag, model=model)
            run_dir = out / f"{'teacher' if flag else 'original'}_{combo.replace(',', '+')}"
            result = _run(config, run_dir, progress)
            key = (data_name(corpus, flag), combo)
            cells[key] = _cell(key[0], combo, result, "symbol_accuracy")
    atomic_write_text(out / "table2.md", table2_markdown(corpus, cells))
    atomic_write_text(out / "table2.csv", cells_csv(list(cells.values())))
    return out / "table2.md"
