"""Draws: seeds per draw, and the summary over draws and over pooled splits."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from model.config import TrainConfig
from model.draws import aggregate, between_draws, draw_config, draw_dir, summary_lines, write_draws
from model.errors import ModelError
from model.protocol import METRICS, RunResult


def run_result(per_split_symbol: list[float], name: str) -> RunResult:
    """A finished run by hand: every metric equal to the symbol accuracy, except exact match
    at half of it; the summary as the protocol computes it (mean ± SE over its splits)."""
    per_split = [{m: (v / 2 if m == "exact_match" else v) for m in METRICS} for v in per_split_symbol]
    values = {m: [100 * r[m] for r in per_split] for m in METRICS}
    summary = {m: (sum(v) / len(v), float("nan")) for m, v in values.items()}
    return RunResult(Path(name), per_split, summary, [10] * len(per_split), [5] * len(per_split),
                     {"verb": 0.464}, 150, "pair", [0.0] * len(per_split), [0] * len(per_split),
                     [[] for _ in per_split])


def test_draw_seeds_follow_the_previous_draws_splits(tmp_path):
    config = TrainConfig(corpus="c", splits=10, seed=3)
    assert [draw_config(config, d).split_seeds()[0] for d in range(3)] == [3, 13, 23]
    assert draw_config(config, 0) == config
    assert draw_dir(tmp_path, 2) == tmp_path / "draw_02"


def test_aggregate_gives_both_spreads_on_hand_made_results(tmp_path):
    draws = [run_result([0.8, 0.9], "a"), run_result([0.6, 0.7], "b"), run_result([0.7, 0.8], "c")]
    summary = aggregate(draws)
    phoneme = summary["symbol_accuracy"]
    assert phoneme.per_draw == pytest.approx([85.0, 65.0, 75.0])
    assert phoneme.draws[0] == pytest.approx(75.0)
    assert phoneme.draws[1] == pytest.approx(10.0 / math.sqrt(3))  # std of 85, 65, 75 is 10
    pooled = [80, 90, 60, 70, 70, 80]
    mean = sum(pooled) / 6
    std = math.sqrt(sum((v - mean) ** 2 for v in pooled) / 5)
    assert phoneme.splits == pytest.approx((mean, std / math.sqrt(6)))
    assert phoneme.lowest_split == pytest.approx(60.0)
    assert summary["exact_match"].draws[0] == pytest.approx(37.5)
    config = TrainConfig(corpus="c", splits=2, holdout="pair")
    data = json.loads(write_draws(tmp_path, config, draws).read_text())
    assert data["draws"] == 3 and data["seeds"] == [0, 2, 4] and data["holdout"] == "pair"
    assert data["summary_percent"]["symbol_accuracy"]["over_draws"]["mean"] == pytest.approx(75.0)
    assert data["per_draw"][1]["per_split_symbol_accuracy"] == pytest.approx([60.0, 70.0])
    lines = summary_lines(draws)
    assert lines[0].startswith("symbol_accuracy: 75.000 ± 5.774 % over 3 draws")
    assert "lowest split 60.0" in lines[0]
    with pytest.raises(ModelError, match="no draws"):
        aggregate([])


def test_draws_are_told_apart_from_their_splits_on_hand_made_results(tmp_path):
    # two draws, splits 80/90 and 60/70: between SS 400 (1 df), within SS 100 (2 df): F = 8
    se, (f, p) = between_draws([[80.0, 90.0], [60.0, 70.0]])
    assert f == pytest.approx(8.0)
    assert se == pytest.approx(5.0)  # within variance 50, two splits a draw
    assert 0.05 < p < 0.2  # a 20-point gap over two splits a draw is not yet a difference
    _, (_, far) = between_draws([[80.0, 81.0, 80.5], [60.0, 61.0, 60.5]])
    _, (same_f, same) = between_draws([[80.0, 90.0], [90.0, 80.0], [85.0, 85.0]])
    assert far < 1e-4 and same_f == pytest.approx(0.0) and same == pytest.approx(1.0)
    for degenerate in ([[80.0, 90.0]], [[80.0], [70.0]], [[80.0, 80.0], [70.0, 70.0]]):
        assert math.isnan(between_draws(degenerate)[1][1])
    draws = [run_result([0.8, 0.9], "a"), run_result([0.6, 0.7], "b")]
    phoneme = aggregate(draws)["symbol_accuracy"]
    assert phoneme.anova[0] == pytest.approx(8.0) and phoneme.split_se == pytest.approx(5.0)
    data = json.loads(write_draws(tmp_path, TrainConfig(corpus="c", splits=2), draws).read_text())
    assert data["summary_percent"]["symbol_accuracy"]["draws_differ"]["F"] == pytest.approx(8.0)
    assert any(line.startswith("draws against their splits: a draw's mean has a standard error of 5.0")
               and "F = 8.00" in line for line in summary_lines(draws))


def test_cells_within_the_spread_between_draws_are_marked():
    from model.tables import TIE_NOTE, Cell, table2_markdown, within_spread

    data = "c data"
    cells = {(data, "au,sm,vi"): Cell("r", "a", 82.0, 1.0, 3, "symbol_accuracy", 6.0),
             (data, "sm,vi"): Cell("r", "b", 78.0, 1.0, 3, "symbol_accuracy", 3.0),  # within 6
             (data, "vi"): Cell("r", "c", 70.0, 1.0, 3, "symbol_accuracy", 5.0)}  # 12 > 6
    assert within_spread(cells) == {(data, "sm,vi")}
    text = table2_markdown("c", cells)
    assert "78.000 ± 1.000 ≈" in text and "70.000 ± 1.000 |" in text and TIE_NOTE in text
    # trained once: two SEs of the difference, 2 * sqrt(1 + 1) = 2.83 points
    single = {k: Cell("r", "x", c.mean, c.se, 10, c.metric) for k, c in cells.items()}
    assert within_spread(single) == set() and "≈" not in table2_markdown("c", single)
    single[(data, "au,sm")] = Cell("r", "x", 79.5, 1.0, 10, "symbol_accuracy")  # 2.5 < 2.83
    assert within_spread(single) == {(data, "au,sm")}
    wide = {(data, "au,sm,vi"): Cell("r", "a", 82.0, 3.0, 10, "symbol_accuracy"),
            (data, "vi"): Cell("r", "c", 75.0, 2.0, 10, "symbol_accuracy")}  # 7 < 2 * 3.61
    assert within_spread(wide) == {(data, "vi")}
