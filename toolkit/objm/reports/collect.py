"""Find run directories, validate their ``results.json``, and merge shards.

Any command's run directory is read the same way (``run``, ``classify``,
``rearrange``): ``results.json`` gives ``command``, ``metrics``, ``choices``,
``setting``, ``n_way``, ``weights`` and ``shard``; ``config.yaml`` beside it identifies
the config. A ``results.json`` is trusted only after validation: one that is absent
(a killed job), truncated, malformed, or whose metrics do not add up is listed as
skipped with the reason and the fix, and its cell stays missing.

Shards: runs whose configs are equal except for ``shard`` (and the presentation knobs
``plots``…; Hydra's directories are never in ``config.yaml``) are one benchmark. Their
integer metrics (``correct``, ``valid``, …) and ``n_problems`` are summed and
``accuracy`` is recomputed as ``correct / valid``, which is exactly the unsharded
run's value. A fractional metric without counts is merged as the ``n_problems``-weighted
mean and listed in :attr:`MergedRun.approximate`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

__all__ = ["RunEntry", "Skipped", "MergedRun", "collect", "find_runs", "is_run_dir", "load_run", "merge_runs",
           "config_key", "IGNORED_KEYS"]

RESULTS, CONFIG = "results.json", "config.yaml"
#: Top-level config keys that do not make two runs different benchmarks.
IGNORED_KEYS = ("shard", "plots", "plot_problems", "plot_problem")
_RERUN = "rerun the same command (same hydra.run.dir, or hydra.sweep.dir for a sweep)"
#: Which command's log a run directory holds, when its results.json cannot say.
_LOG_COMMANDS = (("problems.jsonl", "run"), ("predictions.jsonl", "classify"), ("episodes.jsonl", "rearrange"))


def _rerun(path: Path, results: Any = None) -> str:
    """How to finish or recompute ``path``: its real resume command where its records give one."""
    from objm.reports.resume_hint import hydra_command, resume_command

    command = results.get("command") if isinstance(results, dict) else None
    command = command or next((c for log, c in _LOG_COMMANDS if (path / log).is_file()), None) or hydra_command(path)
    line, _ = resume_command(path, command)
    return f"run {line}" if line else _RERUN


@dataclass
class RunEntry:
    """One run directory with a valid ``results.json``.

    Attributes:
        path: the run directory.
        results: its ``results.json``.
        config: its ``config.yaml`` (None if absent or unreadable).
        shard: ``(i, n)`` of a sharded run, else None.
    """

    path: Path
    results: dict[str, Any]
    config: dict[str, Any] | None
    shard: tuple[int, int] | None


@dataclass
class Skipped:
    """A run directory that was not used, and why."""

    path: Path
    reason: str


@dataclass
class MergedRun:
    """One benchmark: a single run, or the merged shards of one config.

    Attributes:
        runs: the run(s) it is made of (shards in shard order).
        metrics: the (merged) metrics.
        n_problems: the (summed) number of problems, where the runs say.
        shards: ``n`` of a sharded benchmark, else None.
        missing_shards: shard indices absent (the result is partial), else empty.
        approximate: metrics merged as a weighted mean rather than exactly.
    """

    runs: list[RunEntry]
    metrics: dict[str, Any]
    n_problems: int | None
    shards: int | None = None
    missing_shards: list[int] = field(default_factory=list)
    approximate: list[str] = field(default_factory=list)

    @property
    def results(self) -> dict[str, Any]:
        """The first run's ``results.json`` (what the shards share: command, choices, setting…)."""
        return self.runs[0].results

    @property
    def config(self) -> dict[str, Any] | None:
        return self.runs[0].config

    @property
    def complete(self) -> bool:
        return not self.missing_shards

    @property
    def random_weights(self) -> bool:
        """True if any of its runs used random (not pretrained) weights."""
        return any(r.results.get("weights") == "random" for r in self.runs)

    @property
    def paths(self) -> list[Path]:
        return [r.path for r in self.runs]


def is_run_dir(path: Path) -> bool:
    """True for a run directory: it has results.json, or config.yaml and overrides.yaml (unfinished)."""
    return (path / RESULTS).is_file() or ((path / CONFIG).is_file() and (path / "overrides.yaml").is_file())


def find_runs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Every run directory at or below ``paths`` (runs, multirun folders, folders of those).

    Hidden folders (``.hydra``, ``.submitit``) are not searched.

    Raises:
        DataError: a path does not exist.
    """
    from objm.errors import DataError

    found: dict[Path, None] = {}
    for given in paths:
        path = Path(given)
        if path.is_file() and path.name == RESULTS:
            path = path.parent
        if not path.is_dir():
            raise DataError(f"{path} is not a directory", hint="give run or multirun directories, e.g. outputs/run-multirun/DATE")
        if is_run_dir(path):
            found[path] = None
            continue
        for root, dirs, _files in os.walk(path):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            here = Path(root)
            if is_run_dir(here):
                found[here] = None
                dirs[:] = []  # a run's own sub-folders (plots/) hold no runs
    return list(found)


def _bad_metrics(results: dict[str, Any]) -> str | None:
    metrics = results.get("metrics")
    if not isinstance(metrics, dict) or not metrics:
        return "has no metrics"
    for key, value in metrics.items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            if not isinstance(value, (dict, list)):  # nested metrics (per class …) are allowed
                return f"metric {key!r} is not a number ({value!r})"
    correct, valid, accuracy = metrics.get("correct"), metrics.get("valid"), metrics.get("accuracy")
    if isinstance(correct, int) and isinstance(valid, int):
        if not 0 <= correct <= valid:
            return f"metrics.correct={correct} is not within 0..valid={valid}"
        expected = correct / valid if valid else None
        if (expected is None) != (accuracy is None) or (
                expected is not None and not math.isclose(accuracy, expected, abs_tol=1e-9)):
            return f"metrics.accuracy={accuracy!r} is not correct/valid={correct}/{valid}"
    if results.get("status", "complete") != "complete":
        return f"says status={results.get('status')!r}, not complete"
    return None


def load_run(path: Path) -> RunEntry | Skipped:
    """Read and validate one run directory.

    Returns:
        A :class:`RunEntry`, or a :class:`Skipped` with the reason and the fix.
    """
    from objm.errors import ConfigError, DataError
    from objm.runs.sharding import parse_shard
    from objm.io.strict_yaml import DuplicateKeyError, load_yaml

    file = path / RESULTS
    if not file.is_file():
        return Skipped(path, f"no {RESULTS} (unfinished or killed): {_rerun(path)} to resume it")
    try:
        results = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return Skipped(path, f"{RESULTS} is truncated or not JSON ({exc}): {_rerun(path)} to recompute it from "
                                 "problems.jsonl")
    if not isinstance(results, dict):
        return Skipped(path, f"{RESULTS} is not a JSON object: {_rerun(path)} to recompute it")
    problem = _bad_metrics(results)
    if problem:
        return Skipped(path, f"{RESULTS} {problem}: {_rerun(path, results)} to recompute it")
    try:
        shard = parse_shard(results.get("shard"))
    except ConfigError as exc:
        return Skipped(path, f"{RESULTS} has an invalid shard ({exc.message})")
    config = None
    if (path / CONFIG).is_file():
        try:
            loaded = load_yaml(path / CONFIG)
            config = loaded if isinstance(loaded, dict) else None
        except DuplicateKeyError as exc:  # an edited config: which value ran is unknown
            return Skipped(path, f"{exc.message}: {_rerun(path, results)} to rewrite it")
        except DataError:
            config = None
    return RunEntry(path=path, results=results, config=config, shard=shard)


def config_key(entry: RunEntry) -> str:
    """What makes two runs the same benchmark: the command and the config, shard aside.

    Runs without ``config.yaml`` fall back to the identifying fields of ``results.json``.
    """
    command = entry.results.get("command", "run")
    if entry.config is not None:
        body: Any = {k: v for k, v in entry.config.items() if k not in IGNORED_KEYS}
    else:
        body = {k: entry.results.get(k) for k in ("dataset", "matcher", "assigner", "choices", "setting", "n_way",
                                                  "seed", "weights")}
    return json.dumps([command, body], sort_keys=True, default=str)


def _merge_metrics(entries: list[RunEntry]) -> tuple[dict[str, Any], list[str]]:
    """Sum integer metrics, recompute accuracy; weighted mean of other fractions."""
    merged: dict[str, Any] = {}
    approximate: list[str] = []
    keys = list(dict.fromkeys(k for e in entries for k in e.results["metrics"]))
    weights = [int(e.results.get("n_problems") or 0) for e in entries]
    for key in keys:
        values = [e.results["metrics"].get(key) for e in entries]
        if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            merged[key] = sum(values)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values) and sum(weights):
            merged[key] = sum(v * w for v, w in zip(values, weights)) / sum(weights)
            approximate.append(key)
        else:
            merged[key] = None
            approximate.append(key)
    if isinstance(merged.get("correct"), int) and isinstance(merged.get("valid"), int) and "accuracy" in merged:
        # Exactly as the pipeline computes it, so shards reproduce the unsharded value bit for bit.
        merged["accuracy"] = merged["correct"] / merged["valid"] if merged["valid"] else None
        approximate = [k for k in approximate if k != "accuracy"]
    from objm.errors import DataError
    from objm.method.metrics import OPEN_WORLD_COUNTS, OpenWorldCounts, open_world_metrics

    if all(isinstance(merged.get(k), int) for k in OPEN_WORLD_COUNTS):  # the open-world rates, exactly too
        try:
            exact = open_world_metrics(OpenWorldCounts(**{k: merged[k] for k in OPEN_WORLD_COUNTS
                                                          if k != "unpartnered"}))
        except DataError:
            exact = {}  # counts that cannot be: the weighted means stay, flagged approximate
        merged.update(exact)
        approximate = [k for k in approximate if k not in exact]
    return merged, approximate


def _newest(entries: list[RunEntry]) -> RunEntry:
    return max(entries, key=lambda e: (str(e.results.get("created", "")), str(e.path)))


def _merge_group(entries: list[RunEntry], notes: list[str]) -> MergedRun:
    """One benchmark from runs of one config: a plain run if there is one, else its shards."""
    plain = [e for e in entries if e.shard is None]
    candidates: list[MergedRun] = []
    if plain:
        best = _newest(plain)
        candidates.append(MergedRun(runs=[best], metrics=dict(best.results["metrics"]),
                                    n_problems=best.results.get("n_problems")))
        if len(plain) > 1:
            notes.append(f"{len(plain)} runs of one config; using the newest, {best.path}")
    by_count: dict[int, dict[int, RunEntry]] = {}
    for e in sorted((e for e in entries if e.shard is not None), key=lambda e: str(e.results.get("created", ""))):
        by_count.setdefault(e.shard[1], {})[e.shard[0]] = e  # a repeated shard: the newest wins
    for count, shards in sorted(by_count.items()):
        runs = [shards[i] for i in sorted(shards)]
        metrics, approx = _merge_metrics(runs)
        n = [r.results.get("n_problems") for r in runs]
        candidates.append(MergedRun(runs=runs, metrics=metrics, shards=count, approximate=approx,
                                    n_problems=sum(n) if all(isinstance(v, int) for v in n) else None,
                                    missing_shards=[i for i in range(count) if i not in shards]))
    # Prefer a plain run, then a complete shard set, then the most complete partial one.
    candidates.sort(key=lambda m: (m.shards is not None, bool(m.missing_shards), len(m.missing_shards)))
    chosen = candidates[0]
    if len(candidates) > 1:
        notes.append(f"{chosen.paths[0]}: the same config also ran as {len(candidates) - 1} other "
                     f"(sharded or plain) set(s); using {'the plain run' if chosen.shards is None else 'one shard set'}")
    weights = {str(r.results.get("weights")) for r in chosen.runs}
    if len(weights) > 1:
        notes.append(f"shards of {chosen.paths[0]} used different weights ({', '.join(sorted(weights))})")
    if chosen.missing_shards:
        notes.append(f"{chosen.paths[0]}: shard(s) {', '.join(f'{i}/{chosen.shards}' for i in chosen.missing_shards)} "
                     f"missing: its cell is partial")
    return chosen


def merge_runs(entries: Iterable[RunEntry]) -> tuple[list[MergedRun], list[str]]:
    """Group runs into benchmarks and merge each group's shards.

    Returns:
        ``(benchmarks, notes)``: one :class:`MergedRun` per config, in first-seen order, and
        notes about duplicates and partial shard sets.
    """
    groups: dict[str, list[RunEntry]] = {}
    for entry in entries:
        groups.setdefault(config_key(entry), []).append(entry)
    notes: list[str] = []
    return [_merge_group(group, notes) for group in groups.values()], notes


def collect(paths: Iterable[str | os.PathLike]) -> tuple[list[MergedRun], list[Skipped], list[str]]:
    """Find, validate and merge every run under ``paths``.

    Returns:
        ``(benchmarks, skipped, notes)``.
    """
    entries: list[RunEntry] = []
    skipped: list[Skipped] = []
    for path in find_runs(paths):
        loaded = load_run(path)
        (entries if isinstance(loaded, RunEntry) else skipped).append(loaded)  # type: ignore[arg-type]
    merged, notes = merge_runs(entries)
    return merged, skipped, notes
