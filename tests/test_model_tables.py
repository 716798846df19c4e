"""Tables 1 and 2 in the paper's format (mean ± standard error)."""
from __future__ import annotations

import csv
import io
import math

from model.tables import Cell, cells_csv, format_mean_se, table1_markdown, table2_markdown


def test_format_mean_se():
    assert format_mean_se(43.3274, 1.02512) == "43.327 ± 1.025"
    assert format_mean_se(5.0, 0.0) == "5.000 ± 0.000"
    assert format_mean_se(35.5, math.nan) == "35.500 ± n/a"
    assert format_mean_se(math.nan, math.nan) == "–"
    assert format_mean_se(1.23456, 0.5, digits=1) == "1.2 ± 0.5"


def test_table1_has_the_papers_rows_and_columns():
    cells = {("amtrnn", "emil data", "phonetic"): Cell("a", "b", 43.327, 1.025, 10, "symbol_accuracy"),
             ("ctrnn", "emil + Teacher data", "word"): Cell("c", "d", 37.991, 0.226, 10, "word_accuracy")}
    text = table1_markdown("emil", cells)
    lines = text.splitlines()
    assert lines[2] == "| Model characteristic | emil data | | emil + Teacher data | |"
    assert lines[4] == "| | Phonetic | Word embedding | Phonetic | Word embedding |"
    assert lines[5] == "| Baseline CTRNNs | – | – | – | 37.991 ± 0.226 |"
    assert lines[7] == "| AMTRNNs | 43.327 ± 1.025 | – | – | – |"


def test_table2_blocks_and_csv():
    cells = {("emil data", "sm,vi"): Cell("emil data", "sm,vi", 44.252, 0.979, 10, "symbol_accuracy"),
             ("emil data", "vi"): Cell("emil data", "vi", 44.409, 1.097, 10, "symbol_accuracy")}
    lines = table2_markdown("emil", cells).splitlines()
    assert lines[2] == "| Sensory input | au + sm + vi | au + sm | au + vi | sm + vi |"
    # the paper's sm + vi and vi, one draw each: 0.16 points apart, within two SEs (2.9)
    assert lines[4] == "| emil data | – | – | – | 44.252 ± 0.979 ≈ |"
    assert lines[6].startswith("| **Sensory input** | **au** | **sm** | **vi** |")
    assert lines[7].startswith("| emil data | – | – | 44.409 ± 1.097 |")
    rows = list(csv.DictReader(io.StringIO(cells_csv(list(cells.values())))))
    assert rows[0]["formatted"] == "44.252 ± 0.979" and rows[1]["n"] == "10"
    assert float(rows[1]["mean"]) == 44.409
