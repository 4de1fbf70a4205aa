"""``objm report``: one table over many runs and sweeps, beside the paper's figures."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

HELP = """Tabulate runs and sweeps (rows matchers, columns settings) beside the paper's figures.

Collects results.json from run and multirun directories, merges the shards of one config,
prints the table and writes report.md, report.csv, report.json and PNG plots to --out
(--html: also report.html, one self-contained page with the runs' pictures).

Example: objm report outputs/run-multirun/2026-01-01_12-00-00"""


def default_out(first: Path) -> Path:
    """``report/`` beside the first run: in a multirun folder beside its jobs, else beside the run."""
    from objm.reports.collect import is_run_dir

    first = first.parent if first.is_file() else first
    return (first.parent if is_run_dir(first) else first) / "report"


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to ``app``."""

    @app.command("report", help=HELP)
    def report(
        dirs: List[Path] = typer.Argument(..., help="Run directories, multirun directories, or folders holding them.",
                                          show_default=False),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Where the files go (default: report/ beside "
                                           "the first run)."),
        metric: Optional[List[str]] = typer.Option(None, "--metric", help="Metric(s) to tabulate, repeatable "
                                                   "(default: accuracy)."),
        sort: Optional[str] = typer.Option(None, "--sort", help="Rank the rows by this tabulated metric, best first "
                                           "(mean over its columns), e.g. --sort f1; default: the paper's row order.",
                                           metavar="METRIC"),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write the PNG plots."),
        html: bool = typer.Option(False, "--html/--no-html", help="Also write report.html: one self-contained page "
                                  "(no network) with the table, the plots and per run a gallery of its problems or "
                                  "episodes, filterable to the wrong matches."),
        fmt: str = typer.Option("table", "--format", help="How the table is printed: table (rich), markdown "
                                "(as report.md), csv (as report.csv) or json (as report.json). Never cut to the "
                                "terminal's width when piped.", metavar="table|markdown|csv|json"),
    ) -> None:
        from objm.console import FORMATS, emit_json, err, out as console
        from objm.errors import ConfigError, DataError
        from objm.reports.collect import collect
        from objm.reports.table import build_table, to_csv, to_json, to_markdown, to_rich, write_report

        if fmt not in FORMATS:
            raise ConfigError(f"unknown --format {fmt!r}", hint=f"choose one of {', '.join(FORMATS)}")

        runs, skipped, notes = collect(dirs)
        for s in skipped:
            err.print(f"[yellow]skipped[/] {s.path}: {s.reason}", highlight=False, markup=True)
        if not runs:
            raise DataError(f"no finished run (valid results.json) under {', '.join(str(d) for d in dirs)}",
                            hint="give the directories objm run printed (results: DIR/results.json)")
        table = build_table(runs, metrics=list(metric or []) or None, skipped=skipped, notes=notes, sort=sort)
        if fmt == "json":
            emit_json(to_json(table))
        elif fmt == "table":
            console.print(to_rich(table))
        else:
            console.file.write(to_markdown(table) if fmt == "markdown" else to_csv(table))
            console.file.flush()
        for note in notes:
            err.print(f"[yellow]note[/]: {note}", highlight=False)
        target = out if out is not None else default_out(Path(dirs[0]))
        try:
            written = write_report(table, runs, target, plots=plots)
            if html:
                from objm.reports.html import write_html

                written += write_html(table, runs, target, pictures=[p for p in written if p.suffix == ".png"])
        except OSError as exc:
            from objm.errors import OutputError

            raise OutputError(f"cannot write the report to {target}: {exc.strerror or exc}",
                              hint="choose another folder with --out DIR") from exc
        say = console.print if fmt == "table" else err.print  # machine formats: stdout holds only the table
        say(f"report: {target}/report.md", highlight=False, soft_wrap=True)
        for path in written[1:]:
            say(f"        {path}", highlight=False, soft_wrap=True)
