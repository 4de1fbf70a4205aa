"""The paper's Table III (real-robot matching accuracy) and its comparison with simulated runs.

The figures are the core's copy (``objm/reports/paper_tables.yaml``, read through
:mod:`objm.reports.paper`, the one place objm keeps the paper's tables); :func:`paper_row`
finds the row of an objm matcher, and :func:`table3` lays out simulated runs beside them,
row for row.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Iterable

from objm.console import percent
from objm.reports.paper import PAPER_MODELS, TABLES_FILE, paper_tables

__all__ = ["PAPER_TABLE3", "paper_table", "paper_row", "table3"]

#: The file the figures come from (kept for callers of the old name).
PAPER_TABLE3 = TABLES_FILE
SETTINGS = ("same_instance", "cross_instance")
_COLUMNS = {"same-instance": "same_instance", "cross-instance": "cross_instance"}


@lru_cache(maxsize=1)
def paper_table() -> dict[str, Any]:
    """Table III: ``rows`` (paper row → setting → %) and ``matchers`` (objm name → row).

    ``clip_semfeat``/``clip_discrete`` are their -N rows (``labels=present``, the default);
    -K rows are not in Table III.
    """
    data = paper_tables()["table3"]
    settings = [_COLUMNS[c] for c in data["columns"]]
    rows = {row: dict(zip(settings, values)) for row, values in data["rows"].items()}
    matchers = {}
    for key, row in PAPER_MODELS.items():
        if row in rows and not key.endswith("-K"):
            matchers[key.removesuffix("-N")] = row
    return {"table": "III", "unit": "percent", "rows": rows, "matchers": matchers}


def paper_row(matcher: str, config: dict[str, Any] | None, setting: str) -> dict[str, Any] | None:
    """The paper's figure for a matcher in a setting.

    Args:
        matcher: the objm matcher name (``clip_semfeat``…).
        config: its config (``labels: all`` makes CLIP -K, which Table III lacks).
        setting: ``same_instance`` or ``cross_instance``.

    Returns:
        ``{"row": name, "accuracy": percent}``, or ``None`` when Table III has no such row.
    """
    data = paper_table()
    row = data["matchers"].get(matcher)
    if row is None or (config or {}).get("labels", "present") != "present":
        return None
    value = data["rows"].get(row, {}).get(setting)
    return None if value is None else {"row": row, "accuracy": float(value)}


def table3(results: Iterable[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Table III's rows: per matcher and setting, simulated accuracy | paper | rearrangement success.

    Args:
        results: ``results.json`` contents of ``objm rearrange`` runs.

    Returns:
        ``(header, rows)`` of strings; one row per matcher (paper rows first, in the paper's order).
    """
    by: dict[str, dict[str, dict[str, Any]]] = {}
    for res in results:
        name = res.get("choices", {}).get("matcher") or res.get("matcher", "?")
        by.setdefault(name, {})[res.get("setting", "?")] = res
    order = list(paper_table()["matchers"])
    names = sorted(by, key=lambda n: (order.index(n) if n in order else len(order), n))
    header = ["matcher", "paper row"]
    for s in SETTINGS:
        short = s.split("_")[0]
        header += [f"{short}: accuracy", f"{short}: paper", f"{short}: objects in place", f"{short}: episodes"]
    rows = []
    for name in names:
        cells = [name, "-"]
        for s in SETTINGS:
            res = by[name].get(s)
            if res is None:
                cells += ["-", "-", "-", "-"]
                continue
            m = res["metrics"]
            paper = res.get("paper") or paper_row(res.get("matcher", name), res.get("matcher_config"), s)
            if paper:
                cells[1] = paper["row"]
            cells += [percent(m.get("accuracy")), f"{paper['accuracy']:.1f}%" if paper else "-",
                      percent(m.get("object_success")), percent(m.get("episode_success"))]
        rows.append(cells)
    return header, rows
