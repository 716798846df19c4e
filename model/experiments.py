"""The protocols behind the paper's Table 1 (model variants x representations x data) and
Table 2 (the AMTRNN on every subset of the input modalities).

Each cell is one :func:`model.protocol.train_run` in its own run directory under ``out``;
a finished cell is reused and an interrupted one resumes, so re-running the command after an
interruption continues where it stopped. With ``jobs`` > 1 the cells train in that many
worker processes at once, each with its own torch thread count (a cell's result does not
depend on which process trains it). With ``draws`` > 1 every cell is trained that many times
from other seeds (:mod:`model.draws`, in ``CELL/draw_DD/``): a cell then reads the mean over
its draws ± the standard error of the draws' means, and the details give both spreads.
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import torch

from collect.packed import load_packed
from model.ceilings import ceilings_line, label_ceilings
from model.checkpoint import atomic_write_text
from model.config import TrainConfig, context_for
from model.ctrnn import VARIANTS
from model.draws import aggregate, draw_config, draw_dir, seen_label_percent
from model.errors import ModelError
from model.lexicon import lexicon_summary, stored_lexicon
from model.protocol import RunResult, train_run
from model.splits import HOLDOUTS
from model.tables import (
    DETAIL_METRICS,
    TABLE2_BLOCKS,
    Cell,
    cells_csv,
    combo_name,
    data_name,
    details_markdown,
    format_mean_se,
    table1_markdown,
    table2_markdown,
)


def _run(config: TrainConfig, run_dir: Path, progress: bool) -> RunResult:
    return train_run(config, run_dir, resume=(run_dir / "config.json").is_file(), progress=progress)


def _worker_init(threads: int) -> None:
    torch.set_num_threads(threads)


def _run_ray(config: TrainConfig, run_dir: Path, threads: int) -> RunResult:
    """One cell as a Ray task (a Ray worker is reused: its thread count is set per task)."""
    _worker_init(threads)
    return _run(config, run_dir, False)


def _cell_line(done: int, total: int, run_dir: Path, result: RunResult) -> str:
    mean, se = result.summary["symbol_accuracy"]
    return f"[{done}/{total}] {run_dir.name}: phoneme accuracy {mean:.1f} ± {se:.1f} %"


def _run_cells_ray(jobs: list[tuple[TrainConfig, Path]], progress: bool, workers: int,
                   threads: int | None, address: str | None) -> list[RunResult]:
    """Every cell as one Ray task declaring ``threads`` CPUs (default 1), on the cluster at
    ``address`` or on a local one of ``workers`` x ``threads`` CPUs; a cell's failure stops
    the table (the finished cells are kept; a rerun resumes)."""
    from collect.ray_engine import RayUnavailable, TaskLost, cluster, run_tasks

    threads = threads or 1
    results: list[RunResult | None] = [None] * len(jobs)
    try:
        with cluster(address, workers * threads) as ray:
            tasks = run_tasks(ray, _run_ray, range(len(jobs)), lambda i: (*jobs[i], threads),
                              num_cpus=threads, window=len(jobs))
            for done, (i, result) in enumerate(tasks, 1):
                if isinstance(result, TaskLost):
                    raise ModelError(f"cell {jobs[i][1].name}: {result}; run the same command again to resume")
                results[i] = result
                if progress:
                    print(_cell_line(done, len(jobs), jobs[i][1], result), file=sys.stderr, flush=True)
    except RayUnavailable as exc:  # the cluster cannot be reached
        raise ModelError(str(exc)) from None
    return results  # type: ignore[return-value]


def run_cells(jobs: list[tuple[TrainConfig, Path]], progress: bool, workers: int,
               threads: int | None, engine: str = "local", address: str | None = None) -> list[RunResult]:
    """Train every (config, run directory) of ``jobs``: in this process when ``workers`` is 1,
    else in ``workers`` spawned processes with ``threads`` torch threads each (default: the
    cores shared out, at least 1); with ``engine`` "ray", as Ray tasks (``_run_cells_ray``).
    Progress then is one line per finished cell."""
    if workers < 1:
        raise ModelError(f"--jobs must be at least 1, got {workers}")
    if engine == "ray":
        return _run_cells_ray(jobs, progress, workers, threads, address)
    if workers == 1 or len(jobs) <= 1:
        return [_run(config, run_dir, progress) for config, run_dir in jobs]
    threads = threads or max(1, (os.cpu_count() or 1) // workers)
    results: list[RunResult | None] = [None] * len(jobs)
    context = multiprocessing.get_context("spawn")  # no fork of a process holding torch threads
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context,
                             initializer=_worker_init, initargs=(threads,)) as pool:
        futures = {pool.submit(_run, config, run_dir, False): i
                   for i, (config, run_dir) in enumerate(jobs)}
        try:
            for done, future in enumerate(as_completed(futures), 1):
                i = futures[future]
                results[i] = future.result()
                if progress:
                    print(_cell_line(done, len(jobs), jobs[i][1], results[i]), file=sys.stderr, flush=True)
        except BaseException:  # a failed cell: start no more (running ones finish; rerun resumes)
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return results  # type: ignore[return-value]


@dataclasses.dataclass
class _CellResult:
    """A cell's figures: one run's, or the mean over its draws (``n`` = splits or draws)."""

    summary: dict[str, tuple[float, float]]
    n: int
    ceilings: dict[str, float]
    draws: list[RunResult]


def _run_draws(cells: list[tuple[TrainConfig, Path]], draws: int, progress: bool, workers: int,
               threads: int | None, engine: str, address: str | None) -> list[_CellResult]:
    """Train every cell ``draws`` times (all draws of all cells share the workers)."""
    if draws < 1:
        raise ModelError(f"--draws must be at least 1, got {draws}")
    jobs = [(c, d) if draws == 1 else (draw_config(c, k), draw_dir(d, k))
            for c, d in cells for k in range(draws)]
    results = run_cells(jobs, progress, workers, threads, engine, address)
    out = []
    for i in range(len(cells)):
        runs = results[i * draws:(i + 1) * draws]
        if draws == 1:
            out.append(_CellResult(runs[0].summary, len(runs[0].per_split), runs[0].ceilings, runs))
        else:
            summary = {m: s.draws for m, s in aggregate(runs).items()}
            out.append(_CellResult(summary, draws, runs[0].ceilings, runs))
    return out


def _cell(row: str, column: str, result: _CellResult, metric: str) -> Cell:
    mean, se = result.summary[metric]
    means = [run.summary[metric][0] for run in result.draws]
    spread = max(means) - min(means) if len(means) > 1 else float("nan")
    return Cell(row, column, mean, se, result.n, metric, spread)


def _details(base: TrainConfig, names: list[str], configs: list[TrainConfig],
             results: list[_CellResult]) -> str:
    """The per-slot metrics of every cell and the label ceilings of the data they were
    trained on (the original set's, and the teacher set's where a cell used it), as Markdown.
    The ceilings are the ones each run stored; a run stored before they existed has them
    computed from the corpus."""
    ceilings: dict[bool, dict[str, float]] = {}
    for config, result in zip(configs, results):
        if result.ceilings:
            ceilings.setdefault(config.teacher, result.ceilings)
    lines = []
    for flag in sorted({c.teacher for c in configs}):  # the original set first
        found = ceilings.get(flag) or label_ceilings(load_packed(base.corpus, teacher=flag))
        lines.append(("teacher data: " if flag else "") + ceilings_line(found))
    seen = [run.seen_label_percent for r in results for run in r.draws]
    lines.append(f"hold-out protocol {base.holdout}: test labels seen verbatim in training "
                 f"{sum(seen) / len(seen):.1f} % (mean over the cells' splits)"
                 + (f"; each cell over {results[0].n} draws (mean ± SE of the draws' means)"
                    if len(results[0].draws) > 1 else ""))
    return "\n" + details_markdown({n: r.summary for n, r in zip(names, results)}, "\n\n".join(lines))


def run_table1(base: TrainConfig, out: str | Path, teacher: bool = False,
               progress: bool = True, jobs: int = 1, threads: int | None = None,
               engine: str = "local", ray_address: str | None = None, draws: int = 1) -> Path:
    """Train CTRNN, MTRNN and AMTRNN on the phonetic (and, with ``base.glove``, word)
    representation of the original (and, with ``teacher``, teacher) data; write
    ``table1.md`` and ``table1.csv`` in ``out``. Returns the Markdown path."""
    out = Path(out)
    corpus = Path(base.corpus).name
    representations = ["phonetic"] + (["word"] if base.glove else [])
    plan: list[tuple[tuple[str, str, str], TrainConfig, Path, str]] = []
    for flag in [False] + ([True] if teacher else []):
        for rep in representations:
            for variant in VARIANTS:
                model = replace(base.model, variant=variant, representation=rep,
                                loss="ce" if rep == "phonetic" else "mse",
                                decoder_context=context_for(rep, base.model.decoder_context))
                config = replace(base, teacher=flag, model=model)
                run_dir = out / f"{'teacher' if flag else 'original'}_{rep}_{variant}"
                metric = "symbol_accuracy" if rep == "phonetic" else "word_accuracy"
                plan.append(((variant, data_name(corpus, flag), rep), config, run_dir, metric))
    results = _run_draws([(c, d) for _, c, d, _ in plan], draws, progress, jobs, threads,
                         engine, ray_address)
    cells = {key: _cell(key[0], f"{key[1]} / {key[2]}", result, metric)
             for (key, _, _, metric), result in zip(plan, results)}
    details = _details(base, [d.name for _, _, d, _ in plan], [c for _, c, _, _ in plan], results)
    atomic_write_text(out / "table1.md", table1_markdown(corpus, cells) + details)
    atomic_write_text(out / "table1.csv", cells_csv(list(cells.values())))
    return out / "table1.md"


def run_table2(base: TrainConfig, out: str | Path, teacher: bool = False,
               progress: bool = True, jobs: int = 1, threads: int | None = None,
               engine: str = "local", ray_address: str | None = None, draws: int = 1) -> Path:
    """Train the phonetic AMTRNN on each of the 7 modality subsets; write ``table2.md/.csv``."""
    out = Path(out)
    corpus = Path(base.corpus).name
    plan = []
    for flag in [False] + ([True] if teacher else []):
        for combo in [c for block in TABLE2_BLOCKS for c in block]:
            model = replace(base.model, variant="amtrnn", representation="phonetic", loss="ce",
                            modalities=tuple(combo.split(",")))
            config = replace(base, teacher=flag, model=model)
            run_dir = out / f"{'teacher' if flag else 'original'}_{combo.replace(',', '+')}"
            plan.append(((data_name(corpus, flag), combo), config, run_dir))
    results = _run_draws([(c, d) for _, c, d in plan], draws, progress, jobs, threads,
                         engine, ray_address)
    cells = {key: _cell(key[0], key[1], result, "symbol_accuracy")
             for (key, _, _), result in zip(plan, results)}
    details = _details(base, [d.name for _, _, d in plan], [c for _, c, _ in plan], results)
    atomic_write_text(out / "table2.md", table2_markdown(corpus, cells) + details)
    atomic_write_text(out / "table2.csv", cells_csv(list(cells.values())))
    return out / "table2.md"


GENERALISATION_INPUTS: tuple[str, ...] = ("au,sm,vi", "vi", "au,sm")


def run_generalisation(base: TrainConfig, out: str | Path, progress: bool = True, jobs: int = 1,
                       threads: int | None = None, engine: str = "local",
                       ray_address: str | None = None, draws: int = 2,
                       holdouts: tuple[str, ...] = HOLDOUTS,
                       inputs: tuple[str, ...] = GENERALISATION_INPUTS) -> Path:
    """The phonetic AMTRNN on each input set under each hold-out protocol, ``draws`` times;
    write ``generalisation.md`` and ``generalisation.csv`` in ``out``."""
    out = Path(out)
    plan = []
    for holdout in holdouts:
        for combo in inputs:
            model = replace(base.model, variant="amtrnn", representation="phonetic", loss="ce",
                            modalities=tuple(combo.split(",")))
            config = replace(base, teacher=False, holdout=holdout, model=model)
            plan.append(((holdout, combo), config, out / f"{holdout}_{combo.replace(',', '+')}"))
    results = _run_draws([(c, d) for _, c, d in plan], draws, progress, jobs, threads,
                         engine, ray_address)
    rows = {key: result for (key, _, _), result in zip(plan, results)}
    ceilings = results[0].ceilings or label_ceilings(load_packed(base.corpus))
    lexicon = {key: lexicon_summary([stored_lexicon(run.run_dir) for run in result.draws])
               for key, result in rows.items()}
    text = generalisation_markdown(Path(base.corpus).name, rows, ceilings, lexicon)
    atomic_write_text(out / "generalisation.md", text)
    cells = [_cell(f"{h} / {combo}", m, r, m) for (h, combo), r in rows.items() for m in DETAIL_METRICS]
    atomic_write_text(out / "generalisation.csv", cells_csv(cells))
    return out / "generalisation.md"


LEXICON_METRICS: tuple[str, ...] = ("symbol_accuracy", "object_accuracy", "exact_match")


def generalisation_markdown(corpus: str, rows: dict[tuple[str, str], _CellResult],
                            ceilings: dict[str, float],
                            lexicon: dict[tuple[str, str], dict[str, tuple[float, float]]] | None = None) -> str:
    """One row per (hold-out protocol, inputs): every metric over the draws, the seen-label
    fraction and the lowest split; the label ceilings below; with ``lexicon`` (per row, the
    lexicon reading's metrics: model.lexicon.lexicon_summary) a second table of them."""
    n = max(len(r.draws) for r in rows.values())
    lines = [f"Generalisation on {corpus}: the AMTRNN under each hold-out protocol, test "
             f"metrics (%) over {n} draw{'s' if n > 1 else ''} (mean ± SE of the draws' means"
             + ("" if n > 1 else "; one draw: ± is over its splits") + ").", "",
             "| hold-out | inputs | " + " | ".join(DETAIL_METRICS.values())
             + " | seen labels | lowest split |", "|---|---|" + "---|" * (len(DETAIL_METRICS) + 2)]
    for (holdout, combo), result in rows.items():
        values = [format_mean_se(*result.summary[m]) for m in DETAIL_METRICS]
        seen = seen_label_percent(result.draws)
        lowest = min(100.0 * s["symbol_accuracy"] for run in result.draws for s in run.per_split)
        lines.append(f"| {holdout} | {combo_name(combo)} | " + " | ".join(values)
                     + f" | {seen:.1f} | {lowest:.1f} |")
    lines += ["", ceilings_line(ceilings)]
    if lexicon:
        lines += ["", "Read through the training vocabulary (`model lexicon`: each word the known "
                  "word the decoder scores highest), the same models:", "",
                  "| hold-out | inputs | " + " | ".join(DETAIL_METRICS[m] for m in LEXICON_METRICS) + " |",
                  "|---|---|" + "---|" * len(LEXICON_METRICS)]
        for (holdout, combo), figures in lexicon.items():
            lines.append(f"| {holdout} | {combo_name(combo)} | "
                         + " | ".join(format_mean_se(*figures[m]) for m in LEXICON_METRICS) + " |")
    return "\n".join(lines) + "\n"
