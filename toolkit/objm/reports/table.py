"""The report table — rows matchers, columns settings — beside the paper's figures, and
its Markdown, CSV and JSON forms.

A column is one (command, dataset, setting, n_way, metric); a row is one matcher (its
config choice, with ``-N``/``-K`` for a ``labels`` option; prompt sets for
``classify``). Where runs of one matcher differ in something else (a seed, an
assigner, a matcher option), that difference is added to the row's name, e.g.
``random [seed=1]``, so no two benchmarks share a cell. A cell without a run is
*missing* ("—"), never 0; a run whose value is undefined (no valid target) is "n/a".
Values are kept as the fractions ``results.json`` holds (JSON, CSV ``value``) and shown
in percent beside the paper's percent.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from objm.errors import ConfigError
from objm.method.metrics import OPEN_WORLD_COUNTS
from objm.reports.collect import IGNORED_KEYS, MergedRun, Skipped
from objm.reports.paper import DIFFICULTIES, PAPER_ROW_ORDER, Reference, paper_model, paper_prompts, reference

__all__ = ["Column", "Cell", "ReportTable", "build_table", "rank_rows", "to_markdown", "to_csv", "to_json", "to_rich",
           "curve_groups", "MISSING", "UNDEFINED"]

MISSING, UNDEFINED = "—", "n/a"
#: Metrics that are counts, never shown as percent (even when 0 or 1): the paper's and the open-world ones.
_COUNT_METRICS = ("correct", "valid", *OPEN_WORLD_COUNTS)
RANDOM_MARK, PARTIAL_MARK = "*", "†"
_COMMANDS = ("run", "classify", "rearrange")
_DATASETS = ("apc", "lvis", "sim")
_FAMILIES = ("same_instance", "cross_instance")


@dataclass(frozen=True)
class Column:
    """One column: what a number was measured on."""

    command: str
    dataset: str | None
    setting: str | None
    n_way: int | None
    metric: str

    @property
    def difficulty(self) -> str | None:
        return next((p for p in str(self.setting or "").split("/") if p in DIFFICULTIES), None)

    @property
    def family(self) -> str:
        """The setting without its difficulty (``same_instance``), the deterioration curve's panel."""
        return "/".join(p for p in str(self.setting or "").split("/") if p and p not in DIFFICULTIES)


@dataclass
class Cell:
    """One table cell: our value (a fraction), the paper's figure, and where it came from."""

    row: str
    column: Column
    run: MergedRun | None
    value: float | None
    paper: Reference | None

    @property
    def flags(self) -> list[str]:
        if self.run is None:
            return []
        return [name for name, on in (("random_weights", self.run.random_weights), ("partial", not self.run.complete),
                                      ("approximate", self.column.metric in self.run.approximate)) if on]


@dataclass
class ReportTable:
    """The whole report: rows, columns, cells, and what was left out."""

    rows: list[str]
    columns: list[Column]
    labels: dict[Column, str]
    cells: dict[tuple[str, Column], Cell]
    percent: dict[Column, bool]
    notes: list[str] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)

    def cell(self, row: str, column: Column) -> Cell:
        return self.cells[(row, column)]


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(node, dict):
        return {prefix: node}
    out: dict[str, Any] = {}
    for key, value in node.items():
        if not prefix and key in IGNORED_KEYS:
            continue
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _row_base(run: MergedRun) -> tuple[str, str | None]:
    """(row name, the paper's row) of a benchmark."""
    results, choices = run.results, run.results.get("choices") or {}
    if results.get("command") == "classify":
        name = str(choices.get("prompts") or results.get("prompts") or "?")
        return name, paper_prompts(name)
    name = str(choices.get("matcher") or results.get("matcher") or "?")
    matcher_cfg = (run.config or {}).get("matcher")
    labels = matcher_cfg.get("labels") if isinstance(matcher_cfg, dict) else None
    suffix = {"present": "-N", "all": "-K"}.get(str(labels), "") if labels is not None else ""
    return name + suffix, paper_model(name, labels)


def available_metrics(runs: list[MergedRun]) -> list[str]:
    """The numeric metric names any of ``runs`` records (``results.json``'s ``metrics``), sorted."""
    return sorted({k for run in runs for k, v in run.metrics.items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)})


def check_metrics(runs: list[MergedRun], wanted: list[str] | None) -> None:
    """Refuse a ``--metric`` that none of the runs records (a column of n/a is no report).

    Raises:
        ConfigError: one line naming the unknown metric(s) and listing the valid ones.
    """
    from objm.errors import ConfigError

    valid = available_metrics(runs)
    unknown = [m for m in dict.fromkeys(wanted or []) if m not in valid]
    if unknown:
        raise ConfigError(f"--metric {', '.join(unknown)}: no run here records "
                          f"{'it' if len(unknown) == 1 else 'them'}; valid metrics: {', '.join(valid) or '(none)'}")


def _metrics(run: MergedRun, wanted: list[str] | None) -> list[str]:
    if wanted:
        return wanted
    if "accuracy" in run.metrics:
        return ["accuracy"]
    # random_top1/random_top5 (classify) are the random-guess baseline of the other columns, not results.
    return [k for k, v in run.metrics.items()
            if isinstance(v, float) and 0 <= v <= 1 and not k.startswith("random_")] or ["accuracy"]


def _column(run: MergedRun, metric: str) -> Column:
    r = run.results
    n_way = r.get("n_way")
    return Column(command=str(r.get("command", "run")), dataset=(r.get("choices") or {}).get("dataset") or r.get("dataset"),
                  setting=r.get("setting"), n_way=n_way if isinstance(n_way, int) else None, metric=metric)


def _rank(value: Any, order: tuple[str, ...]) -> tuple[int, str]:
    return (order.index(value), "") if value in order else (len(order), str(value))


def _column_order(c: Column) -> tuple:
    return (_rank(c.command, _COMMANDS), _rank(c.dataset, _DATASETS), _rank(c.family, _FAMILIES),
            _rank(c.difficulty, DIFFICULTIES), c.n_way or 0, c.metric != "accuracy", c.metric)


def _labels(columns: list[Column]) -> dict[Column, str]:
    ways: dict[tuple[str, Any], set[Any]] = {}
    for c in columns:
        ways.setdefault((c.command, c.dataset), set()).add(c.n_way)
    labels = {}
    for c in columns:
        parts = [] if c.command == "run" else [c.command]
        parts.append(str(c.dataset or "?"))
        if c.setting:
            parts.append(str(c.setting))
        if c.n_way is not None and (not c.setting or len(ways[(c.command, c.dataset)]) > 1):
            parts.append(f"{c.n_way}-way")
        if c.metric != "accuracy":
            parts.append(c.metric)
        labels[c] = " ".join(parts)
    return labels


def _row_order(row: str, paper_row: str | None) -> tuple:
    return (PAPER_ROW_ORDER.index(paper_row) if paper_row in PAPER_ROW_ORDER else len(PAPER_ROW_ORDER), row)


def rank_rows(rows: list[str], cells: dict[tuple[str, Column], Cell], metric: str) -> list[str]:
    """``rows`` best first by the mean of their ``metric`` cells over the columns (``objm report --sort``).

    A row without a value for ``metric`` goes last; ties keep the given order. Higher is better for
    every metric objm reports except the counts, which are not rankable.

    Raises:
        ConfigError: ``metric`` is a count or no cell holds it.
    """
    if metric in _COUNT_METRICS:
        raise ConfigError(f"--sort {metric}: a count, not a score to rank by",
                          hint="sort by a rate, e.g. --sort accuracy or --sort f1")
    means: dict[str, float] = {}
    for row in rows:
        values = [c.value for (r, col), c in cells.items() if r == row and col.metric == metric and c.value is not None]
        if values:
            means[row] = sum(values) / len(values)
    if not means:
        raise ConfigError(f"--sort {metric}: no tabulated cell holds that metric",
                          hint=f"tabulate it too (--metric {metric}) or sort by one shown")
    order = {row: i for i, row in enumerate(rows)}
    return sorted(rows, key=lambda r: (r not in means, -means.get(r, 0.0), order[r]))


def build_table(runs: list[MergedRun], *, metrics: list[str] | None = None, skipped: list[Skipped] | None = None,
                notes: list[str] | None = None, sort: str | None = None) -> ReportTable:
    """Arrange benchmarks into rows (matchers) × columns (settings) with the paper beside.

    Args:
        runs: merged benchmarks (:func:`objm.reports.collect.collect`).
        metrics: metric names to tabulate; default ``accuracy`` (or a run's fractional
            metrics where it has no accuracy).
        skipped: runs left out, listed in the outputs.
        notes: notes from collecting, listed in the outputs.
        sort: a tabulated metric to rank the rows by, best first (:func:`rank_rows`); None
            (default): the paper's row order, then by name.

    Returns:
        The :class:`ReportTable`.

    Raises:
        ConfigError: a wanted metric is recorded by none of the runs (lists the valid ones).
    """
    check_metrics(runs, metrics)
    notes = list(notes or [])
    placed: list[tuple[MergedRun, str, str | None, Column]] = []
    for run in runs:
        base, paper_row = _row_base(run)
        placed.extend((run, base, paper_row, _column(run, m)) for m in _metrics(run, metrics))
    # Keys that tell apart runs of one matcher landing in one cell name the rows.
    by_cell: dict[tuple[str, Column], list[MergedRun]] = {}
    for run, base, _, col in placed:
        by_cell.setdefault((base, col), []).append(run)
    keys: dict[str, set[str]] = {}
    for (base, _), group in by_cell.items():
        if len(group) > 1:
            flats = [_flat(r.config or {}) for r in group]
            every = set().union(*flats)
            keys.setdefault(base, set()).update(k for k in every if len({json.dumps(f.get(k), default=str)
                                                                       for f in flats}) > 1)
    cells: dict[tuple[str, Column], Cell] = {}
    row_paper: dict[str, str | None] = {}
    for run, base, paper_row, col in placed:
        flat = _flat(run.config or {})
        extra = ", ".join(f"{k}={flat.get(k)}" for k in sorted(keys.get(base, ())))
        row = f"{base} [{extra}]" if extra else base
        row_paper[row] = paper_row
        if (row, col) in cells:
            notes.append(f"{run.paths[0]} has the same row and column as {cells[(row, col)].run.paths[0]}; "
                         f"showing the latter")
            continue
        value = run.metrics.get(col.metric)
        cells[(row, col)] = Cell(row, col, run, float(value) if isinstance(value, (int, float)) else None, None)
    columns = sorted({col for *_, col in placed}, key=_column_order)
    rows = sorted(row_paper, key=lambda r: _row_order(r, row_paper[r]))
    for row in rows:
        for col in columns:
            ref = reference(command=col.command, dataset=col.dataset, setting=col.setting, n_way=col.n_way,
                            metric=col.metric, row=row_paper[row])
            cell = cells.setdefault((row, col), Cell(row, col, None, None, None))
            cell.paper = ref
    if sort:
        rows = rank_rows(rows, cells, sort)
    percent = {col: all(c.value is None or (0 <= c.value <= 1 and c.column.metric not in _COUNT_METRICS)
                        for (r, cc), c in cells.items() if cc == col) for col in columns}
    return ReportTable(rows=rows, columns=columns, labels=_labels(columns), cells=cells, percent=percent,
                       notes=notes, skipped=list(skipped or []))


def _number(table: ReportTable, col: Column, value: float | None) -> str:
    if value is None:
        return UNDEFINED
    return f"{100 * value:.1f}" if table.percent[col] else f"{value:.4g}"


def cell_text(table: ReportTable, cell: Cell, *, marks: bool = True) -> str:
    """A cell as text: ``57.3 (57.7)`` — ours, the paper's in parentheses; ``—`` if missing."""
    ours = MISSING if cell.run is None else _number(table, cell.column, cell.value)
    if marks and "random_weights" in cell.flags:
        ours += RANDOM_MARK
    if marks and "partial" in cell.flags:
        ours += PARTIAL_MARK
    return f"{ours} ({cell.paper.percent:.1f})" if cell.paper is not None else ours


_TABLE_NOTES = {"I": "Table I: APC and LVIS matching", "II": "Table II: APC zero-shot classification",
                "III": "Table III: the real robot, beside sim and rearrange settings"}


def _legend(table: ReportTable) -> list[str]:
    tables = sorted({c.paper.table for c in table.cells.values() if c.paper is not None}, key=len)
    paper = f" ({'; '.join(_TABLE_NOTES[t] for t in tables)})" if tables else ""
    return [f"Values in % (fractions × 100; other numbers as they are); the paper's figure in parentheses{paper}.",
            f"{MISSING} = no run; {UNDEFINED} = a run without a defined value (no valid target); "
            f"{RANDOM_MARK} = random weights, not a pretrained result; {PARTIAL_MARK} = shards missing (partial)."]


def _row_header(table: ReportTable) -> str:
    return "matcher / prompts" if any(c.command == "classify" for c in table.columns) else "matcher"


def to_markdown(table: ReportTable, title: str = "objm report") -> str:
    """The table as GitHub Markdown, with the legend, notes and skipped runs."""
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731 - a one-line escape
    out = [f"# {title}", "", *_legend(table), ""]
    out.append(f"| {_row_header(table)} | " + " | ".join(esc(table.labels[c]) for c in table.columns) + " |")
    out.append("|---|" + "---|" * len(table.columns))
    for row in table.rows:
        out.append(f"| {esc(row)} | " + " | ".join(esc(cell_text(table, table.cell(row, c))) for c in table.columns) + " |")
    if table.notes:
        out += ["", "## Notes", "", *[f"- {esc(n)}" for n in table.notes]]
    if table.skipped:
        out += ["", "## Skipped runs", "", *[f"- `{s.path}`: {esc(s.reason)}" for s in table.skipped]]
    return "\n".join(out) + "\n"


def _records(table: ReportTable) -> list[dict[str, Any]]:
    records = []
    for row in table.rows:
        for col in table.columns:
            cell = table.cell(row, col)
            run, metrics = cell.run, (cell.run.metrics if cell.run else {})
            records.append({
                "row": row, "column": table.labels[col], "command": col.command, "dataset": col.dataset,
                "setting": col.setting, "n_way": col.n_way, "metric": col.metric,
                "value": cell.value, "missing": run is None,
                "value_percent": None if cell.value is None or not table.percent[col] else 100 * cell.value,
                "paper_percent": cell.paper.percent if cell.paper else None,
                "paper_source": cell.paper.source if cell.paper else None,
                "paper_row": cell.paper.row if cell.paper else None,
                "correct": metrics.get("correct"), "valid": metrics.get("valid"),
                "n_problems": run.n_problems if run else None,
                "shards": run.shards if run else None,
                "missing_shards": run.missing_shards if run else [],
                "random_weights": bool(run and run.random_weights),
                "weights": run.results.get("weights") if run else None,
                "flags": cell.flags,
                "run_dirs": [str(p) for p in run.paths] if run else [],
            })
    return records


def to_json(table: ReportTable) -> dict[str, Any]:
    """The table as a JSON-ready dict: ``rows``, ``columns``, ``cells`` (one per row × column), notes, skipped."""
    return {
        "rows": table.rows,
        "columns": [{"label": table.labels[c], "command": c.command, "dataset": c.dataset, "setting": c.setting,
                     "n_way": c.n_way, "metric": c.metric, "percent": table.percent[c]} for c in table.columns],
        "cells": _records(table),
        "notes": table.notes,
        "skipped": [{"path": str(s.path), "reason": s.reason} for s in table.skipped],
    }


_CSV_FIELDS = ("row", "column", "command", "dataset", "setting", "n_way", "metric", "value", "value_percent",
               "paper_percent", "paper_source", "correct", "valid", "n_problems", "shards", "random_weights",
               "flags", "run_dirs")


def to_csv(table: ReportTable) -> str:
    """The table in long form: one CSV line per row × column; a missing value is an empty field."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_CSV_FIELDS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for rec in _records(table):
        rec = {k: ("" if v is None else v) for k, v in rec.items()}
        rec["flags"] = ";".join(rec["flags"])
        rec["run_dirs"] = ";".join(rec["run_dirs"])
        writer.writerow(rec)
    return buf.getvalue()


def to_rich(table: ReportTable, title: str = "objm report") -> Any:
    """The table as a :class:`rich.table.Table` (the paper's figures dimmed, flags in yellow)."""
    from rich.table import Table
    from rich.text import Text

    out = Table(title=title, header_style="bold", show_lines=False)
    out.add_column(_row_header(table), overflow="fold")  # a row's "[key=value]" tells it apart: never cut
    for col in table.columns:
        out.add_column(table.labels[col], justify="right", overflow="fold")
    for row in table.rows:
        texts = []
        for col in table.columns:
            cell = table.cell(row, col)
            text = Text(cell_text(table, cell, marks=True).split(" (")[0],
                        style="yellow" if cell.flags else ("dim" if cell.run is None else ""))
            if cell.paper is not None:
                text.append(f" ({cell.paper.percent:.1f})", style="dim")
            texts.append(text)
        out.add_row(Text(row), *texts)  # Text: a row's "[key=value]" is no rich markup tag
    out.caption = " ".join(_legend(table))
    return out


def _curve_axis(col: Column) -> tuple[tuple, str, tuple]:
    """Where a column goes on the deterioration plot: ``(panel key, x label, x order)``.

    Along x goes what the paper's tables vary: the difficulty (APC, sim), the number of ways
    (LVIS), or same- against cross-instance (``rearrange``, Table III's columns); the panel
    key holds everything else (so no panel repeats an x label).
    """
    if col.difficulty is not None:
        return (col.command, col.dataset, col.family, col.n_way, col.metric), col.difficulty, \
            (DIFFICULTIES.index(col.difficulty), "")
    if col.dataset == "lvis" and col.n_way:
        return (col.command, col.dataset, col.family, None, col.metric), f"{col.n_way}-way", (col.n_way, "")
    if col.family in _FAMILIES:
        return (col.command, col.dataset, "", col.n_way, col.metric), col.family.replace("_", "-"), \
            (_FAMILIES.index(col.family), "")
    if not col.setting and col.n_way:
        return (col.command, col.dataset, col.family, None, col.metric), f"{col.n_way}-way", (col.n_way, "")
    x = str(col.setting or col.dataset)
    return (col.command, col.dataset, col.family, col.n_way, col.metric), x, (0, x)


def _paper_fits(ref: Reference, col: Column) -> bool:
    """Whether the paper's figure measured what the column did: Table III is the real robot's
    same-/cross-instance experiment, with no difficulty levels, so never beside simulated difficulties."""
    return not (ref.table == "III" and col.difficulty is not None)


def _paper_label(refs: list[Reference]) -> str:
    """Where a panel's dashed lines come from, e.g. ``Table I, APC Easy/Hard``."""
    out = []
    for t in sorted({r.table for r in refs}, key=len):
        columns = list(dict.fromkeys(r.column for r in refs if r.table == t))
        first = {c.split(" ", 1)[0] for c in columns}
        if len(first) == 1 and all(" " in c for c in columns):  # "APC Easy", "APC Hard" → "APC Easy/Hard"
            shown = f"{first.pop()} " + "/".join(c.split(" ", 1)[1] for c in columns)
        else:
            shown = "/".join(columns)
        out.append(f"Table {t}{' (real robot)' if t == 'III' else ''}, {shown}")
    return "; ".join(out)


def curve_groups(table: ReportTable) -> list[Any]:
    """The deterioration plot's panels, like compared with like (:func:`_curve_axis`, :func:`_paper_fits`).

    One panel per (command, dataset, setting family, n_way, metric), with the settings the
    paper varies along x; the paper's figures are drawn only where they measured the same
    setting (a panel says so when it has none), and rows whose runs used random weights are named.
    """
    from objm.reports.plots import CurveGroup

    panels: dict[tuple, list[tuple[tuple, str, Column]]] = {}
    for col in table.columns:
        if table.percent[col]:
            key, x, order = _curve_axis(col)
            panels.setdefault(key, []).append((order, x, col))
    ways: dict[tuple, set[Any]] = {}
    for command, dataset, family, n_way, metric in panels:
        ways.setdefault((command, dataset, family, metric), set()).add(n_way)
    groups = []
    for (command, dataset, family, n_way, metric), placed in panels.items():
        placed.sort(key=lambda p: p[0])
        cols = [c for *_, c in placed]
        parts = ([command] if command != "run" else []) + [str(dataset), family]
        if n_way is not None and len(ways[(command, dataset, family, metric)]) > 1:
            parts.append(f"{n_way}-way")
        parts.append("" if metric == "accuracy" else metric)
        group = CurveGroup(title=" ".join(p for p in parts if p), x_labels=[x for _, x, _ in placed])
        refs, dropped = [], False
        for row in table.rows:
            cells = [table.cell(row, c) for c in cols]
            if not any(c.run is not None for c in cells):
                continue  # the paper's curve only beside one of ours
            group.ours[row] = [None if c.value is None else 100 * c.value for c in cells]
            if any(c.run is not None and c.run.random_weights for c in cells):
                group.random_weights.append(row)
            fits = [c.paper if c.paper is not None and _paper_fits(c.paper, c.column) else None for c in cells]
            dropped |= any(c.paper is not None and f is None for c, f in zip(cells, fits))
            if any(f is not None for f in fits):
                group.paper[row] = [f.percent if f else None for f in fits]
                refs.extend(f for f in fits if f is not None)
        group.paper_source = _paper_label(refs)
        if dropped and not refs:
            group.note = "no paper line: Table III is the real robot, not these simulated difficulties"
        groups.append(group)
    return groups


def write_report(table: ReportTable, runs: list[MergedRun], out_dir: Path, *, plots: bool = True) -> list[Path]:
    """Write ``report.md``, ``report.csv``, ``report.json`` and the PNGs into ``out_dir``.

    Returns:
        Every file written.
    """
    from objm.io.atomic import atomic_write_json, atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "report.md", out_dir / "report.csv", out_dir / "report.json"]
    atomic_write_text(written[0], to_markdown(table))
    atomic_write_text(written[1], to_csv(table))
    atomic_write_json(written[2], to_json(table))
    if plots:
        from objm.reports import plots as P

        groups = [g for g in curve_groups(table) if g.ours]
        if groups:
            written.append(P.plot_deterioration(groups, out_dir / "accuracy_vs_setting.png"))
        for run in runs:  # classify: a per-class confusion matrix where the run recorded one
            confusion = _confusion(run)
            if confusion is not None:
                row, column = _row_base(run)[0], _column(run, "accuracy")
                label = _labels([column])[column]
                written.append(P.plot_confusion(confusion[1], confusion[0],
                                                out_dir / f"confusion_{P.safe_name(f'{row}_{label}')}.png",
                                                title=f"{row} · {label}: confusion",
                                                random_weights=run.random_weights))
    return written


def _confusion(run: MergedRun) -> tuple[list[str], Any] | None:
    """``results.json``'s ``confusion: {classes: [...], matrix: [[...]]}``, summed over shards."""
    import numpy as np

    parts = [r.results.get("confusion") for r in run.runs]
    if not all(isinstance(p, dict) and p.get("classes") and p.get("matrix") for p in parts):
        return None
    classes = list(parts[0]["classes"])
    if any(list(p["classes"]) != classes for p in parts):
        return None
    return classes, sum(np.asarray(p["matrix"], dtype=float) for p in parts)
