"""One stage's counts and clock (:class:`StageState`), and what a progress sink answers (:class:`ProgressSink`).

:mod:`objm.runs.progress` keeps the states; :mod:`objm.runs.progress_display` draws them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

__all__ = ["StageState", "ProgressSink", "duration"]


def duration(seconds: float) -> str:
    """``8s``, ``1m05s``, ``2h03m``."""
    s = int(round(max(0.0, seconds)))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


@dataclass
class StageState:
    """One stage's counts and clock.

    Attributes:
        name: the stage (``problems``, ``rendering``, ``embedding``, ``matching``…).
        unit: what it counts (``problems``, ``scenes``, ``crops``…).
        total: how many there are to do (None: not known; it may grow as work arrives).
        done: how many are done (including an earlier run's, for a resumed run).
        counts: named counters shown beside it (``cache_hits``, ``failed``…).
        started, ended: ``time.perf_counter()`` when it started and ended (None: not yet).
        first_done: ``done`` when it started (the rate and ETA count only this run's work).
        busy_seconds, busy_done: time measured inside the work itself, and what it did in it
            (the rate of a stage that interleaves with others, e.g. crops per second of the model).
        setup: seconds of one-off work inside it that is not its rate's (``model_load``).
        stopped: it ended because the work stopped (an error, an interrupt), not because it was done.
    """

    name: str
    unit: str = "items"
    total: int | None = None
    done: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    started: float | None = None
    ended: float | None = None
    first_done: int = 0
    busy_seconds: float = 0.0
    busy_done: int = 0
    setup: dict[str, float] = field(default_factory=dict)
    stopped: bool = False

    def elapsed(self, now: float | None = None) -> float:
        """Seconds since it started (until it ended)."""
        if self.started is None:
            return 0.0
        end = self.ended if self.ended is not None else (time.perf_counter() if now is None else now)
        return max(0.0, end - self.started)

    def rate(self, now: float | None = None) -> float | None:
        """Units per second of this run's work (inside the work where that was measured); None before any."""
        if self.busy_seconds > 0 and self.busy_done > 0:
            return self.busy_done / self.busy_seconds
        work, elapsed = self.done - self.first_done, self.elapsed(now)
        return work / elapsed if work > 0 and elapsed > 0 else None

    def eta(self, now: float | None = None) -> float | None:
        """Seconds left at the pace so far (wall clock); None where the total or the pace is unknown."""
        work, elapsed = self.done - self.first_done, self.elapsed(now)
        if self.total is None or self.ended is not None or work <= 0 or elapsed <= 0 or self.done >= self.total:
            return None
        return max(0, self.total - self.done) * elapsed / work

    def count_text(self) -> str:
        """``120/319 crops`` (``120 crops`` without a total)."""
        return f"{self.done}/{self.total} {self.unit}" if self.total is not None else f"{self.done} {self.unit}"

    def rate_text(self, now: float | None = None) -> str:
        """``24.1 crops/s`` (empty before any work)."""
        rate = self.rate(now)
        return "" if rate is None else f"{rate:.1f} {self.unit}/s"

    def counts_text(self) -> str:
        """``cache hits 40, failed 1, model load 6.2s`` (counters in the order they first appeared, then setup)."""
        return ", ".join([f"{k.replace('_', ' ')} {v}" for k, v in self.counts.items()]
                         + [f"{k.replace('_', ' ')} {v:.1f}s" for k, v in self.setup.items()])

    def describe(self, now: float | None = None) -> str:
        """One line: counts, percentage, rate, counters and (while running) the ETA."""
        parts = [self.count_text() + (f" ({100 * self.done / self.total:.0f}%)" if self.total else "")]
        parts += [t for t in (self.rate_text(now), self.counts_text()) if t]
        eta = self.eta(now)
        if eta is not None:
            parts.append(f"eta {duration(eta)}")
        return ", ".join(parts)

    def summary(self) -> str:
        """The ``run.log`` line: ``10/10 problems in 2.3 s, 4.3 problems/s, failed 0``."""
        parts = [f"{self.count_text()} in {self.elapsed():.1f} s"]
        parts += [t for t in (self.rate_text(), self.counts_text()) if t]
        return ", ".join(parts)


class ProgressSink(Protocol):
    """Where stage events go: a display, a log, a test's record."""

    def open(self) -> None: ...

    def started(self, state: StageState) -> None: ...

    def updated(self, state: StageState) -> None: ...

    def finished(self, state: StageState) -> None: ...

    def close(self) -> None: ...
