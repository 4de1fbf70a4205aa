"""Append-only JSON-lines logs of a run (``problems.jsonl``, ``failures.jsonl``), flushed in batches.

:class:`ProblemLog` writes whole lines and fsyncs them, so a killed run leaves a file a
tolerant reader (:func:`objm.runs.resume.read_sealed_records`) can resume from;
:class:`~objm.runs.rundir.RunDir` hands them out (``problem_log``, ``failure_log``).
"""

from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path
from typing import Any

from objm.errors import OutputError
from objm.io import atomic as objm_io
from objm.runs.resume import seal

__all__ = ["ProblemLog", "FLUSH_EVERY", "FLUSH_SECONDS"]

#: Records a log buffers before it writes them (a crash loses at most these, redone on resume).
FLUSH_EVERY = 200
#: … or after this many seconds, whichever comes first.
FLUSH_SECONDS = 1.0


def _disk_error(path: Path, exc: OSError, saved: int) -> OutputError:
    """The one-line error of a failed write to a run directory's log (disk full, …)."""
    why = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
    return OutputError(
        f"cannot write {path}: {why}; nothing already saved is lost ({saved} line(s) written by this run are "
        f"kept, and the records not yet flushed are redone by a rerun)",
        hint="free space, then rerun the same command with the same hydra.run.dir to resume")


class ProblemLog:
    """Appends records to a JSON-lines log (``problems.jsonl``…), flushing in batches.

    Each flush writes whole lines and fsyncs, so a crash loses at most the records of
    the last second, which a resumed run recomputes. A write that fails (disk full) is
    undone (the file is cut back to its last whole line) and raised as one
    :class:`~objm.errors.OutputError`; the log then stops writing.

    Args:
        path: the ``problems.jsonl`` file.
        flush_every: flush after this many records (default :data:`FLUSH_EVERY`) …
        flush_seconds: … or this many seconds, whichever comes first.
        sealed: ``(config_hash, config_knobs)``: seal each record (:func:`objm.runs.resume.seal`).
    """

    def __init__(self, path: Path, flush_every: int | None = None, flush_seconds: float | None = None,
                 sealed: tuple[str, dict[str, Any]] | None = None) -> None:
        self.path = path
        self._buffer: list[str] = []
        self._flush_every = FLUSH_EVERY if flush_every is None else flush_every
        self._flush_seconds = FLUSH_SECONDS if flush_seconds is None else flush_seconds
        self._last = time.monotonic()
        self._sealed = sealed
        self._broken = False
        self.written = 0

    def add(self, record: dict[str, Any]) -> None:
        """Queue one record (flushed soon)."""
        if self._sealed is not None:
            record = seal(record, *self._sealed)
        self._buffer.append(json.dumps(record, separators=(",", ":")))
        if len(self._buffer) >= self._flush_every or time.monotonic() - self._last >= self._flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write queued records to disk.

        Raises:
            OutputError: the write failed (e.g. ``ENOSPC``); what was flushed before stays.
        """
        if not self._buffer or self._broken:
            return
        data = ("\n".join(self._buffer) + "\n").encode("utf-8")
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
            try:
                start = os.fstat(fd).st_size
                try:
                    objm_io.write_all(fd, data)
                except OSError:
                    try:  # leave no torn line behind
                        os.ftruncate(fd, start)
                    except OSError:
                        pass
                    raise
            finally:
                os.close(fd)
        except OSError as exc:
            self._broken = True
            self._buffer.clear()
            raise _disk_error(self.path, exc, self.written) from exc
        self.written += len(self._buffer)
        self._buffer.clear()
        self._last = time.monotonic()

    def __enter__(self) -> "ProblemLog":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.flush()
