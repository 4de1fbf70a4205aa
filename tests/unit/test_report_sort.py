"""objm report --sort: rows ranked by the mean of a metric over its columns, best first."""

from __future__ import annotations

import pytest

from objm.errors import ConfigError
from objm.reports.table import Cell, Column, rank_rows


def _cells(values: dict[str, list[float | None]], metric: str = "f1") -> dict:
    cols = [Column("run", "sim", s, 8, metric) for s in ("same_instance/easy", "same_instance/hard")]
    cells = {}
    for row, vals in values.items():
        for col, v in zip(cols, vals):
            cells[(row, col)] = Cell(row, col, None, v, None)
    return cells


def test_rows_ranked_by_mean_best_first_missing_last_ties_stable():
    cells = _cells({"fused [1,0]": [1.0, 0.9], "fused [0.5,0.5]": [1.0, 1.0], "fused [0,1]": [0.9, 0.8],
                    "random": [None, None], "tie": [0.95, 0.95]})
    rows = ["fused [1,0]", "fused [0.5,0.5]", "fused [0,1]", "random", "tie"]
    # means: 0.95, 1.0, 0.85, none, 0.95 -> [0.5,0.5] first; [1,0] before tie (given order); random last
    assert rank_rows(rows, cells, "f1") == ["fused [0.5,0.5]", "fused [1,0]", "tie", "fused [0,1]", "random"]


def test_a_missing_cell_does_not_count_as_zero():
    cells = _cells({"a": [0.6, None], "b": [0.9, 0.4]})  # a: 0.6, b: 0.65
    assert rank_rows(["a", "b"], cells, "f1") == ["b", "a"]


def test_sorting_by_a_count_or_an_absent_metric_is_a_one_line_error():
    cells = _cells({"a": [0.6, 0.7]})
    with pytest.raises(ConfigError, match="--sort correct: a count"):
        rank_rows(["a"], cells, "correct")
    with pytest.raises(ConfigError, match="--sort accuracy: no tabulated cell holds that metric"):
        rank_rows(["a"], cells, "accuracy")


def test_table_ii_is_beside_apc_classification_only():
    """Table II is zero-shot classification of APC crops: a sim classify run gets no paper figure."""
    from objm.reports.paper import reference

    row = 'CLIP (product names, "A picture of a {}")'
    apc = reference(command="classify", dataset="apc", setting=None, n_way=None, metric="top1", row=row)
    sim = reference(command="classify", dataset="sim", setting=None, n_way=None, metric="top1", row=row)
    assert (apc.table, apc.column, apc.percent) == ("II", "top-1", 30.7)
    assert sim is None
    ensemble = 'CLIP++ (ensemble of ~20 prompts per class: 4 templates × descriptions)'
    top5 = reference(command="classify", dataset="apc", setting=None, n_way=None, metric="top5", row=ensemble)
    assert top5.percent == 61.5
