"""``objm calibrate``: fit a matcher's "no match" on unbalanced problems, report it on held-out ones.

:func:`run_calibration` reads as its steps:

1. build the dataset, matcher and assigner as ``objm run`` does (:func:`~objm.commands.benchmark.build_plugins`);
2. compute ``S`` of the fit problems (the dataset's problems of ``seed``) and of the held-out
   problems (``calibrate.heldout_seed``, default ``seed + 1``; any with the same crops as a fit
   problem are dropped), embedding each chunk's crops at once where the matcher can;
3. fit the normalisation, temperature and threshold that maximise F1 on the fit problems
   (:func:`objm.method.threshold_fit.fit_calibration`);
4. score the fitted assigner, and the assigner without a threshold or normalisation (the
   default), on the held-out problems;
5. write the calibration file (``calibrate.out`` / ``--out``, :mod:`objm.method.calibration`), its
   precision–recall curve beside it (``<stem>.pr.png``) and the run directory's ``results.json``.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from omegaconf import DictConfig, OmegaConf

from objm.commands.benchmark import Plugins, build_plugins
from objm.commands.scoring import chunks, unique_crops
from objm.config.compose import plugin_config, plugin_name
from objm.config.knobs import Knobs, validate_knobs, validate_seed
from objm.config.plugins import build_plugin
from objm.errors import ConfigError, DataError
from objm.method.assignment import NORMALISATIONS, assign_problem, check_similarity
from objm.method.calibration import assigner_identity, matcher_identity, write_calibration
from objm.method.match import check_similarity as check_shape
from objm.method.metrics import open_world_metrics
from objm.method.threshold_fit import Assign, CalibrationProblem, CurvePoint, curve, evaluate, fit_calibration
from objm.protocols import BatchingMatcher, PreparingMatcher, SelfAssigningMatcher
from objm.runs.header import results_header, weights_identity
from objm.runs.rundir import RunDir
from objm.runs.steps import open_run_dir, resolved_config
from objm.runs.timer import StageTimer
from objm.types import MatchingProblem, ProblemFailure

__all__ = ["run_calibration", "CalibrateOptions", "calibrate_options", "problem_set", "make_assign"]

log = logging.getLogger("objm.calibrate")


class CalibrateOptions:
    """The validated ``calibrate`` node (``conf/calibrate.yaml`` documents each key)."""

    def __init__(self, out: str | None, heldout_seed: int, heldout_problems: int, normalise: list[str],
                 temperatures: list[float], n_thresholds: int) -> None:
        self.out, self.heldout_seed, self.heldout_problems = out, heldout_seed, heldout_problems
        self.normalise, self.temperatures, self.n_thresholds = normalise, temperatures, n_thresholds


def calibrate_options(cfg: DictConfig, knobs: Knobs) -> CalibrateOptions:
    """Check the ``calibrate`` node before any work.

    Raises:
        ConfigError: one line naming the key, its value and an example.
    """
    node = OmegaConf.to_container(cfg.get("calibrate") or {}, resolve=True)
    assert isinstance(node, dict)
    seed = node.get("heldout_seed")
    seed = (knobs.seed + 1) % (2**32) if seed is None else validate_seed(seed)
    if seed == knobs.seed:
        raise ConfigError(f"calibrate.heldout_seed={seed} is the fit seed: the held-out problems would be the fit ones",
                          hint=f"e.g. calibrate.heldout_seed={knobs.seed + 1}")
    n_held = node.get("heldout_problems")
    n_held = knobs.n_problems if n_held is None else n_held
    if isinstance(n_held, bool) or not isinstance(n_held, int) or n_held < 1:
        raise ConfigError(f"calibrate.heldout_problems must be an integer >= 1, got {n_held!r}",
                          hint="e.g. calibrate.heldout_problems=200")
    normalise = node.get("normalise", list(NORMALISATIONS))
    normalise = [normalise] if isinstance(normalise, str) else list(normalise or [])
    unknown = [n for n in normalise if n not in NORMALISATIONS]
    if unknown or not normalise:
        raise ConfigError(f"calibrate.normalise must list some of {', '.join(NORMALISATIONS)}, got {normalise!r}",
                          hint="e.g. calibrate.normalise=[none,zscore,softmax]")
    temps = node.get("temperatures", [1.0])
    temps = [temps] if isinstance(temps, (int, float)) and not isinstance(temps, bool) else list(temps or [])
    if "softmax" in normalise and (not temps or any(isinstance(t, bool) or not isinstance(t, (int, float))
                                                    or not math.isfinite(t) or t <= 0 for t in temps)):
        raise ConfigError(f"calibrate.temperatures must be numbers > 0, got {temps!r}",
                          hint="e.g. calibrate.temperatures=[0.1,0.5,1.0]")
    n_thresholds = node.get("n_thresholds", 64)
    if isinstance(n_thresholds, bool) or not isinstance(n_thresholds, int) or n_thresholds < 1:
        raise ConfigError(f"calibrate.n_thresholds must be an integer >= 1, got {n_thresholds!r}",
                          hint="e.g. calibrate.n_thresholds=64")
    out = node.get("out")
    return CalibrateOptions(out=None if out is None else str(out), heldout_seed=seed, heldout_problems=n_held,
                            normalise=normalise, temperatures=[float(t) for t in temps], n_thresholds=n_thresholds)


def problem_set(plugins: Plugins, dataset: Any, seed: int, knobs: Knobs, *, what: str,
                show_progress: bool = False) -> tuple[list[CalibrationProblem], int]:
    """Every problem of ``dataset`` at ``seed`` with its ``S`` (chunk by chunk), and how many failed to build.

    Raises:
        DataError: more problems could not be built than ``max_failure_rate`` allows; S of the wrong
            shape or with NaN/inf; a matcher that assigns by itself (no threshold applies).
    """
    from objm.console import progress

    matcher = plugins.matcher
    who = f"matcher {plugins.matcher_name!r}"
    out: list[CalibrationProblem] = []
    failures = 0
    bar = progress()
    task = bar.add_task(f"calibrate: {what} problems", total=None)
    with bar if show_progress else _Null():
        for chunk in chunks(dataset.problems(seed), knobs.chunk_size):
            todo: list[MatchingProblem] = []
            for problem in chunk:
                if isinstance(problem, ProblemFailure):
                    failures += 1
                    log.warning("problem %s skipped: %s", problem.id, problem.reason)
                else:
                    todo.append(problem)
            if isinstance(matcher, PreparingMatcher) and todo:
                matcher.prepare(unique_crops(todo))
            batch = list(matcher.similarity_many(todo)) if isinstance(matcher, BatchingMatcher) and todo else None
            for k, problem in enumerate(todo):
                s = batch[k] if batch is not None else matcher.similarity(problem.source, problem.target,
                                                                          problem.labels)
                s = check_similarity(check_shape(s, problem, who))
                if isinstance(matcher, SelfAssigningMatcher) and matcher.matcher_assignment(s) is not None:
                    raise ConfigError(f"{who} assigns by itself (its rule is the assignment, e.g. CLIP-Discrete's "
                                      "matcher.rule=paper): no threshold applies, there is nothing to calibrate",
                                      hint="calibrate matcher.rule=hungarian, or another matcher")
                out.append(CalibrationProblem.from_problem(problem, s))
            bar.update(task, advance=len(chunk))
    allowed = 0 if knobs.max_failure_rate == 0 else max(1, math.floor(knobs.max_failure_rate * len(out) + 1e-9))
    if failures > allowed:
        raise DataError(f"{failures} {what} problem(s) could not be built, more than max_failure_rate="
                        f"{knobs.max_failure_rate} allows", hint="fix or re-fetch the data, or raise max_failure_rate")
    return out, failures


class _Null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> None:
        return None


def make_assign(cfg_assigner: DictConfig) -> Assign:
    """The configured assigner as ``assign(normalised S, threshold)``: built once per threshold, with
    ``normalise=none`` (the matrices come normalised) and no calibration file."""
    name = plugin_name(cfg_assigner, "assigner")
    base = plugin_config(cfg_assigner)
    if "threshold" not in base:
        raise ConfigError(f"assigner {name!r} takes no threshold: there is nothing to calibrate",
                          hint="use assigner=hungarian or assigner=argmax")
    # The shared no-match options where the assigner has them (a third-party one may not).
    base.update({k: v for k, v in (("normalise", "none"), ("temperature", 1.0), ("calibration", None)) if k in base})
    from objm.registry import build_plugin_checked

    built: dict[float | None, Any] = {}

    def assign(similarity: np.ndarray, threshold: float | None) -> np.ndarray:
        if threshold not in built:
            built[threshold] = build_plugin_checked("assigner", name, **{**base, "threshold": threshold})
        return assign_problem(None, built[threshold], similarity)[0]

    return assign


def _disjoint(fit: list[CalibrationProblem], held: list[CalibrationProblem]) -> tuple[list[CalibrationProblem], int]:
    seen = {p.key for p in fit}
    kept = [p for p in held if p.key not in seen]
    return kept, len(held) - len(kept)


def _figures(counts: Any) -> dict[str, Any]:
    m = open_world_metrics(counts)
    return {k: m[k] for k in ("f1", "precision", "recall", "no_match_rate", "correct_match_rate", "open_accuracy",
                              "targets", "partnered", "pairs_predicted", "pairs_correct", "left_unmatched")}


def _points(points: Iterable[CurvePoint]) -> list[dict[str, Any]]:
    return [{"threshold": p.threshold, "precision": p.precision, "recall": p.recall, "f1": p.f1} for p in points]


def run_calibration(cfg: DictConfig, run_dir: str | Path, overrides: list[str], choices: dict[str, str] | None = None,
                    show_progress: bool = True) -> dict[str, Any]:
    """Fit and write a calibration (the module docstring's steps); returns the ``results.json`` content.

    Raises:
        ConfigError: a bad knob or ``calibrate`` key, ``assigner.calibration`` given (it is what
            this command writes), or a matcher that assigns by itself.
        DataError: the data cannot be built, or no held-out problem is left.
    """
    timer = StageTimer()
    knobs = validate_knobs(cfg)
    opts = calibrate_options(cfg, knobs)
    if cfg.assigner.get("calibration") is not None:
        raise ConfigError("objm calibrate fits a calibration; it does not read one (assigner.calibration="
                          f"{cfg.assigner.calibration})", hint="drop assigner.calibration")
    with RunDir(run_dir).lock("calibrate"):
        resolved = resolved_config(cfg)
        plugins = build_plugins(cfg, choices)
        held_node = OmegaConf.merge(cfg.dataset, {"n_problems": opts.heldout_problems}) \
            if "n_problems" in cfg.dataset else cfg.dataset
        held_dataset = build_plugin("dataset", held_node)
        rd, _ = open_run_dir(run_dir, resolved, overrides)
        timer.lap("setup")
        fit_set, fit_failures = problem_set(plugins, plugins.dataset, knobs.seed, knobs, what="fit",
                                            show_progress=show_progress)
        held_set, held_failures = problem_set(plugins, held_dataset, opts.heldout_seed, knobs, what="held-out",
                                              show_progress=show_progress)
        held_set, overlap = _disjoint(fit_set, held_set)
        if not held_set:
            raise DataError("no held-out problem is left: every one has the same crops as a fit problem",
                            hint="choose another calibrate.heldout_seed, or a dataset with more problems")
        timer.lap("similarity")
        assign = make_assign(cfg.assigner)
        fit = fit_calibration(fit_set, assign, normalisations=opts.normalise, temperatures=opts.temperatures,
                              n_thresholds=opts.n_thresholds)
        setting = {"normalise": fit.normalise, "temperature": fit.temperature}
        held = evaluate(held_set, assign, fit.threshold, **setting)
        held_plain = evaluate(held_set, assign, None)
        fit_plain = evaluate(fit_set, assign, None)
        held_curve = curve(held_set, assign, [p.threshold for p in fit.chosen.curve], **setting)
        timer.lap("fit")
        content = _content(cfg, resolved, plugins, knobs, opts, fit, held, held_plain, fit_plain,
                           len(fit_set), len(held_set), overlap)
        out = Path(opts.out) if opts.out is not None else rd.path / "calibration.yaml"
        write_calibration(out, content)
        png = out.with_name(out.stem + ".pr.png")
        from objm.reports.pr_curve import plot_precision_recall

        plot_precision_recall(png, fit.chosen.curve, held_curve, fit.chosen.best, held_plain,
                              title=f"{plugins.matcher_label}: normalise={fit.normalise}"
                                    + (f", T={fit.temperature:g}" if fit.normalise == "softmax" else "")
                                    + (f", threshold={fit.threshold:.4g}" if fit.threshold is not None else ""),
                              random_weights=weights_identity(plugins.matcher).startswith("random"))
        timer.lap("write")
        timer.seconds["total"] = timer.elapsed()
        results = results_header("calibrate", seed=knobs.seed, model=plugins.matcher, choices=choices,
                                 config_hash=rd.seal_for(resolved)[0], run_dir=rd.path, device=knobs.device,
                                 timings=timer.rounded(4))
        figures = _figures(held)
        results.update({
            # The held-out figures of the calibrated assigner (the fit's are in `calibration`).
            "metrics": {**{k: figures[k] for k in ("f1", "precision", "recall", "no_match_rate")},
                        "f1_uncalibrated": _figures(held_plain)["f1"]},
            "calibration_file": str(out.resolve()), "pr_curve": str(png.resolve()),
            "calibration": content, "n_problems": len(fit_set) + len(held_set),
            "failures": fit_failures + held_failures,
            "settings": [{"normalise": f.normalise, "temperature": f.temperature, "threshold": f.best.threshold,
                          "fit_f1": f.best.f1} for f in fit.settings],
            "curve": {"fit": _points(fit.chosen.curve), "held_out": _points(held_curve)},
        })
        rd.write_results(results)
        return results


def _content(cfg: DictConfig, resolved: dict[str, Any], plugins: Plugins, knobs: Knobs, opts: CalibrateOptions,
             fit: Any, held: Any, held_plain: Any, fit_plain: Any, n_fit: int, n_held: int,
             overlap: int) -> dict[str, Any]:
    """The calibration file's content (:mod:`objm.method.calibration`)."""
    dataset = {"name": plugin_name(cfg.dataset, "dataset"),
               **{k: resolved["dataset"].get(k) for k in ("setting", "difficulty", "n_way", "distractors", "missing")
                  if resolved["dataset"].get(k) is not None}}
    best = fit.chosen.best
    return {
        "matcher": matcher_identity(plugins.matcher_name, resolved["matcher"], weights_identity(plugins.matcher)),
        "assigner": assigner_identity(plugin_name(cfg.assigner, "assigner"), resolved["assigner"]),
        "normalise": fit.normalise,
        "temperature": float(fit.temperature),
        "threshold": None if best.threshold is None else float(best.threshold),
        "fit": {"seed": knobs.seed, "n_problems": n_fit, **_figures(best.counts),
                "f1_uncalibrated": _figures(fit_plain)["f1"]},
        "held_out": {"seed": opts.heldout_seed, "n_problems": n_held, "dropped_as_fit_duplicates": overlap,
                     **_figures(held), "f1_uncalibrated": _figures(held_plain)["f1"],
                     "precision_uncalibrated": _figures(held_plain)["precision"],
                     "recall_uncalibrated": _figures(held_plain)["recall"]},
        "dataset": dataset,
        "grid": {"normalise": opts.normalise, "temperatures": opts.temperatures, "n_thresholds": opts.n_thresholds},
    }
