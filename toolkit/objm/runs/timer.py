"""Seconds per stage of a run (``problems``, ``prepare``, ``similarity``, ``assignment``, ``scoring``, …).

One timer for every command: a stage's time is added by a ``with timer.time(stage):``
block, by :meth:`StageTimer.add` (seconds measured elsewhere), or by :meth:`StageTimer.lap`
for consecutive stages of a loop (each lap ends where the next begins, so nothing
between stages goes uncounted).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

__all__ = ["StageTimer"]


class StageTimer:
    """Seconds spent per stage, summed over every time the stage ran.

    Attributes:
        seconds: stage → seconds, in the order the stages first ran (or were named).
    """

    def __init__(self, stages: Iterable[str] = ()) -> None:
        """Start with ``stages`` at 0 s (so they appear even when they never run)."""
        self.seconds: dict[str, float] = {stage: 0.0 for stage in stages}
        self._started = time.perf_counter()
        self._mark = self._started

    def add(self, stage: str, seconds: float) -> None:
        """Add ``seconds`` to ``stage``."""
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds

    @contextmanager
    def time(self, stage: str) -> Iterator[None]:
        """A context manager that adds its duration to ``stage`` (also when it raises)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - t0)

    def restart_lap(self) -> None:
        """Start the next lap now (the time since the last lap is counted to no stage)."""
        self._mark = time.perf_counter()

    def lap(self, stage: str) -> None:
        """Add the time since the previous lap (or :meth:`restart_lap`, or construction) to ``stage``."""
        now = time.perf_counter()
        self.add(stage, now - self._mark)
        self._mark = now

    def elapsed(self) -> float:
        """Seconds since the timer was made."""
        return time.perf_counter() - self._started

    def rounded(self, digits: int = 4) -> dict[str, float]:
        """``seconds`` rounded, as results.json's ``timings_s`` holds them."""
        return {stage: round(value, digits) for stage, value in self.seconds.items()}
