"""The rich consoles objm prints to: results on stdout, progress and messages on stderr.

Results are never cut: where stdout is not a terminal (a pipe, a log, CI) the result
console has no width limit, so a table keeps its natural width. ``--format`` picks how a
command prints its results (:data:`FORMATS`): rich tables, Markdown, CSV or JSON; see
:func:`emit_table`, :func:`emit_json` and :func:`note`.
"""

from __future__ import annotations

import csv
import io
import json
from contextlib import contextmanager
from typing import Any, Iterator

from rich.console import Console, ConsoleDimensions
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["out", "err", "progress", "percent", "FORMATS", "FORMAT_HELP", "output_format", "formatted",
           "emit_table", "emit_json", "note", "table_cells", "UNBOUNDED_WIDTH"]

#: The width results get where stdout is no terminal: wide enough that no table is cut.
UNBOUNDED_WIDTH = 100_000
#: What ``--format`` accepts.
FORMATS = ("table", "markdown", "csv", "json")
FORMAT_HELP = ("How results are printed: table (rich), markdown, csv (the tables' rows) or json "
               "(the record results.json holds). Never cut to the terminal's width when piped.")


class _ResultConsole(Console):
    """A console that, where its file is no terminal, is as wide as its widest line."""

    @property
    def size(self) -> ConsoleDimensions:  # type: ignore[override]
        size = Console.size.fget(self)  # type: ignore[attr-defined]
        if self._width is None and not self.is_terminal:
            return ConsoleDimensions(UNBOUNDED_WIDTH, size.height)
        return size

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]


#: Tables and results (what a user may pipe).
out = _ResultConsole(soft_wrap=True)
#: Progress bars, warnings and errors.
err = Console(stderr=True, soft_wrap=True)

_format = {"name": "table"}


def output_format() -> str:
    """The format results are printed in now (one of :data:`FORMATS`)."""
    return _format["name"]


@contextmanager
def formatted(name: str) -> Iterator[None]:
    """Print results in format ``name`` (one of :data:`FORMATS`) inside the block."""
    if name not in FORMATS:
        from objm.errors import ConfigError

        raise ConfigError(f"unknown --format {name!r}", hint=f"choose one of {', '.join(FORMATS)}")
    before, _format["name"] = _format["name"], name
    try:
        yield
    finally:
        _format["name"] = before


def _plain(cell: Any) -> str:
    from rich.text import Text

    if isinstance(cell, Text):
        return cell.plain
    if isinstance(cell, str):
        return Text.from_markup(cell).plain
    return str(cell)


def table_cells(table: Any) -> tuple[list[str], list[list[str]]]:
    """A :class:`rich.table.Table`'s header and body rows as plain text (markup removed)."""
    header = [_plain(c.header) for c in table.columns]
    if not any(header):  # a key/value table without a header row
        header = ["field"] + ["value"] * (len(header) - 1)
    cols = [[_plain(c) for c in col._cells] for col in table.columns]
    return header, [list(row) for row in zip(*cols)] if cols else []


def _write(text: str) -> None:
    out.file.write(text)
    out.file.flush()


def emit_table(table: Any) -> None:
    """Print a result table in the chosen format: rich, Markdown (a title line, then the
    table), CSV (header then rows) — or nothing for JSON, whose record holds the values."""
    name = output_format()
    if name == "table":
        out.print(table)
        return
    if name == "json":
        return
    header, rows = table_cells(table)
    if name == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
        _write(buf.getvalue())
        return
    esc = lambda s: s.replace("|", "\\|").replace("\n", " ")  # noqa: E731 - a one-line escape
    lines = [f"**{_plain(table.title)}**", ""] if table.title else []
    lines.append("| " + " | ".join(esc(h) or " " for h in header) + " |")
    lines.append("|" + "---|" * len(header))
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    _write("\n".join(lines) + "\n\n")


def emit_json(record: Any) -> None:
    """Print ``record`` as JSON on stdout (indented, keys in their order)."""
    _write(json.dumps(record, indent=2, default=str) + "\n")


def note(message: str, **kwargs: Any) -> None:
    """A line beside the results (a warning, where results.json is): on stdout with the
    rich tables, on stderr in the machine formats so that stdout parses."""
    (out if output_format() == "table" else err).print(message, **kwargs)


def progress(transient: bool = False) -> Progress:
    """A progress bar for long work (counts, rate-free ETA), drawn on stderr."""
    return Progress(
        SpinnerColumn(),
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=err,
        transient=transient,
    )


def percent(fraction: float | None) -> str:
    """A fraction as a table cell: ``0.125`` → ``12.5%``, None → ``n/a``."""
    return "n/a" if fraction is None else f"{100 * fraction:.1f}%"
