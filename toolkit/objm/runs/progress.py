"""Staged progress of a command's work: counts, rates and ETAs on stderr, and a summary in ``run.log``.

A command opens :class:`Stages` around its work; whatever does the work — the core's loops,
the embedding cache, a dataset that renders — reports to :func:`stage`, the current
:class:`Stages`' stage of that name (outside any :class:`Stages` a stage that goes nowhere).
No plugin contract changes: a plugin that reports nothing has no stage of its own, and one
that wants a stage imports this module (``objm.runs.progress.stage("rendering", unit="scenes")``)::

    with Stages(show=True) as stages:
        built = stages.stage("problems", total=20, unit="problems")
        for problem in problems:
            built.advance(1)

What is drawn, on stderr, is the sink's (:class:`ProgressSink`): :class:`RichSink` (bars with
done/total, rate, counters, elapsed time and ETA) where stderr is a terminal, else
:class:`PlainSink` (a plain line when a stage starts, every ``interval`` seconds while it moves,
and when it ends: no control characters in a log). ``OBJM_PROGRESS=auto|bar|plain|off`` overrides
the choice; :func:`sink_override` hands every :class:`Stages` opened inside it one sink (tests use
:class:`RecordingSink`). When the outermost :class:`Stages` closes, one line per stage (counts,
time, rate, counters) goes to the ``objm.stages`` logger, for ``run.log`` only
(:data:`objm.runs.runlog.FILE_ONLY`). The sinks live in :mod:`objm.runs.progress_display`, a stage's
state in :mod:`objm.runs.stage_state`; both are re-exported here.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

import numpy as np

from objm.runs.progress_display import MODES, PlainSink, RecordingSink, RichSink, choose_sink
from objm.runs.runlog import FILE_ONLY
from objm.runs.stage_state import ProgressSink, StageState

__all__ = ["StageState", "Stage", "Stages", "ProgressSink", "RichSink", "PlainSink", "RecordingSink",
           "choose_sink", "sink_override", "stage", "current", "reported_batches", "MODES"]

log = logging.getLogger("objm.stages")


class Stage:
    """A handle on one stage: advance it, grow its total, count things; it starts at its first report."""

    def __init__(self, owner: Stages | None, state: StageState) -> None:
        self._owner = owner
        self.state = state

    @property
    def watched(self) -> bool:
        """Whether a sink draws this stage (work may then be cut finer, so that the display moves)."""
        return self._owner is not None and self._owner.sink is not None

    def _emit(self, event: str) -> None:
        sink = self._owner.sink if self._owner is not None else None
        if sink is not None:
            getattr(sink, event)(self.state)

    def start(self) -> Stage:
        """Start the clock (once; reports start it too)."""
        st = self.state
        if st.started is None:
            st.started, st.first_done = time.perf_counter(), st.done
            self._emit("started")
        return self

    def advance(self, n: int = 1, *, seconds: float | None = None, **counts: int) -> None:
        """``n`` more done (``seconds``: the time the work itself took), and counters to add to."""
        self.start()
        st = self.state
        st.done += int(n)
        if seconds is not None:
            st.busy_seconds += float(seconds)
            st.busy_done += int(n)
        for k, v in counts.items():
            st.counts[k] = st.counts.get(k, 0) + int(v)
        self._emit("updated")

    def add_setup(self, name: str, seconds: float) -> None:
        """One-off seconds inside the stage (``model_load``), shown beside it and not part of its rate."""
        if seconds > 0:
            self.state.setup[name] = self.state.setup.get(name, 0.0) + float(seconds)

    def count(self, **counts: int) -> None:
        """Add to counters without advancing."""
        self.advance(0, **counts)

    def add_total(self, n: int) -> None:
        """``n`` more to do (work that arrives piece by piece, e.g. each chunk's crops)."""
        self.state.total = (self.state.total or 0) + int(n)
        if self.state.started is None:
            self.start()  # the first line shows the total
        else:
            self._emit("updated")

    def set_total(self, n: int | None) -> None:
        """The total, now known."""
        self.state.total = None if n is None else int(n)
        if self.state.started is not None:
            self._emit("updated")

    def finish(self) -> None:
        """Stop the clock (once)."""
        if self.state.started is not None and self.state.ended is None:
            self.state.ended = time.perf_counter()
            self._emit("finished")


_ACTIVE: ContextVar[Stages | None] = ContextVar("objm_stages", default=None)
_OVERRIDE: ContextVar[ProgressSink | None] = ContextVar("objm_progress_sink", default=None)


class Stages:
    """The stages of one command's work (a context manager; :func:`stage` reports to the open one).

    Opened inside another, it joins that one (``with`` gives the outer :class:`Stages`), so a helper
    that opens its own (:func:`objm.embedding.crops.embed_crops`) adds to its caller's display.

    Args:
        show: draw the progress (:func:`choose_sink`); False: only the ``run.log`` summary.
        sink: draw it with this sink instead (:func:`sink_override` wins over both).
        summarise: log each stage's summary when the outermost one closes.
    """

    def __init__(self, show: bool = True, sink: ProgressSink | None = None, summarise: bool = True) -> None:
        self._show, self._sink_arg, self._summarise = show, sink, summarise
        self.sink: ProgressSink | None = None
        self._stages: dict[str, Stage] = {}
        self._token: Any = None
        self._outer: Stages | None = None

    def __enter__(self) -> Stages:
        active = _ACTIVE.get()
        if active is not None:
            self._outer = active
            return active
        self.sink = _OVERRIDE.get() or self._sink_arg or (choose_sink() if self._show else None)
        if self.sink is not None:
            self.sink.open()
        self._token = _ACTIVE.set(self)
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if self._outer is not None:
            return
        _ACTIVE.reset(self._token)
        for s in self._stages.values():
            if s.state.ended is None:
                s.state.stopped = exc_type is not None
            s.finish()
        if self.sink is not None:
            self.sink.close()
        if self._summarise:  # in the order the stages started
            for state in sorted((s for s in self.states if s.started is not None), key=lambda s: s.started):
                log.info("stage %s%s: %s", state.name, " (stopped)" if state.stopped else "", state.summary(),
                         extra=FILE_ONLY)

    def stage(self, name: str, total: int | None = None, unit: str = "items", done: int = 0) -> Stage:
        """The stage ``name``, made (not yet started) on first use; ``total``/``unit``/``done`` set then."""
        if self._outer is not None:
            return self._outer.stage(name, total, unit, done)
        if name not in self._stages:
            self._stages[name] = Stage(self, StageState(name, unit=unit, total=total, done=done))
        return self._stages[name]

    @property
    def states(self) -> list[StageState]:
        """Every stage's state, in the order the stages were made."""
        return [s.state for s in self._stages.values()]


def current() -> Stages | None:
    """The open :class:`Stages`, or None."""
    return _ACTIVE.get()


def stage(name: str, total: int | None = None, unit: str = "items", done: int = 0) -> Stage:
    """The open :class:`Stages`' stage ``name`` (:meth:`Stages.stage`); outside any, a stage that goes nowhere."""
    active = _ACTIVE.get()
    if active is None:
        return Stage(None, StageState(name, unit=unit, total=total, done=done))
    return active.stage(name, total, unit, done)


@contextmanager
def sink_override(sink: ProgressSink | None) -> Iterator[ProgressSink | None]:
    """Every :class:`Stages` opened inside the block draws to ``sink`` (e.g. a :class:`RecordingSink`)."""
    token = _OVERRIDE.set(sink)
    try:
        yield sink
    finally:
        _OVERRIDE.reset(token)


def reported_batches(encode: Callable[[list[Any]], Any], items: Sequence[Any], st: Stage, *,
                     setup: Callable[[], float] | None = None, step: int = 64, target_seconds: float = 2.0,
                     max_step: int = 4096) -> np.ndarray:
    """``encode(items)`` as ``(n, d)`` float32, advancing ``st`` as it goes.

    Where a sink draws the stage the items go in slices of a multiple of ``step`` (sized to take
    about ``target_seconds`` each), so that the display moves during a long pass; a model that
    batches by a divisor of ``step`` sees the same batches as in one call. Unwatched, one call.

    Args:
        encode: items → ``(n, d)`` array.
        items: the items.
        st: the stage to advance.
        setup: seconds of model loading so far (:class:`~objm.protocols.TimedModelLoad`'s
            ``load_seconds``): what a call adds to it is shown as ``model_load``, not counted in the rate.
    """
    items = list(items)
    if not items:
        return np.asarray(encode(items), dtype=np.float32)
    parts, i, size = [], 0, len(items) if not st.watched or len(items) <= step else step
    while i < len(items):
        part = items[i:i + size]
        loaded = setup() if setup is not None else 0.0
        t = time.perf_counter()
        parts.append(np.asarray(encode(part), dtype=np.float32))
        dt = time.perf_counter() - t
        load = max(0.0, (setup() if setup is not None else 0.0) - loaded)
        st.add_setup("model_load", load)
        st.advance(len(part), seconds=max(0.0, dt - load))
        i += len(part)
        if dt - load > 0 and size < len(items):
            size = int(min(max_step, max(step, step * round(target_seconds * len(part) / (dt - load) / step))))
    return parts[0] if len(parts) == 1 else np.concatenate(parts)
