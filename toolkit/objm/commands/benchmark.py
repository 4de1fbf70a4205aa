"""The benchmark pipeline behind ``objm run``: problems → similarity → assignment → accuracy.

It writes the run directory as DESIGN.md specifies and resumes: problems already in
``problems.jsonl`` are skipped (the dataset is asked not to build them at all where
it can), and the final metrics are computed over every record, old and new, so an
interrupted-then-resumed run ends with the same metrics as an uninterrupted one. A
finished run of the same config (a rerun sweep's done jobs) is reused without building
anything (:meth:`RunDir.reusable_results`).

With ``shard=i/n`` it scores only shard ``i``'s problems (:mod:`objm.runs.sharding`).
"""

from __future__ import annotations

import inspect
import logging
import math
import os
import socket
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from omegaconf import DictConfig, OmegaConf

from objm.method.assignment import assign_problem
from objm.errors import ConfigError, DataError, ObjmError
from objm.config.compose import plugin_config, plugin_name
from objm.method.metrics import score_problem
from objm.runs.provenance import provenance
from objm.registry import create_plugin
from objm.runs.rundir import PRESENTATION_KNOBS, RESULTS_SCHEMA_VERSION, RunDir
from objm.runs.sharding import numbered_ids, parse_shard, shard_problems
from objm.types import Crop, MatchingProblem, ProblemFailure

__all__ = ["Knobs", "validate_knobs", "validate_seed", "MAX_SEED", "parse_shard", "build_plugin", "run_benchmark",
           "problem_record"]

log = logging.getLogger("objm.run")

_DEVICES = ("auto", "cpu", "cuda", "mps")


@dataclass(frozen=True)
class Knobs:
    """The validated top-level knobs shared by commands."""

    n_way: int
    n_problems: int
    seed: int
    device: str
    max_failure_rate: float
    chunk_size: int
    shard: tuple[int, int] | None = None  # (i, n): this job scores problems k with k % n == i
    plots: bool = False  # write per-run PNGs (match visualisation, similarity heat map)
    plot_problems: int = 1  # … for the first this-many problems scored by this run
    plot_problem: str | None = None  # … and for this problem id (rebuilt if already scored)


def _int_knob(cfg: DictConfig, key: str, minimum: int) -> int:
    value = cfg.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}", hint=f"e.g. {key}={max(minimum, 8)}")
    return value


#: Seeds objm accepts: every consumer uses them without wrap-around (datasets fold them into
#: 64-bit entropy words, prompt tuning's split into 32 bits), so 2**32 and 0 never coincide.
MAX_SEED = 2**32 - 1


def validate_seed(value: Any) -> int:
    """The ``seed`` knob, checked to be an integer in ``0 … MAX_SEED``.

    Raises:
        ConfigError: in one line, naming the value and the range.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
        wraps = isinstance(value, int) and not isinstance(value, bool) and value > MAX_SEED
        raise ConfigError(f"seed must be an integer in 0…{MAX_SEED} (2**32 - 1), got {value!r}"
                          + (": a larger seed would wrap around to the problems of a smaller one" if wraps else ""),
                          hint="e.g. seed=0")
    return value


def validate_knobs(cfg: DictConfig) -> Knobs:
    """Check the top-level knobs (``n_way``, ``n_problems``, ``seed``, ``device``, ``shard``, plots…) before any work."""
    device = str(cfg.get("device", "auto"))
    base = device.split(":", 1)[0]
    if base not in _DEVICES or (":" in device and (base != "cuda" or not device.split(":", 1)[1].isdigit())):
        raise ConfigError(f"device must be auto, cpu, cuda, cuda:N or mps, got {device!r}")
    rate = cfg.get("max_failure_rate", 0.05)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 <= rate <= 1:
        raise ConfigError(f"max_failure_rate must be a fraction in [0, 1], got {rate!r}", hint="e.g. max_failure_rate=0.05")
    plots = cfg.get("plots", False)
    if not isinstance(plots, bool):
        raise ConfigError(f"plots must be true or false, got {plots!r}", hint="e.g. plots=false")
    plot_problem = cfg.get("plot_problem")
    return Knobs(
        n_way=_int_knob(cfg, "n_way", 1),
        n_problems=_int_knob(cfg, "n_problems", 1),
        seed=validate_seed(cfg.get("seed")),
        device=device,
        max_failure_rate=float(rate),
        chunk_size=_int_knob(cfg, "chunk_size", 1) if "chunk_size" in cfg else 256,
        shard=parse_shard(cfg.get("shard")),
        plots=plots,
        plot_problems=_int_knob(cfg, "plot_problems", 0) if "plot_problems" in cfg else 1,
        plot_problem=None if plot_problem is None else str(plot_problem),
    )


def build_plugin(kind: str, node: DictConfig) -> Any:
    """Construct the plugin a config group node selects.

    Args:
        kind: plugin kind (``matcher``, ``dataset``, …).
        node: its config node; ``_name_`` names the plugin, the rest are keyword arguments.

    Raises:
        ConfigError: a value does not fit the constructor's parameter types (one line
            naming the plugin, the parameter, the expected type and the value).
        PluginError: the constructor rejected its config with a TypeError/ValueError.
    """
    from objm.registry import build_plugin_checked

    try:
        kwargs = plugin_config(node)
    except Exception as exc:  # unresolvable interpolation and similar
        raise ConfigError(f"invalid {kind} config: {' '.join(str(exc).split())}") from exc
    return build_plugin_checked(kind, plugin_name(node, kind), **kwargs)


def problem_record(problem: MatchingProblem, assignment: np.ndarray, correct: int, valid: int,
                   per_target: list[bool | None], source_assignment: list[int] | None = None,
                   per_source: list[bool | None] | None = None) -> dict[str, Any]:
    """One ``problems.jsonl`` line (with ``source_assignment``/``source_correct`` when scored per source)."""
    return {
        "id": problem.id,
        "source": [c.key for c in problem.source],
        "target": [c.key for c in problem.target],
        "source_labels": [c.label for c in problem.source],
        "target_labels": [c.label for c in problem.target],
        "source_instances": [c.instance for c in problem.source],
        "target_instances": [c.instance for c in problem.target],
        "match_by": problem.match_by,
        "assignment": [int(a) for a in assignment],
        "target_correct": per_target,
        "correct": int(correct),
        "valid": int(valid),
        **({"source_assignment": source_assignment, "source_correct": per_source}
           if source_assignment is not None else {}),
        **({"meta": problem.meta} if problem.meta else {}),
    }


def _size_range(records: Any) -> list[int] | None:
    """``[fewest, most]`` sources over the scored problems (None when there are none)."""
    sizes = [len(r["source"]) for r in records if "source" in r]
    return [min(sizes), max(sizes)] if sizes else None


@dataclass
class _Timer:
    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, stage: str, since: float) -> float:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - since
        return now


def _chunks(items: Iterator[Any], size: int, max_seconds: float = 1.0) -> Iterator[list[Any]]:
    """Consecutive lists of up to ``size`` items, cut early after ``max_seconds``.

    The time bound keeps progress (and resumable output) flowing when problems are
    slow to build, e.g. rendered scenes.
    """
    chunk: list[Any] = []
    started = time.monotonic()
    for item in items:
        chunk.append(item)
        if len(chunk) >= size or time.monotonic() - started >= max_seconds:
            yield chunk
            chunk = []
            started = time.monotonic()
    if chunk:
        yield chunk


def _unique_crops(problems: list[MatchingProblem]) -> list[Crop]:
    """Every distinct crop (by key) of the problems, in first-seen order."""
    seen: dict[str, Crop] = {}
    for problem in problems:
        for crop in (*problem.source, *problem.target):
            seen.setdefault(crop.key, crop)
    return list(seen.values())


def _plugin_stats(obj: Any) -> dict[str, Any]:
    stats = getattr(obj, "stats", None)
    if callable(stats):
        stats = stats()
    return dict(stats) if isinstance(stats, dict) else {}


def _setting(node: DictConfig) -> str | None:
    """The dataset's setting as one string (``same_instance/easy``), where it has one."""
    parts = [str(node.get(k)) for k in ("setting", "difficulty") if node.get(k) is not None]
    return "/".join(parts) or None


def _reusable(run_dir: str | Path, resolved: dict[str, Any], knobs: Knobs) -> dict[str, Any] | None:
    """A finished run of this config in ``run_dir``, marked as reused; None to (re)compute.

    Nothing is built for a reused run (no dataset, no model), so a rerun sweep's finished
    jobs cost a file read each. A requested ``plot_problem`` whose PNG is absent needs the
    matcher, so it disables the shortcut.
    """
    from objm.reports.plots import problem_plot_paths

    path = Path(run_dir)
    if not (path / "results.json").exists():
        return None
    if knobs.plots and knobs.plot_problem is not None \
            and not all(p.exists() for p in problem_plot_paths(path / "plots", knobs.plot_problem)):
        return None
    results = RunDir(path).reusable_results(resolved, ignore=PRESENTATION_KNOBS)
    if results is None:
        return None
    log.info("%s holds a finished run of this config: reusing its results (nothing recomputed)", path)
    results.update(problems_reused=results["n_problems"], problems_scored=0, reused=True)
    RunDir(path).write_results(results)
    return results


def _generated_ids(dataset: Any, shard: tuple[int, int] | None) -> set[str] | None:
    """The problem ids this config generates (this shard's), where the dataset numbers its problems."""
    ids = numbered_ids(dataset)
    if ids is None:
        return None
    return set(ids) if shard is None else {pid for k, pid in enumerate(ids) if k % shard[1] == shard[0]}


def _build_one(dataset: Any, seed: int, problem_id: str, ids: set[str]) -> MatchingProblem | None:
    """Problem ``problem_id`` of a finished run, built alone where the dataset allows it."""
    if problem_id not in ids:
        log.warning("plot_problem=%s is not a problem of this run: no plot for it", problem_id)
        return None
    numbered = numbered_ids(dataset)
    if numbered is not None and "skip" in inspect.signature(dataset.problems).parameters:
        problems = dataset.problems(seed, skip=set(numbered) - {problem_id})
    else:
        problems = dataset.problems(seed)
    for problem in problems:
        if problem.id == problem_id:
            return None if isinstance(problem, ProblemFailure) else problem
    return None


def run_benchmark(cfg: DictConfig, run_dir: str | Path, overrides: list[str], choices: dict[str, str] | None = None,
                  show_progress: bool = True) -> dict[str, Any]:
    """Benchmark the configured matcher on the configured dataset.

    The run holds the run directory's lock throughout (a second run into it stops with
    one line naming the holder), and refuses a non-empty folder that is not an objm run
    directory before writing anything.

    Args:
        cfg: the composed run config (``dataset``, ``matcher``, ``assigner`` and knobs).
        run_dir: the run directory (rerunning into it resumes).
        overrides: the command-line overrides, recorded in ``overrides.yaml``.
        choices: config group choices (``matcher: colour_hist``…), recorded in results.
        show_progress: draw a progress bar.

    Returns:
        The ``results.json`` content.
    """
    validate_knobs(cfg)  # a bad knob fails before the directory is touched
    with RunDir(run_dir).lock():
        return _run_locked(cfg, run_dir, overrides, choices, show_progress)


def _run_locked(cfg: DictConfig, run_dir: str | Path, overrides: list[str], choices: dict[str, str] | None,
                show_progress: bool) -> dict[str, Any]:
    """:func:`run_benchmark`'s work, with the run directory held."""
    from objm.console import progress

    from objm.reports.plots import RunPlots

    t_start = time.perf_counter()
    knobs = validate_knobs(cfg)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    matcher_name = plugin_name(cfg.matcher, "matcher")
    matcher_label = str((choices or {}).get("matcher", matcher_name))
    finished = _reusable(run_dir, resolved, knobs)
    if finished is not None:
        return finished
    # Construct every part first: a bad option fails here, before anything is written.
    dataset = build_plugin("dataset", cfg.dataset)
    matcher = build_plugin("matcher", cfg.matcher)
    assigner = build_plugin("assigner", cfg.assigner)

    rd = RunDir(run_dir)
    resumed = rd.prepare(resolved, overrides, ignore=PRESENTATION_KNOBS)
    done = rd.finished_problems(resolved, ids=_generated_ids(dataset, knobs.shard))
    if resumed:
        log.info("resuming %s: %d problem(s) already scored", rd.path, len(done))
    problems, shard_total = shard_problems(dataset, knobs.seed, set(done), knobs.shard)
    dataset_total = int(getattr(dataset, "n_problems", knobs.n_problems))
    total = shard_total if shard_total is not None else (
        len(range(knobs.shard[0], dataset_total, knobs.shard[1])) if knobs.shard else dataset_total)
    timer = _Timer()
    records = dict(done)
    new = 0
    plots = RunPlots(rd.path / "plots", enabled=knobs.plots, first=knobs.plot_problems,
                     problem_id=knobs.plot_problem, matcher=matcher_label)

    def match(problem: MatchingProblem, similarity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, Any]:
        nonlocal t
        if similarity is None:
            similarity = np.asarray(matcher.similarity(problem.source, problem.target, problem.labels))
            t = timer.add("similarity", t)
        expected = (len(problem.target), len(problem.source))
        if similarity.shape != expected:
            raise DataError(f"matcher {matcher_name!r} returned a similarity of shape {similarity.shape} "
                            f"for problem {problem.id!r}; expected {expected} (targets × sources)")
        try:
            assignment, by_source = assign_problem(matcher, assigner, similarity)
        except DataError as exc:
            raise DataError(f"problem {problem.id!r}: {exc}") from exc
        t = timer.add("assignment", t)
        return similarity, assignment, score_problem(problem, assignment, source_assignment=by_source)

    # max_failure_rate=0 allows none; any other rate allows at least one.
    allowed_failures = 0 if knobs.max_failure_rate == 0 else max(1, math.floor(knobs.max_failure_rate * total + 1e-9))
    failures = 0
    prepare = getattr(matcher, "prepare", None)
    # A matcher may score a whole chunk at once (stacked matrix products instead of a
    # Python loop); the per-problem similarity is the fallback.
    similarity_many = getattr(matcher, "similarity_many", None)
    bar = progress()
    task = bar.add_task("matching", total=total, completed=min(len(done), total))
    try:
        with rd.problem_log(resolved) as plog, rd.failure_log() as flog, (bar if show_progress else nullcontext()):
            t = time.perf_counter()
            for chunk in _chunks(problems, knobs.chunk_size):
                t = timer.add("problems", t)
                todo: list[MatchingProblem] = []
                for problem in chunk:
                    if isinstance(problem, ProblemFailure):
                        failures += 1
                        flog.add({"id": problem.id, "reason": problem.reason, "path": problem.path})
                        log.warning("problem %s skipped: %s", problem.id, problem.reason)
                        bar.update(task, advance=1)
                    elif problem.id not in records:
                        todo.append(problem)
                if prepare is not None and todo:
                    # Batched work over the chunk's unique crops (e.g. embedding with a cache),
                    # so the per-problem similarity below only looks features up.
                    prepare(_unique_crops(todo))
                    t = timer.add("prepare", t)
                batch = None
                if similarity_many is not None and todo:
                    batch = [np.asarray(S) for S in similarity_many(todo)]
                    t = timer.add("similarity", t)
                for k, problem in enumerate(todo):
                    similarity, assignment, score = match(problem, batch[k] if batch is not None else None)
                    plots.offer(problem, similarity, assignment, score.per_target)
                    record = problem_record(problem, assignment, score.correct, score.valid, score.per_target,
                                            score.source_assignment, score.per_source)
                    plog.add(record)
                    records[problem.id] = record
                    new += 1
                    bar.update(task, advance=1)
                    t = timer.add("scoring", t)
                if failures > allowed_failures:  # after scoring the chunk's good problems: keep them
                    raise DataError(
                        f"{failures} problem(s) could not be built, more than max_failure_rate="
                        f"{knobs.max_failure_rate} allows; see {rd.failures_path}",
                        hint="fix or re-fetch the data, or raise max_failure_rate")
    except KeyboardInterrupt:
        log.warning("interrupted: %d problem(s) saved in %s; rerun with hydra.run.dir=%s to resume",
                    len(records), rd.problems_path, rd.path)
        raise
    except ObjmError as exc:
        log.error("stopped: %s (%d problem(s) saved in %s)", exc, len(records), rd.problems_path)
        raise

    if plots.missing is not None:  # the chosen problem was scored by an earlier run: rebuild just it
        problem = _build_one(dataset, knobs.seed, plots.missing, set(records))
        if problem is not None:
            if prepare is not None:
                prepare(_unique_crops([problem]))
            similarity, assignment, score = match(problem)
            plots.offer(problem, similarity, assignment, score.per_target)
    plots.write()

    correct = sum(int(r["correct"]) for r in records.values())
    valid = sum(int(r["valid"]) for r in records.values())
    accuracy = correct / valid if valid else math.nan
    timer.seconds["total"] = time.perf_counter() - t_start
    mstats = _plugin_stats(matcher)
    results: dict[str, Any] = {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "command": "run",
        # Ties this file to the config that computed it (reuse checks it; objm.runs.resume).
        "config_hash": rd.seal_for(resolved)[0],
        "status": "complete",
        "metrics": {"accuracy": accuracy if valid else None, "correct": correct, "valid": valid},
        "n_problems": len(records),
        # "i/n" of a sharded run (its metrics cover only its problems; `objm report` merges shards).
        "shard": None if knobs.shard is None else f"{knobs.shard[0]}/{knobs.shard[1]}",
        "dataset_problems": dataset_total,
        "setting": _setting(cfg.dataset),
        "n_way": knobs.n_way,
        # What the problems really held (apc and folder problems bring their own sizes).
        "sources_per_problem": _size_range(records.values()),
        "seed": knobs.seed,
        "device": knobs.device,
        "dataset": plugin_name(cfg.dataset, "dataset"),
        "matcher": plugin_name(cfg.matcher, "matcher"),
        "assigner": plugin_name(cfg.assigner, "assigner"),
        "choices": dict(choices or {}),
        "weights": getattr(matcher, "weights_identity", None) or "none",
        "crops_embedded": mstats.get("crops_embedded"),
        "cache_hits": mstats.get("cache_hits"),
        "matcher_stats": mstats,
        "failures": failures,
        "problems_reused": len(records) - new,
        "problems_scored": new,
        "timings_s": {k: round(v, 4) for k, v in timer.seconds.items()},
        "run_dir": str(rd.path.resolve()),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        # pid and host: which worker ran the job (parallel launchers, clusters).
        "provenance": {**provenance(), "pid": os.getpid(), "host": socket.gethostname()},
    }
    extra = _plugin_stats(dataset)
    if extra:
        results["dataset_stats"] = extra
    if failures:
        log.warning("%d problem(s) could not be built and are not scored; see %s", failures, rd.failures_path)
    if valid == 0:
        log.warning("no target had a valid partner among the sources: accuracy is undefined")
    rd.write_results(results)
    return results
