"""``objm runs``: a table of past runs, newest first, with the command that resumes an unfinished one."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

if TYPE_CHECKING:
    from rich.table import Table

    from objm.reports.runs import RunInfo

HELP = """List past runs (run, classify, rearrange) under DIR, newest first.

Each row: command, matcher, dataset/setting, status (finished, partial = killed or \
running, damaged = unreadable results.json or config.yaml), the headline metric, \
problems/crops/episodes, weights, wall time (summed over every invocation its run.log \
says ended, a resumed run's too: "12m05s (3 runs)"), date and directory. An unfinished run \
is followed by the command line that resumes it.

Example: objm runs outputs --command run --since 2d"""


class Format(str, Enum):
    table = "table"
    markdown = "markdown"
    csv = "csv"
    json = "json"


def _wall(seconds: float | None) -> str:
    if seconds is None:
        return "n/a"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(int(round(seconds)), 60)
    return f"{minutes // 60}h{minutes % 60:02d}m" if minutes >= 60 else f"{minutes}m{secs:02d}s"


def _metric(run) -> str:
    from objm.console import percent

    if run.value is None:
        return "n/a"
    value = percent(run.value) if 0 <= run.value <= 1 else f"{run.value:g}"
    return value if run.metric == "accuracy" else f"{run.metric} {value}"


def register(app: typer.Typer) -> None:
    """Add the ``runs`` command to ``app``."""

    @app.command("runs", help=HELP)
    def runs(
        dirs: Optional[List[Path]] = typer.Argument(None, help="Folders searched for run directories "
                                                    "(default: outputs).", show_default=False),
        command: Optional[str] = typer.Option(None, "--command", help="Only runs of this command "
                                              "(run, classify, rearrange)."),
        matcher: Optional[str] = typer.Option(None, "--matcher", help="Only runs of this matcher (e.g. colour_hist)."),
        since: Optional[str] = typer.Option(None, "--since", help="Only runs since a date (YYYY-MM-DD) or a span "
                                            "back from now (30m, 6h, 2d, 1w)."),
        fmt: Format = typer.Option(Format.table, "--format", help="table (rich), markdown or csv (the table's "
                                   "rows; notes go to stderr), or json (a list of records, more fields)."),
    ) -> None:
        from objm.console import emit_json, emit_table, err, formatted, note
        from objm.errors import ConfigError
        from objm.reports.runs import HEADLINE, filter_runs, list_runs, parse_since

        if command is not None and command not in HEADLINE:
            raise ConfigError(f"--command {command!r} is not an objm command that writes runs",
                              hint=f"use one of {', '.join(HEADLINE)}")
        cutoff = parse_since(since) if since is not None else None
        folders = list(dirs or [Path("outputs")])
        found = filter_runs(list_runs(folders), command=command, matcher=matcher, since=cutoff)
        if fmt is Format.json:
            emit_json([r.record() for r in found])
            return
        if not found:
            err.print(f"no runs under {', '.join(str(d) for d in folders)}"
                      + (" match the filters" if command or matcher or since else ""), highlight=False)
            if fmt is Format.table:
                return
        with formatted(fmt.value):
            emit_table(runs_table(found))  # markdown and csv: the same rows (an empty list: the header)
            for r in found:
                if r.status == "finished":
                    continue
                note(f"{r.status} {r.directory}: {r.reason or ''}", highlight=False, markup=False, soft_wrap=True)
                if r.resume:
                    note(f"  resume: {r.resume}", highlight=False, markup=False, soft_wrap=True)


#: The table's columns, in order.
COLUMNS = ("command", "matcher", "dataset/setting", "status", "metric", "count", "weights", "wall", "date",
           "directory")


def runs_table(found: list[RunInfo]) -> Table:
    """The rich table of ``objm runs``: one row per run (:data:`COLUMNS`), the status coloured."""
    from rich.table import Table
    from rich.text import Text

    table = Table(title=f"{len(found)} run(s), newest first")
    for name in COLUMNS:
        table.add_column(name, overflow="fold")
    for r in found:
        colour = {"finished": "green", "partial": "yellow", "damaged": "red"}[r.status]
        where = "/".join(x for x in (r.dataset, r.setting) if x) or "?"
        count = "n/a" if r.count is None else f"{r.count} {r.unit or ''}".strip()
        cells = [r.command or "?", r.matcher or "?", where, r.status, _metric(r), count, r.weights or "n/a",
                 _wall(r.wall_s) + (f" ({r.invocations} runs)" if (r.invocations or 0) > 1 else ""),
                 r.when().strftime("%Y-%m-%d %H:%M"), r.directory]
        table.add_row(*(Text(c, style=colour if c is r.status else "") for c in cells))
    return table
