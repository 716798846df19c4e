"""Draws: the same protocol trained again from other seeds, and its result over the draws.

One run of the protocol (10 splits) is a draw of a chaotic process: the splits' test sets
and initialisations come from its seeds, and 0-3 of 10 splits may stall. A result holds
only if it holds across draws. Draw ``d`` of a run with seed ``s`` and ``n`` splits uses
seeds ``s + d n .. s + d n + n - 1`` (draw 0 is the single run), in ``OUT/draw_DD/``.

The summary of a metric gives both spreads: over the draws (mean of the draws' means, the
standard error of those means) and over all splits of all draws pooled (mean, standard
error), with each draw's mean and the lowest split; and whether the draws differ more than
their splits do: the standard error a draw's mean has from its splits alone (the spread of
the splits within a draw) and a one-way analysis of variance of the splits grouped by draw.
Draws whose means differ by a few of those standard errors are the same result: their test
samples differ, not their training.
"""
from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from model.checkpoint import atomic_write_text
from model.config import TrainConfig
from model.errors import ModelError
from model.metrics import mean_se
from model.protocol import METRICS, RunResult

DRAWS_FILE = "draws.json"


def draw_config(config: TrainConfig, draw: int) -> TrainConfig:
    """The configuration of draw ``draw`` (its seeds follow the previous draws' splits)."""
    return dataclasses.replace(config, seed=config.seed + draw * config.splits)


def draw_dir(out: Path, draw: int) -> Path:
    return Path(out) / f"draw_{draw:02d}"


@dataclass(frozen=True)
class MetricOverDraws:
    """One metric (percent): over the draws, over the pooled splits, per draw, the lowest split."""

    draws: tuple[float, float]
    splits: tuple[float, float]
    per_draw: list[float]
    lowest_split: float
    split_se: float = float("nan")  # a draw's mean's standard error from its splits alone
    anova: tuple[float, float] = (float("nan"), float("nan"))  # (F, p) of the splits by draw

    def to_dict(self) -> dict:
        return {"over_draws": {"mean": self.draws[0], "se": self.draws[1]},
                "over_splits": {"mean": self.splits[0], "se": self.splits[1]},
                "per_draw": self.per_draw, "lowest_split": self.lowest_split,
                "draw_se_from_splits": self.split_se,
                "draws_differ": {"F": self.anova[0], "p": self.anova[1]}}


def between_draws(groups: list[list[float]]) -> tuple[float, tuple[float, float]]:
    """How much the draws' means differ against their splits' spread: the standard error of
    a draw's mean from the splits within draws (pooled variance over the mean split count)
    and the one-way ANOVA (F, p) of the splits grouped by draw. NaN where it cannot be told:
    fewer than two draws, a draw with fewer than two splits, or no spread within the draws."""
    groups = [[v for v in g if not math.isnan(v)] for g in groups]
    if len(groups) < 2 or min(len(g) for g in groups) < 2:
        return float("nan"), (float("nan"), float("nan"))
    within = float(np.mean([np.var(g, ddof=1) for g in groups]))
    se = math.sqrt(within / np.mean([len(g) for g in groups]))
    if within == 0.0:
        return se, (float("nan"), float("nan"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = stats.f_oneway(*groups)
    return se, (float(result.statistic), float(result.pvalue))


def aggregate(results: list[RunResult]) -> dict[str, MetricOverDraws]:
    """Every metric of :data:`model.protocol.METRICS` over the draws ``results``."""
    if not results:
        raise ModelError("no draws to aggregate")
    summary = {}
    for m in METRICS:
        groups = [[100.0 * r[m] for r in result.per_split] for result in results]
        per_split = [v for g in groups for v in g]
        per_draw = [result.summary[m][0] for result in results]
        finite = [v for v in per_split if not math.isnan(v)]
        split_se, anova = between_draws(groups)
        summary[m] = MetricOverDraws(mean_se(per_draw), mean_se(per_split), per_draw,
                                     min(finite) if finite else float("nan"), split_se, anova)
    return summary


def seen_label_percent(results: list[RunResult]) -> float:
    values = [r.seen_label_percent for r in results if not math.isnan(r.seen_label_percent)]
    return float(np.mean(values)) if values else float("nan")


def write_draws(out: Path, config: TrainConfig, results: list[RunResult]) -> Path:
    """``OUT/draws.json``: the summary over the draws and each draw's per-split figures."""
    summary = aggregate(results)
    data = {"draws": len(results), "holdout": config.holdout, "seeds": [draw_config(config, d).seed
                                                                        for d in range(len(results))],
            "seen_label_percent": seen_label_percent(results),
            "summary_percent": {m: s.to_dict() for m, s in summary.items()},
            "label_ceilings_percent": {k: 100.0 * v for k, v in results[0].ceilings.items()},
            "per_draw": [{"run_dir": str(r.run_dir), "per_split_symbol_accuracy":
                          [100.0 * s["symbol_accuracy"] for s in r.per_split],
                          "epochs": r.epochs, "restarts": r.restarts} for r in results]}
    path = Path(out) / DRAWS_FILE
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")
    return path


def summary_lines(results: list[RunResult]) -> list[str]:
    """What ``model train --draws N`` prints: per metric both spreads, then each draw's splits."""
    lines = []
    summary = aggregate(results)
    for m, s in summary.items():
        lines.append(f"{m}: {s.draws[0]:.3f} ± {s.draws[1]:.3f} % over {len(results)} draws "
                     f"({s.splits[0]:.3f} ± {s.splits[1]:.3f} % over "
                     f"{sum(len(r.per_split) for r in results)} splits; draws "
                     f"{' '.join(f'{v:.1f}' for v in s.per_draw)}; lowest split {s.lowest_split:.1f})")
    phoneme = summary["symbol_accuracy"]
    if not math.isnan(phoneme.anova[1]):
        lines.append(f"draws against their splits: a draw's mean has a standard error of "
                     f"{phoneme.split_se:.1f} points from its splits alone; the draws differ "
                     f"(one-way ANOVA of the splits by draw) F = {phoneme.anova[0]:.2f}, "
                     f"p = {phoneme.anova[1]:.3f}")
    for d, r in enumerate(results):
        lines.append(f"draw {d}: phoneme accuracy per split "
                     + " ".join(f"{100 * s['symbol_accuracy']:.0f}" for s in r.per_split)
                     + f"; restarts {' '.join(map(str, r.restarts))}")
    return lines
