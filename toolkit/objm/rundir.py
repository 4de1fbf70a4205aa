"""The run directory: ``config.yaml``, ``overrides.yaml``, ``problems.jsonl``, ``results.json``.

Writes are atomic (``results.json``, ``config.yaml``) or append-only with a tolerant
reader (``problems.jsonl``), so a killed run leaves nothing that looks complete and a
rerun into the same directory resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Iterable

import yaml

from objm.errors import ConfigError, DataError, OutputError
from objm.io import atomic_write_json, atomic_write_text, read_appended_records

__all__ = ["RunDir", "ProblemLog", "RESULTS_SCHEMA_VERSION", "PRESENTATION_KNOBS", "read_results"]

CONFIG = "config.yaml"
OVERRIDES = "overrides.yaml"
PROBLEMS = "problems.jsonl"
FAILURES = "failures.jsonl"
RESULTS = "results.json"
#: Bumped when results.json changes shape; readers check it.
RESULTS_SCHEMA_VERSION = 1
#: Top-level knobs that change what a run draws, not what it computes: a rerun may change
#: them without being "another config" (resume and reuse ignore them; so does `objm report`).
PRESENTATION_KNOBS = ("plots", "plot_problems", "plot_problem")
#: Fields every problems.jsonl line has (DESIGN.md, "Configuration and CLI").
PROBLEM_FIELDS = ("id", "source", "target", "source_labels", "target_labels", "assignment", "correct", "valid")

log = logging.getLogger("objm.run")


def _diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in sorted(set(old) | set(new), key=str):
            path = f"{prefix}.{key}" if prefix else str(key)
            if key not in old:
                out.append(f"{path} added")
            elif key not in new:
                out.append(f"{path} removed")
            else:
                out.extend(_diff(old[key], new[key], path))
        return out
    return [] if old == new else [f"{prefix}: {old!r} → {new!r}"]


def _without(config: Any, keys: Iterable[str]) -> Any:
    """``config`` without the top-level ``keys`` (for comparisons that ignore them)."""
    if not isinstance(config, dict):
        return config
    drop = set(keys)
    return {k: v for k, v in config.items() if k not in drop}


class ProblemLog:
    """Appends problem records to ``problems.jsonl``, flushing in batches.

    Each flush writes whole lines and fsyncs, so a crash loses at most the records of
    the last second, which a resumed run recomputes.

    Args:
        path: the ``problems.jsonl`` file.
        flush_every: flush after this many records …
        flush_seconds: … or this many seconds, whichever comes first.
    """

    def __init__(self, path: Path, flush_every: int = 200, flush_seconds: float = 1.0) -> None:
        self.path = path
        self._buffer: list[str] = []
        self._flush_every = flush_every
        self._flush_seconds = flush_seconds
        self._last = time.monotonic()
        self.written = 0

    def add(self, record: dict[str, Any]) -> None:
        """Queue one record (flushed soon)."""
        self._buffer.append(json.dumps(record, separators=(",", ":")))
        if len(self._buffer) >= self._flush_every or time.monotonic() - self._last >= self._flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write queued records to disk."""
        if not self._buffer:
            return
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write("\n".join(self._buffer) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        self.written += len(self._buffer)
        self._buffer.clear()
        self._last = time.monotonic()

    def __enter__(self) -> "ProblemLog":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.flush()


class RunDir:
    """One run's directory.

    Args:
        path: the directory (created if missing).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the run directory {self.path}: {exc.strerror}",
                              hint="choose another with hydra.run.dir=DIR") from exc

    @property
    def results_path(self) -> Path:
        return self.path / RESULTS

    @property
    def problems_path(self) -> Path:
        return self.path / PROBLEMS

    def prepare(self, config: dict[str, Any], overrides: Iterable[str], *, ignore: Iterable[str] = ()) -> bool:
        """Record the run's config; refuse to resume a directory holding another config.

        Args:
            config: the resolved config (without the ``hydra`` node).
            overrides: the command-line overrides.
            ignore: top-level keys that may differ from the recorded config (presentation
                knobs such as ``plots``); the new values are recorded.

        Returns:
            True if the directory already held this run (a resume).

        Raises:
            ConfigError: the directory holds a run with a different config.
        """
        cfg_path = self.path / CONFIG
        resumed = False
        if cfg_path.exists():
            try:
                old = yaml.safe_load(cfg_path.read_text(encoding="utf-8"))
            except (OSError, yaml.YAMLError):
                old = None
            if isinstance(old, dict):
                ignore = tuple(ignore)
                changes = _diff(_without(old, ignore), _without(config, ignore))
                if changes:
                    shown = "; ".join(changes[:3]) + (f"; … {len(changes) - 3} more" if len(changes) > 3 else "")
                    raise ConfigError(
                        f"the run directory {self.path} holds a run with a different config ({shown})",
                        hint="choose a new hydra.run.dir=DIR, or delete that directory to start over",
                    )
                resumed = True
        atomic_write_text(cfg_path, yaml.safe_dump(config, sort_keys=False))
        atomic_write_text(self.path / OVERRIDES, yaml.safe_dump(list(overrides), sort_keys=False))
        return resumed

    def finished_problems(self) -> dict[str, dict[str, Any]]:
        """Records already in ``problems.jsonl``, by problem id.

        A truncated or corrupt line (a run killed mid-write) is dropped, and the file is
        rewritten without it so later appends start on a clean line.
        """
        return read_appended_records(self.problems_path, key=lambda r: str(r["id"]),
                                     valid=lambda r: all(f in r for f in PROBLEM_FIELDS))

    def problem_log(self) -> ProblemLog:
        """An appender for new problem records."""
        return ProblemLog(self.problems_path)

    @property
    def failures_path(self) -> Path:
        return self.path / FAILURES

    def failure_log(self) -> ProblemLog:
        """An appender for problems the dataset could not build; restarted by each run."""
        if self.failures_path.exists():
            self.failures_path.unlink()  # failed problems are retried, so old failures are stale
        return ProblemLog(self.failures_path, flush_every=1)

    def write_results(self, results: dict[str, Any]) -> Path:
        """Write ``results.json`` atomically; returns its path."""
        atomic_write_json(self.results_path, results)
        return self.results_path

    def reusable_results(self, config: dict[str, Any], *, ignore: Iterable[str] = ()) -> dict[str, Any] | None:
        """The results of a finished run of exactly ``config``, or None if it must be (re)computed.

        A finished job of a rerun sweep is reused only when every check passes, because a
        reused result is never looked at again: ``results.json`` parses and says
        ``status: complete`` with no failed problems, its metrics add up, ``config.yaml``
        equals ``config`` (``ignore`` aside), and ``problems.jsonl`` holds exactly the
        records the metrics were computed from. Anything else (a truncated or hand-edited
        file, a run killed after writing problems) returns None, and the caller recomputes
        the results from ``problems.jsonl``, rebuilding only problems not in it.

        Args:
            config: the resolved config of the run about to start.
            ignore: top-level keys left out of the config comparison.

        Returns:
            The parsed ``results.json``, or None.
        """
        if not self.results_path.exists():
            return None
        try:
            results = read_results(self.results_path)
        except DataError as exc:
            log.warning("%s; recomputing it from %s", exc.message, self.problems_path)
            return None
        try:
            old = yaml.safe_load((self.path / CONFIG).read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError):
            return None
        ignore = tuple(ignore)
        if not isinstance(old, dict) or _diff(_without(old, ignore), _without(config, ignore)):
            return None  # another config: prepare() reports it
        metrics = results["metrics"]
        if (results.get("status") != "complete" or results.get("schema_version") != RESULTS_SCHEMA_VERSION
                or results.get("failures") or not _metrics_add_up(metrics)):
            return None
        records = self.finished_problems()
        if (len(records) != results["n_problems"]
                or sum(int(r["correct"]) for r in records.values()) != metrics["correct"]
                or sum(int(r["valid"]) for r in records.values()) != metrics["valid"]):
            log.warning("%s does not match %s; recomputing it", self.results_path, self.problems_path)
            return None
        return results

    def read_results(self) -> dict[str, Any] | None:
        """A complete, valid ``results.json``, or None if absent.

        Raises:
            DataError: the file exists but is truncated or malformed.
        """
        return read_results(self.results_path) if self.results_path.exists() else None


def _metrics_add_up(metrics: dict[str, Any]) -> bool:
    """True if ``accuracy`` is ``correct / valid`` (None when nothing was valid)."""
    correct, valid, accuracy = metrics.get("correct"), metrics.get("valid"), metrics.get("accuracy")
    if any(isinstance(v, bool) or not isinstance(v, int) for v in (correct, valid)) or not 0 <= correct <= valid:
        return False
    if valid == 0:
        return accuracy is None
    return isinstance(accuracy, (int, float)) and math.isclose(accuracy, correct / valid, rel_tol=0, abs_tol=1e-12)


def read_results(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a ``results.json``.

    Raises:
        DataError: the file is unreadable, truncated, or misses required fields.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path} is not a valid results file ({exc})",
                        hint="rerun the command with the same hydra.run.dir to recompute it") from exc
    metrics = data.get("metrics") if isinstance(data, dict) else None
    if not isinstance(metrics, dict) or not all(k in metrics for k in ("accuracy", "correct", "valid")) \
            or "n_problems" not in data:
        raise DataError(f"{path} lacks metrics.accuracy/correct/valid or n_problems",
                        hint="rerun the command with the same hydra.run.dir to recompute it")
    return data
