"""The rich consoles objm prints to: results on stdout, progress and messages on stderr."""

from __future__ import annotations

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["out", "err", "progress", "percent"]

#: Tables and results (what a user may pipe).
out = Console(soft_wrap=True)
#: Progress bars, warnings and errors.
err = Console(stderr=True, soft_wrap=True)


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
