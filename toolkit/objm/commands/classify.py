"""Zero-shot classification of object crops with a prompt set: the paper's Table II, for any dataset.

``objm classify`` embeds every unique labelled crop of the configured dataset (or of a
folder of crops per class), scores it against the text feature of each of the K labels
(``C = v sᵀ``, the matcher's prompt set and CLIP model), and reports top-1 and top-5
accuracy, per class and overall, beside random guessing (top-1 = 1/K, top-5 = min(5, K)/K).

The run directory holds ``config.yaml``, ``overrides.yaml``, ``predictions.jsonl`` (one
line per crop: ``key``, ``label``, ``rank`` of the true label, the top-5 ``predictions``
with scores), ``results.json`` and ``plots/confusion.png``. Rerunning into the same
directory resumes: crops already in ``predictions.jsonl`` are not embedded again.

Crops come from the dataset's problems (unique by key, over the first ``n_problems``
problems; a dataset with a ``labelled_crops(seed)`` method is asked for its crops directly), or
from ``crops=DIR`` laid out as ``DIR/<label>/<name>.png`` (see :mod:`objm.embedding.crops`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from objm.embedding.crops import crop_source
from objm.config.knobs import Knobs, validate_knobs
from objm.config.plugins import build_plugin
from objm.errors import ConfigError, DataError
from objm.method.classification import (TOP_K, candidate_truth, open_vocabulary_labels, random_guess,
                                         rank_predictions, summarise_open, text_features, verify_open_prediction)
from objm.protocols import PromptedMatcher, ReportsStats, SemanticExtractor, SemanticMatcher
from objm.runs.header import results_header
from objm.runs.rundir import ProblemLog, RunDir
from objm.runs.steps import open_run_dir, resolved_config
from objm.runs.timer import StageTimer

__all__ = ["semantic_matcher", "text_features", "rank_predictions", "summarise", "random_guess", "run_classify",
           "classify_knobs", "classify_crops", "write_results", "verify_prediction", "PREDICTIONS", "TOP_K"]

log = logging.getLogger("objm.classify")

PREDICTIONS = "predictions.jsonl"


def semantic_matcher(cfg: DictConfig) -> Any:
    """The configured matcher, checked to have a text side (``label_features``, ``features``).

    Raises:
        ConfigError: a visual-only matcher.
    """
    from objm.config.compose import plugin_name

    name = plugin_name(cfg.matcher, "matcher")
    matcher = build_plugin("matcher", cfg.matcher)
    if not (isinstance(matcher, SemanticMatcher) and isinstance(matcher.extractor, SemanticExtractor)):
        raise ConfigError(f"matcher={name} has no text side: zero-shot classification needs a CLIP-like "
                          "semantic matcher", hint="use matcher=clip_semfeat (or clip_discrete)")
    return matcher


def summarise(records: Iterable[dict[str, Any]], classes: Sequence[str]) -> dict[str, Any]:
    """Top-1/top-5 accuracy, per class and overall, and the confusion matrix, from prediction records.

    Args:
        records: ``predictions.jsonl`` lines (``label``, ``rank``, ``predictions``).
        classes: the K labels.

    Returns:
        The ``metrics`` of ``results.json``.
    """
    index = {c: i for i, c in enumerate(classes)}
    k = len(classes)
    confusion = np.zeros((k, k), dtype=np.int64)
    n = np.zeros(k, dtype=np.int64)
    top1 = np.zeros(k, dtype=np.int64)
    top5 = np.zeros(k, dtype=np.int64)
    for r in records:
        t = index[r["label"]]
        n[t] += 1
        top1[t] += int(r["rank"]) == 1
        top5[t] += int(r["rank"]) <= TOP_K
        confusion[t, index[r["predictions"][0]["label"]]] += 1
    total = int(n.sum())
    rand1, rand5 = random_guess(k)
    frac = (lambda a, b: a / b if b else None)
    return {
        "top1": frac(int(top1.sum()), total), "top5": frac(int(top5.sum()), total),
        "random_top1": rand1, "random_top5": rand5,
        "correct_top1": int(top1.sum()), "correct_top5": int(top5.sum()), "n_crops": total, "n_classes": k,
        "per_class": {c: {"n": int(n[i]), "top1": frac(int(top1[i]), int(n[i])), "top5": frac(int(top5[i]), int(n[i]))}
                      for i, c in enumerate(classes)},
        "confusion": {"classes": list(classes), "matrix": confusion.tolist()},
    }


def verify_prediction(record: dict[str, Any], classes: Sequence[str]) -> str | None:
    """Why a ``predictions.jsonl`` line cannot be reused, or None: its label, rank and top-5 must agree."""
    known = set(classes)
    label, rank, preds = record.get("label"), record.get("rank"), record.get("predictions")
    if not isinstance(record.get("key"), str) or label not in known:
        return "unknown key or label"
    if not isinstance(preds, list) or len(preds) != min(TOP_K, len(classes)) \
            or not all(isinstance(p, dict) and p.get("label") in known for p in preds):
        return "malformed predictions"
    names = [p["label"] for p in preds]
    scores = [p.get("score") for p in preds]
    if len(set(names)) != len(names) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in scores) \
            or any(a < b for a, b in zip(scores, scores[1:])):
        return "malformed predictions"
    if isinstance(rank, bool) or not isinstance(rank, int) or not 1 <= rank <= len(classes):
        return "rank out of range"
    if (rank <= len(names) and names[rank - 1] != label) or (rank > len(names) and label in names):
        return "rank does not follow from the predictions"
    return None


def _read_predictions(path: Path, classes: Sequence[str], seal: tuple[str, dict[str, Any]],
                      open_set: tuple[list[str], Any] | None = None) -> dict[str, dict[str, Any]]:
    """Finished, verified predictions by crop key (:func:`objm.runs.resume.read_sealed_records`).

    A torn last line (a killed run) is dropped; a line of another config refuses the file;
    an unsealed (older objm), edited or inconsistent line is dropped and its crop classified again.
    ``open_set``: the open-vocabulary candidates and vocabulary the lines were predicted against.
    """
    from objm.runs.resume import read_sealed_records

    verify = (lambda r: verify_open_prediction(r, classes, *open_set)) if open_set \
        else (lambda r: verify_prediction(r, classes))
    return read_sealed_records(path, key=lambda r: str(r["key"]), chash=seal[0], knobs=seal[1],
                               verify=verify, what="prediction")


def _batches(items: Iterator[Any], size: int) -> Iterator[list[Any]]:
    batch: list[Any] = []
    for item in items:
        batch.append(item)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch


def run_classify(cfg: DictConfig, run_dir: str | os.PathLike, overrides: list[str],
                 choices: dict[str, str] | None = None, show_progress: bool = True) -> dict[str, Any]:
    """Classify the configured crops zero-shot and write the run directory.

    Args:
        cfg: the composed ``classify`` config (``dataset``, ``matcher`` with its ``prompts``, knobs, ``crops``).
        run_dir: the run directory (rerunning into it resumes).
        overrides: the command-line overrides, recorded in ``overrides.yaml``.
        choices: config group choices (``prompts: ensemble``…), recorded in results.
        show_progress: draw a progress bar.

    Returns:
        The ``results.json`` content.
    """
    timer = StageTimer()
    knobs = classify_knobs(cfg)
    with RunDir(run_dir).lock():
        resolved = resolved_config(cfg)
        # Construct everything first: a bad option fails before anything is written.
        # The dataset before the matcher: a missing dataset is reported before absent weights.
        source = crop_source(cfg, knobs.seed, cfg.get("crops"))
        matcher = semantic_matcher(cfg)
        # matcher.labels=vocabulary|auto: candidates from the open vocabulary, not the K classes
        # (objm.method.classification); auto reads every crop once to choose them (not counted twice).
        counts = dict(source.stats)
        open_set = open_vocabulary_labels(matcher, source.crops(set()))
        source.stats.update(counts)
        # The text side first: it loads the model and reads the prompt set, so absent weights or a
        # bad prompt file fail here, before the run directory is written.
        label_features = matcher.label_features(open_set[0] if open_set else source.classes)
        rd, _ = open_run_dir(run_dir, resolved, overrides, log)
        seal = rd.seal_for(resolved)
        done, new = classify_crops(rd.path / PREDICTIONS, seal, matcher, source, label_features,
                                   int(cfg.get("chunk_size", 256)), show_progress, open_set=open_set)
        return write_results(rd, cfg, knobs, seal[0], matcher, source, done, new, choices, timer, open_set=open_set)


def classify_knobs(cfg: DictConfig) -> Knobs:
    """The validated knobs (:func:`objm.config.knobs.validate_knobs`); ``shard`` must be null."""
    knobs = validate_knobs(cfg)
    if knobs.shard is not None:
        raise ConfigError("objm classify does not shard (crops repeat across problems)", hint="use shard=null")
    return knobs


def classify_crops(path: Path, seal: tuple[str, dict[str, Any]], matcher: Any, source: Any, label_features: np.ndarray,
                   chunk_size: int, show_progress: bool,
                   open_set: tuple[list[str], Any] | None = None) -> tuple[dict[str, dict[str, Any]], int]:
    """Classify the crops not yet in ``predictions.jsonl``, appending a line per crop.

    ``open_set``: ``(candidates, vocabulary)`` of an open-vocabulary matcher; ``label_features`` are
    then the candidates', a line's ``rank`` is the rank of the candidate that names the crop's class,
    or null where none does (:mod:`objm.method.classification`).

    Returns:
        ``(every prediction record by crop key, earlier ones included; how many this run added)``.
    """
    from objm.method.similarity import semantic_features
    from objm.runs.progress import Stages

    classes = source.classes
    names = open_set[0] if open_set else classes
    done = _read_predictions(path, classes, seal, open_set)
    index = {c: i for i, c in enumerate(classes)}
    new = 0
    # Stages as they start: problems (the crops' source), rendering (sim), embedding (the matcher's
    # cache: crops, cache hits), classifying (crops scored against the K labels).
    with ProblemLog(path, sealed=seal) as plog, Stages(show=show_progress) as stages:
        classified = stages.stage("classifying", unit="crops", done=len(done))
        for chunk in _batches(source.crops(set(done)), chunk_size):
            scores = semantic_features(matcher.features(chunk), label_features)
            truth = candidate_truth(*open_set, [c.label for c in chunk]) if open_set else [index[c.label] for c in chunk]
            top, rank = rank_predictions(scores, truth)
            for crop, row, order, r in zip(chunk, scores, top, rank):
                record = {"key": crop.key, "label": crop.label, "rank": int(r) or None,  # None: no candidate names it
                          "predictions": [{"label": names[j], "score": round(float(row[j]), 6)} for j in order]}
                plog.add(record)
                done[crop.key] = record
                new += 1
            classified.advance(len(chunk))
    if not done:
        raise DataError(f"no labelled crops in {source.name}: nothing to classify",
                        hint="check the dataset (n_problems, classes) or the crops folder")
    return done, new


def write_results(rd: RunDir, cfg: DictConfig, knobs: Knobs, config_hash: str, matcher: Any, source: Any,
                  done: dict[str, dict[str, Any]], new: int, choices: dict[str, str] | None,
                  timer: StageTimer, open_set: tuple[list[str], Any] | None = None) -> dict[str, Any]:
    """The metrics over every prediction and the header: written to ``results.json`` (and the confusion plot)."""
    from objm.config.compose import plugin_name

    classes = source.classes
    metrics = summarise_open(done.values(), classes, *open_set) if open_set else summarise(done.values(), classes)
    stats = matcher.stats() if isinstance(matcher, ReportsStats) else {}
    prompts_node = cfg.matcher.get("prompts") if "prompts" in cfg.matcher else None
    prompts_name = (prompts_node.get("_name_") if isinstance(prompts_node, DictConfig) else prompts_node) or "template"
    results = results_header("classify", seed=knobs.seed, model=matcher, choices=choices, config_hash=config_hash,
                             run_dir=rd.path, device=knobs.device, timings={"total": round(timer.elapsed(), 4)})
    results.update({
        "metrics": metrics,
        "confusion": metrics["confusion"],  # where `objm report` reads it
        "n_problems": source.stats.get("problems", 0), "n_crops": metrics["n_crops"], "classes": classes,
        "crops_reused": len(done) - new, "crops_classified": new, "crop_source": source.name,
        "crop_stats": dict(source.stats),
        "setting": _setting(cfg) if cfg.get("crops") in (None, "") else None, "n_way": None,
        "dataset": source.name, "matcher": plugin_name(cfg.matcher, "matcher"), "prompts": str(prompts_name),
        "example_prompts": {classes[0]: list(matcher.prompt_set.prompts(classes[0]))}
        if isinstance(matcher, PromptedMatcher) else None,
        "crops_embedded": stats.get("crops_embedded"), "cache_hits": stats.get("cache_hits"),
        # matcher.labels=vocabulary|auto: what the crops were classified against (None: the K classes).
        "open_vocabulary": None if not open_set else {
            "label_set": stats.get("label_set"), "vocabulary": open_set[1].describe(), "candidates": len(open_set[0]),
            "auto_labels": open_set[0] if stats.get("label_set", "").startswith("auto") else None},
    })
    if knobs.plots:
        _plot(metrics, rd.path / "plots" / "confusion.png", f"{prompts_name}: zero-shot confusion "
              f"(top-1 {100 * (metrics['top1'] or 0):.1f}%)", random_weights=results.get("weights") == "random")
    rd.write_results(results)
    return results


def _setting(cfg: DictConfig) -> str | None:
    parts = [str(cfg.dataset.get(k)) for k in ("setting", "difficulty") if cfg.dataset.get(k) is not None]
    return "/".join(parts) or None


def _plot(metrics: dict[str, Any], path: Path, title: str, *, random_weights: bool = False) -> None:
    from objm.reports.plots import plot_confusion

    try:
        plot_confusion(metrics["confusion"]["matrix"], metrics["confusion"]["classes"], path, title=title,
                       random_weights=random_weights)
    except Exception as exc:  # a plot is a by-product: it must not cost the run its results
        log.warning("confusion plot not written: %s: %s", type(exc).__name__, exc)
