"""Where staged progress is drawn: rich bars on a terminal, plain lines elsewhere, a record for tests.

:func:`choose_sink` picks one for objm's stderr console (``OBJM_PROGRESS`` overrides);
:class:`~objm.runs.progress.Stages` sends it each stage's events.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from objm.runs.stage_state import ProgressSink, StageState, duration

__all__ = ["RecordingSink", "PlainSink", "RichSink", "choose_sink", "MODES"]

#: What ``OBJM_PROGRESS`` accepts.
MODES = ("auto", "bar", "plain", "off")


class RecordingSink:
    """Records every event as ``(event, name, done, total, counts)`` (tests, tools)."""

    def __init__(self) -> None:
        self.events: list[tuple[str, str, int, int | None, dict[str, int]]] = []
        self.opened = self.closed = 0

    def open(self) -> None:
        self.opened += 1

    def close(self) -> None:
        self.closed += 1

    def _add(self, event: str, s: StageState) -> None:
        self.events.append((event, s.name, s.done, s.total, dict(s.counts)))

    def started(self, state: StageState) -> None:
        self._add("started", state)

    def updated(self, state: StageState) -> None:
        self._add("updated", state)

    def finished(self, state: StageState) -> None:
        self._add("finished", state)

    def order(self) -> list[str]:
        """The stages in the order they started."""
        return [name for event, name, *_ in self.events if event == "started"]

    def last(self, name: str) -> tuple[str, str, int, int | None, dict[str, int]]:
        """The last event of stage ``name``."""
        return [e for e in self.events if e[1] == name][-1]


class PlainSink:
    """Plain lines on a stream (stderr): when a stage starts, every ``interval`` s while it moves, when it ends.

    Args:
        stream: where to write (None: ``sys.stderr`` at the time of writing).
        interval: seconds between two lines of one stage.
    """

    def __init__(self, stream: TextIO | None = None, interval: float = 10.0) -> None:
        self.stream, self.interval = stream, float(interval)
        self._last: dict[str, float] = {}

    def _write(self, text: str) -> None:
        stream = self.stream or sys.stderr
        stream.write(text + "\n")
        stream.flush()

    def open(self) -> None:
        self._last.clear()

    def close(self) -> None:
        pass

    def started(self, state: StageState) -> None:
        self._last[state.name] = time.perf_counter()
        self._write(f"{state.name}: {state.describe()}")

    def updated(self, state: StageState) -> None:
        now = time.perf_counter()
        if now - self._last.get(state.name, 0.0) >= self.interval:
            self._last[state.name] = now
            self._write(f"{state.name}: {state.describe(now)}")

    def finished(self, state: StageState) -> None:
        self._write(f"{state.name}: {'stopped' if state.stopped else 'finished'}, {state.summary()}")


class RichSink:
    """Rich bars on a console (objm's stderr console): one row per stage, in the order they start."""

    def __init__(self, console: Any = None) -> None:
        from rich.progress import BarColumn, Progress, ProgressColumn, SpinnerColumn, TextColumn, TimeElapsedColumn
        from rich.text import Text

        from objm.console import err

        class _Field(ProgressColumn):
            def __init__(self, text: Callable[[StageState], str], style: str = "") -> None:
                super().__init__()
                self.text, self.style = text, style

            def render(self, task: Any) -> Text:
                state = task.fields.get("state")
                return Text(self.text(state) if state is not None else "", style=self.style)

        def eta(s: StageState) -> str:
            left = s.eta()
            return "" if left is None else f"eta {duration(left)}"

        self._progress = Progress(
            SpinnerColumn(finished_text="[green]✓[/]"), TextColumn("[bold]{task.description}"),
            BarColumn(bar_width=24), _Field(StageState.count_text), _Field(StageState.rate_text, "cyan"),
            _Field(StageState.counts_text, "dim"), TimeElapsedColumn(), _Field(eta),
            console=console if console is not None else err, transient=False, refresh_per_second=8)
        self._tasks: dict[str, Any] = {}

    def open(self) -> None:
        self._progress.start()

    def close(self) -> None:
        self._progress.stop()

    def started(self, state: StageState) -> None:
        self._tasks[state.name] = self._progress.add_task(state.name, total=state.total, completed=state.done,
                                                          state=state)

    def updated(self, state: StageState) -> None:
        task = self._tasks.get(state.name)
        if task is not None:
            self._progress.update(task, total=state.total, completed=state.done)

    def finished(self, state: StageState) -> None:
        task = self._tasks.get(state.name)
        if task is not None:  # a stage without a total is complete at what it did
            self._progress.update(task, total=state.total if state.total is not None else state.done,
                                  completed=state.done)
            self._progress.stop_task(task)


def choose_sink(console: Any = None) -> ProgressSink | None:
    """The sink for the console (objm's stderr): bars on a terminal, plain lines elsewhere.

    ``OBJM_PROGRESS`` overrides: ``bar`` (always bars), ``plain`` (always lines), ``off`` (nothing).

    Raises:
        ConfigError: ``OBJM_PROGRESS`` holds something else.
    """
    mode = (os.environ.get("OBJM_PROGRESS") or "auto").strip().lower()
    if mode not in MODES:
        from objm.errors import ConfigError

        raise ConfigError(f"OBJM_PROGRESS={mode!r} is not one of {', '.join(MODES)}",
                          hint="e.g. export OBJM_PROGRESS=plain (lines instead of bars), or unset it")
    if mode == "off":
        return None
    from objm.console import err

    console = err if console is None else console
    if mode == "bar" or (mode == "auto" and console.is_terminal):
        return RichSink(console)
    return PlainSink(None if console is err else console.file)  # objm's stderr: sys.stderr when written
