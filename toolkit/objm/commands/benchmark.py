"""The benchmark pipeline behind ``objm run``: problems → similarity → assignment → accuracy.

It writes the run directory as DESIGN.md specifies and resumes: problems already in
``problems.jsonl`` are skipped (the dataset is asked not to build them at all where
it can), and the final metrics are computed over every record, old and new, so an
interrupted-then-resumed run ends with the same metrics as an uninterrupted one. A
finished run of the same config (a rerun sweep's done jobs) is reused without building
anything (:meth:`RunDir.reusable_results`).

With ``shard=i/n`` it scores only shard ``i``'s problems (:mod:`objm.runs.sharding`).

:func:`run_benchmark` reads as its steps: :func:`build_plugins`, :func:`~objm.runs.steps.open_run_dir`,
:func:`scored_problems`, :func:`plan_problems`, :func:`score_chunks` (the loop of :class:`~objm.commands.scoring.ChunkScorer`),
:func:`plot_chosen_problem`, :func:`write_results`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from omegaconf import DictConfig

from objm.commands.scoring import ChunkScorer, chunks, problem_record
from objm.config.compose import plugin_name
from objm.config.knobs import Knobs, validate_knobs
from objm.config.plugins import build_plugin
from objm.errors import DataError, ObjmError
from objm.method.calibration import (Calibration, assigner_identity, config_calibration, matcher_identity,
                                     verify_calibration)
from objm.method.metrics import open_world_metrics
from objm.protocols import ReportsStats, SizedDataset, accepts_keyword
from objm.runs.header import results_header, weights_identity
from objm.runs.resume import summed_open_world
from objm.runs.rundir import PRESENTATION_KNOBS, RunDir
from objm.runs.sharding import numbered_ids, shard_problems
from objm.runs.steps import open_run_dir, resolved_config
from objm.runs.timer import StageTimer
from objm.types import MatchingProblem, ProblemFailure

__all__ = ["run_benchmark", "Plugins", "build_plugins", "scored_problems", "plan_problems", "score_chunks",
           "plot_chosen_problem", "write_results", "problem_record", "check_calibration"]

log = logging.getLogger("objm.run")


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
    timer = StageTimer()
    knobs = validate_knobs(cfg)  # a bad knob fails before the directory is touched
    with RunDir(run_dir).lock():
        resolved = resolved_config(cfg)
        calibration = config_calibration(resolved)  # assigner.calibration=FILE: its hash joins the config's
        finished = _reusable(run_dir, resolved, knobs)
        if finished is not None:
            return finished
        plugins = build_plugins(cfg, choices)  # a bad option fails here, before anything is written
        check_calibration(calibration, plugins, resolved)
        rd, resumed = open_run_dir(run_dir, resolved, overrides)
        done = scored_problems(rd, resolved, plugins.dataset, knobs, resumed)
        problems, total, dataset_total = plan_problems(plugins.dataset, knobs, set(done))
        plots = _run_plots(rd, knobs, plugins.matcher_label,
                           random_weights=weights_identity(plugins.matcher) == "random")
        scorer = ChunkScorer(plugins.matcher, plugins.assigner, plugins.matcher_name, plots, timer, dict(done))
        score_chunks(scorer, problems, rd, resolved, knobs, total, show_progress)
        plot_chosen_problem(scorer, plugins.dataset, knobs.seed)
        with timer.time("plots"):  # results.json's timings_s: what the pictures cost (0 with plots=false)
            plots.write()
        return write_results(rd, cfg, resolved, knobs, plugins, scorer, dataset_total, choices,
                             calibration=calibration)


@dataclass(frozen=True)
class Plugins:
    """The parts of a benchmark, constructed from the config."""

    dataset: Any
    matcher: Any
    assigner: Any
    matcher_name: str  # the plugin's registered name (errors, results)
    matcher_label: str  # the config choice (plot titles), the name where there is none


def build_plugins(cfg: DictConfig, choices: dict[str, str] | None = None) -> Plugins:
    """Construct the dataset, matcher and assigner (a bad option fails before anything is written)."""
    matcher_name = plugin_name(cfg.matcher, "matcher")
    # The dataset first: a missing dataset is reported before absent weights (whose lookup may need the network).
    dataset = build_plugin("dataset", cfg.dataset)
    return Plugins(dataset=dataset, matcher=build_plugin("matcher", cfg.matcher),
                   assigner=build_plugin("assigner", cfg.assigner), matcher_name=matcher_name,
                   matcher_label=str((choices or {}).get("matcher", matcher_name)))


def scored_problems(rd: RunDir, resolved: dict[str, Any], dataset: Any, knobs: Knobs,
                    resumed: bool) -> dict[str, dict[str, Any]]:
    """The verified records of the problems an earlier run of this config scored (this shard's), by id."""
    done = rd.finished_problems(resolved, ids=_generated_ids(dataset, knobs.shard))
    if resumed:
        log.info("resuming %s: %d problem(s) already scored", rd.path, len(done))
    return done


def plan_problems(dataset: Any, knobs: Knobs, done: set[str]) -> tuple[Iterator[Any], int, int]:
    """The problems still to score, how many this run (shard) covers, and how many the dataset has."""
    problems, shard_total = shard_problems(dataset, knobs.seed, done, knobs.shard)
    dataset_total = int(dataset.n_problems if isinstance(dataset, SizedDataset) else knobs.n_problems)
    if shard_total is not None:
        return problems, shard_total, dataset_total
    total = len(range(knobs.shard[0], dataset_total, knobs.shard[1])) if knobs.shard else dataset_total
    return problems, total, dataset_total


def score_chunks(scorer: ChunkScorer, problems: Iterator[Any], rd: RunDir, resolved: dict[str, Any], knobs: Knobs,
                 total: int, show_progress: bool) -> None:
    """Score every problem chunk by chunk, appending to ``problems.jsonl`` (and ``failures.jsonl``).

    Raises:
        DataError: more problems could not be built than ``max_failure_rate`` allows (after
            the chunk's good problems are saved).
    """
    from objm.runs.progress import Stages

    # max_failure_rate=0 allows none; any other rate allows at least one.
    allowed = 0 if knobs.max_failure_rate == 0 else max(1, math.floor(knobs.max_failure_rate * total + 1e-9))
    try:
        with rd.problem_log(resolved) as plog, rd.failure_log() as flog, Stages(show=show_progress) as stages:
            # The stages, as they start: problems (built by the dataset; a rendering one adds "rendering"),
            # "embedding" (an embedding matcher's crops, objm.embedding), matching (an earlier run's included).
            already = min(len(scorer.records), total)
            scorer.advance = stages.stage("matching", total=total, unit="problems", done=already).advance
            built = _built(problems, stages.stage("problems", total=total - already, unit="problems"))
            scorer.timer.restart_lap()
            for chunk in chunks(built, knobs.chunk_size):
                scorer.timer.lap("problems")
                scorer.score_chunk(chunk, plog, flog)
                if scorer.failures > allowed:
                    raise DataError(
                        f"{scorer.failures} problem(s) could not be built, more than max_failure_rate="
                        f"{knobs.max_failure_rate} allows; see {rd.failures_path}",
                        hint="fix or re-fetch the data, or raise max_failure_rate")
    except KeyboardInterrupt:
        from objm.runs.runlog import resume_hint

        log.warning("interrupted: %d problem(s) saved in %s; %s to resume",
                    len(scorer.records), rd.problems_path, resume_hint(rd.path))
        raise
    except ObjmError as exc:
        log.error("stopped: %s (%d problem(s) saved in %s)", exc, len(scorer.records), rd.problems_path)
        raise


def _built(problems: Iterator[Any], stage: Any) -> Iterator[Any]:
    """The dataset's problems, counted on the ``problems`` progress stage as each is built."""
    stage.start()
    for problem in problems:
        stage.advance(1, **({"failed": 1} if isinstance(problem, ProblemFailure) else {}))
        yield problem
    stage.finish()


def plot_chosen_problem(scorer: ChunkScorer, dataset: Any, seed: int) -> None:
    """Rebuild and match the ``plot_problem`` an earlier run scored, so that its plots can be drawn."""
    if scorer.plots.missing is None:
        return
    problem = _build_one(dataset, seed, scorer.plots.missing, set(scorer.records))
    if problem is not None:
        scorer.prepare([problem])
        m = scorer.match(problem)
        scorer.plots.offer(problem, m.similarity, m.assignment, m.score.per_target)


def write_results(rd: RunDir, cfg: DictConfig, resolved: dict[str, Any], knobs: Knobs, plugins: Plugins,
                  scorer: ChunkScorer, dataset_total: int, choices: dict[str, str] | None,
                  calibration: Calibration | None = None) -> dict[str, Any]:
    """The metrics over every record, old and new, and the header: written to ``results.json``.

    ``metrics`` holds the paper's accuracy (``accuracy``, ``correct``, ``valid``) and the
    open-world figures (:func:`objm.method.metrics.open_world_metrics`); ``calibration`` the
    calibration file the assigner used (its path, blake2b and what it set), where there is one.
    """
    records = scorer.records
    correct = sum(int(r["correct"]) for r in records.values())
    valid = sum(int(r["valid"]) for r in records.values())
    open_world = open_world_metrics(summed_open_world(records.values()))
    scorer.timer.seconds["total"] = scorer.timer.elapsed()
    mstats = _plugin_stats(plugins.matcher)
    results = results_header("run", seed=knobs.seed, model=plugins.matcher, choices=choices,
                             # Ties this file to the config that computed it (reuse checks it; objm.runs.resume).
                             config_hash=rd.seal_for(resolved)[0], run_dir=rd.path, device=knobs.device,
                             timings=scorer.timer.rounded(4))
    results.update({
        "metrics": {"accuracy": correct / valid if valid else None, "correct": correct, "valid": valid,
                    **open_world},
        "n_problems": len(records),
        # "i/n" of a sharded run (its metrics cover only its problems; `objm report` merges shards).
        "shard": None if knobs.shard is None else f"{knobs.shard[0]}/{knobs.shard[1]}",
        # The dataset's n_way where it takes one (sim, lvis); null where its problems bring their own
        # sizes (folder, apc): objects_per_problem says what they held.
        "dataset_problems": dataset_total, "setting": _setting(cfg.dataset), "n_way": _n_way(cfg.dataset),
        "objects_per_problem": _objects_per_problem(records.values()),
        "sources_per_problem": _size_range(records.values()),
        "dataset": plugin_name(cfg.dataset, "dataset"), "matcher": plugin_name(cfg.matcher, "matcher"),
        "assigner": plugin_name(cfg.assigner, "assigner"),
        "crops_embedded": mstats.get("crops_embedded"), "cache_hits": mstats.get("cache_hits"),
        "matcher_stats": mstats, "failures": scorer.failures,
        "problems_reused": len(records) - scorer.new, "problems_scored": scorer.new,
    })
    if calibration is not None:
        results["calibration"] = calibration.summary()
    extra = _plugin_stats(plugins.dataset)
    if extra:
        results["dataset_stats"] = extra
    if scorer.failures:
        log.warning("%d problem(s) could not be built and are not scored; see %s", scorer.failures, rd.failures_path)
    if valid == 0:
        log.warning("no target had a valid partner among the sources: accuracy is undefined")
    rd.write_results(results)
    return results


def check_calibration(calibration: Calibration | None, plugins: Plugins, resolved: dict[str, Any]) -> None:
    """Refuse a calibration file fitted for another matcher (or assigner) than this run's, in one line."""
    if calibration is None:
        return
    verify_calibration(calibration,
                       matcher_identity(plugins.matcher_name, resolved["matcher"], weights_identity(plugins.matcher)),
                       assigner_identity(str(resolved["assigner"].get("_name_")), resolved["assigner"]))


def _run_plots(rd: RunDir, knobs: Knobs, matcher_label: str, *, random_weights: bool = False) -> Any:
    """The run's plots (``plots=true``): the first ``plot_problems`` problems and ``plot_problem``
    (each marked "random weights" when the matcher's are)."""
    from objm.reports.plots import RunPlots

    return RunPlots(rd.path / "plots", enabled=knobs.plots, first=knobs.plot_problems,
                    problem_id=knobs.plot_problem, matcher=matcher_label, random_weights=random_weights)


def _n_way(node: DictConfig) -> int | None:
    """The objects per problem the dataset was asked for (its ``n_way``), None when it takes none."""
    value = node.get("n_way") if "n_way" in node else None
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _objects_per_problem(records: Any) -> dict[str, Any] | None:
    """``{min, max, mean}`` objects per scored problem (the current scene's, as ``sources_per_problem``); None when none."""
    sizes = [len(r["source"]) for r in records if "source" in r]
    if not sizes:
        return None
    return {"min": min(sizes), "max": max(sizes), "mean": round(sum(sizes) / len(sizes), 4)}


def _size_range(records: Any) -> list[int] | None:
    """``[fewest, most]`` sources over the scored problems (None when there are none)."""
    sizes = [len(r["source"]) for r in records if "source" in r]
    return [min(sizes), max(sizes)] if sizes else None


def _plugin_stats(obj: Any) -> dict[str, Any]:
    """A plugin's ``stats()`` (:class:`~objm.protocols.ReportsStats`) as a dict; empty when it has none."""
    if not isinstance(obj, ReportsStats):
        return {}
    stats = obj.stats()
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
    if numbered is not None and accepts_keyword(dataset.problems, "skip"):
        problems = dataset.problems(seed, skip=set(numbered) - {problem_id})
    else:
        problems = dataset.problems(seed)
    for problem in problems:
        if problem.id == problem_id:
            return None if isinstance(problem, ProblemFailure) else problem
    return None
