"""The run directory: ``config.yaml``, ``overrides.yaml``, ``problems.jsonl``, ``results.json``.

Writes are atomic (``results.json``, ``config.yaml``) or append-only with a tolerant
reader (``problems.jsonl``), so a killed run leaves nothing that looks complete and a
rerun into the same directory resumes where it stopped.

Nothing reused is believed unchecked: each ``problems.jsonl`` line is sealed with the
run's config hash and a checksum (:mod:`objm.runs.resume`), and on resume its counts are
re-derived from its assignment; ``results.json`` is reused only under the same config
hash. One run at a time holds the directory (:mod:`objm.runs.lock`), and a non-empty folder
that is not an objm run directory is refused rather than written into. The line logs
(:class:`~objm.runs.problem_log.ProblemLog`) live in :mod:`objm.runs.problem_log`.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import os
from pathlib import Path
from typing import Any, Iterable

import yaml

from objm.errors import ConfigError, DataError, OutputError
from objm.io.atomic import atomic_write_json, atomic_write_text
from objm.io.strict_yaml import load_yaml
from objm.runs.problem_log import FLUSH_EVERY, FLUSH_SECONDS, ProblemLog
from objm.runs.resume import PROBLEM_FIELDS  # noqa: F401  (re-exported: it used to live here)
from objm.runs.resume import config_hash, config_knobs, read_sealed_records, verify_problem_record
from objm.runs.lock import LOCK, run_dir_lock

__all__ = ["RunDir", "ProblemLog", "RESULTS_SCHEMA_VERSION", "PRESENTATION_KNOBS", "RESULT_NEUTRAL_KNOBS",
           "read_results", "refuse_foreign_dir", "verify_problem_record"]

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
#: Top-level knobs left out of the config hash that seals resume state: they change neither
#: a problem nor its score (a shard's lines are the unsharded run's lines of those problems).
RESULT_NEUTRAL_KNOBS = (*PRESENTATION_KNOBS, "shard")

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
        refuse_foreign_dir(self.path)
        cfg_path = self.path / CONFIG
        resumed = False
        if cfg_path.exists():
            old = _read_config(cfg_path)
            if old is None:  # objm writes it atomically: this is not objm's file
                raise ConfigError(f"the run directory {self.path} holds a {CONFIG} that is not an objm run's config",
                                  hint="choose a new hydra.run.dir=DIR, or delete that directory to start over")
            ignore = tuple(ignore)
            changes = _diff(_without(old, ignore), _without(config, ignore))
            if changes:
                shown = "; ".join(changes[:3]) + (f"; … {len(changes) - 3} more" if len(changes) > 3 else "")
                raise ConfigError(
                    f"the run directory {self.path} holds a run with a different config ({shown})",
                    hint="choose a new hydra.run.dir=DIR, or delete that directory to start over",
                )
            resumed = True
        try:
            atomic_write_text(cfg_path, yaml.safe_dump(config, sort_keys=False))
            atomic_write_text(self.path / OVERRIDES, yaml.safe_dump(list(overrides), sort_keys=False))
        except OSError as exc:
            raise OutputError(f"cannot write {cfg_path}: {exc.strerror or exc}",
                              hint="free space or choose another hydra.run.dir=DIR") from exc
        return resumed

    @staticmethod
    def seal_for(config: dict[str, Any]) -> tuple[str, dict[str, Any]]:
        """``(config_hash, config_knobs)`` that tie this config's resume state to it (:mod:`objm.runs.resume`)."""
        return config_hash(config, RESULT_NEUTRAL_KNOBS), config_knobs(config, RESULT_NEUTRAL_KNOBS)

    def lock(self, command: str | None = None) -> Any:
        """Hold the directory for one run (a context manager; see :mod:`objm.runs.lock`).

        Refuses, before anything is written, a non-empty folder that is not an objm run
        directory and a directory another live run holds.
        """
        refuse_foreign_dir(self.path)
        return run_dir_lock(self.path, command)

    def finished_problems(self, config: dict[str, Any], ids: set[str] | None = None) -> dict[str, dict[str, Any]]:
        """Verified records already in ``problems.jsonl``, by problem id.

        A truncated line (a run killed mid-write) is dropped. A line is reused only if it
        is sealed with this config's hash and its checksum holds, its id is one of ``ids``
        (where the dataset numbers its problems) and its counts follow from its assignment
        (:func:`verify_problem_record`). Other lines are dropped (the file is rewritten
        without them) and their problems scored again; a warning says how many.

        Args:
            config: the resolved config of this run.
            ids: the problem ids this config generates (None: not known without building).

        Raises:
            ConfigError: the file holds lines of another config (named in the message).
        """
        chash, knobs = self.seal_for(config)
        return read_sealed_records(self.problems_path, key=lambda r: str(r["id"]), chash=chash, knobs=knobs,
                                   verify=lambda r: verify_problem_record(r, ids), what="problem")

    def problem_log(self, config: dict[str, Any]) -> ProblemLog:
        """An appender for new problem records, sealed for ``config``."""
        # This module's FLUSH_* (re-exported from objm.runs.problem_log), read at each call.
        return ProblemLog(self.problems_path, flush_every=FLUSH_EVERY, flush_seconds=FLUSH_SECONDS,
                          sealed=self.seal_for(config))

    @property
    def failures_path(self) -> Path:
        return self.path / FAILURES

    def failure_log(self) -> ProblemLog:
        """An appender for problems the dataset could not build; restarted by each run."""
        if self.failures_path.exists():
            self.failures_path.unlink()  # failed problems are retried, so old failures are stale
        return ProblemLog(self.failures_path, flush_every=1, flush_seconds=FLUSH_SECONDS)

    def write_results(self, results: dict[str, Any]) -> Path:
        """Write ``results.json`` atomically; returns its path.

        Raises:
            OutputError: it cannot be written (disk full…); the old file, if any, is unchanged.
        """
        try:
            atomic_write_json(self.results_path, results)
        except OSError as exc:
            why = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
            raise OutputError(
                f"cannot write {self.results_path}: {why}; nothing scored is lost (every scored problem is in "
                f"{self.problems_path.name}, and a rerun writes {RESULTS} without scoring them again)",
                hint="free space, then rerun the same command with the same hydra.run.dir") from exc
        return self.results_path

    def reusable_results(self, config: dict[str, Any], *, ignore: Iterable[str] = ()) -> dict[str, Any] | None:
        """The results of a finished run of exactly ``config``, or None if it must be (re)computed.

        A finished job of a rerun sweep is reused only when every check passes, because a
        reused result is never looked at again: ``results.json`` parses and says
        ``status: complete`` with no failed problems, its metrics add up, ``config.yaml``
        equals ``config`` (``ignore`` aside), its ``config_hash`` is this config's, and
        ``problems.jsonl`` holds exactly the verified records the metrics were computed
        from. Anything else (a truncated or hand-edited file, a run killed after writing
        problems) returns None, and the caller recomputes the results from
        ``problems.jsonl``, rebuilding only problems not in it.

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
        old = _read_config(self.path / CONFIG)
        ignore = tuple(ignore)
        if old is None or _diff(_without(old, ignore), _without(config, ignore)):
            return None  # another config: prepare() reports it
        metrics = results["metrics"]
        if (results.get("status") != "complete" or results.get("schema_version") != RESULTS_SCHEMA_VERSION
                or results.get("failures") or not _metrics_add_up(metrics)):
            return None
        if results.get("config_hash") != self.seal_for(config)[0]:
            log.warning("%s was not written by this config (config hash %s): recomputing it",
                        self.results_path, results.get("config_hash"))
            return None
        try:
            records = self.finished_problems(config)
        except ConfigError:
            return None  # a foreign problems.jsonl: the run proper refuses it
        if (len(records) != results["n_problems"]
                or sum(int(r["correct"]) for r in records.values()) != metrics["correct"]
                or sum(int(r["valid"]) for r in records.values()) != metrics["valid"]):
            log.warning("%s does not match %s; recomputing it", self.results_path, self.problems_path)
            return None
        if results.get("command", "run") == "run" and _open_world_differs(metrics, records.values()):
            return None  # open-world figures absent (an older objm) or edited: recomputed from the records
        return results

    def read_results(self) -> dict[str, Any] | None:
        """A complete, valid ``results.json``, or None if absent.

        Raises:
            DataError: the file exists but is truncated or malformed.
        """
        return read_results(self.results_path) if self.results_path.exists() else None


def _read_config(path: Path) -> dict[str, Any] | None:
    """A run directory's ``config.yaml`` as a mapping, or None if unreadable, not YAML or ambiguous.

    Read strictly (a duplicate key is not objm's file: objm writes it atomically, once).
    """
    try:
        old = load_yaml(path)
    except DataError:
        return None
    return old if isinstance(old, dict) else None


def _open_world_differs(metrics: dict[str, Any], records: Iterable[dict[str, Any]]) -> bool:
    """True if ``metrics`` lack the open-world figures the verified records give, or state others."""
    from objm.method.metrics import open_world_metrics
    from objm.runs.resume import summed_open_world

    try:
        expected = open_world_metrics(summed_open_world(records))
    except DataError:
        return True
    return any(k not in metrics or metrics[k] != v for k, v in expected.items())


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


def refuse_foreign_dir(path: str | os.PathLike) -> None:
    """Refuse a non-empty folder that is not an objm run directory, before anything is written in it.

    An objm run directory holds ``config.yaml`` (the resolved config; :meth:`RunDir.prepare`
    then checks it is this run's). A folder without it may hold only what Hydra and objm
    write before that (``.hydra/``, ``*.log``, the lock); anything else — a user's own
    ``results.json`` — means it is someone else's folder, and objm will not overwrite it.

    Raises:
        ConfigError: naming the folder and what it holds (exit code 2).
    """
    path = Path(path)
    if not path.is_dir() or (path / CONFIG).is_file():
        return
    foreign = sorted(p.name for p in path.iterdir()
                     if not (p.name in (".hydra", LOCK) or p.name.startswith(".objm-")
                             or (p.name.endswith(".log") and p.is_file())))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f", … {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ConfigError(f"hydra.run.dir={path} is a non-empty folder that is not an objm run directory "
                          f"(it holds {shown}): objm will not write into it",
                          hint="choose a new or empty directory with hydra.run.dir=DIR")
