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
from ``crops=DIR`` laid out as ``DIR/<label>/<name>.png`` (see :mod:`objm.commands.crops`).
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from objm.commands.crops import crop_source
from objm.errors import ConfigError, DataError

__all__ = ["semantic_matcher", "text_features", "rank_predictions", "summarise", "random_guess", "run_classify",
           "verify_prediction", "PREDICTIONS", "TOP_K"]

log = logging.getLogger("objm.classify")

PREDICTIONS = "predictions.jsonl"
#: Predictions kept per crop (and the "top-5" of the metrics).
TOP_K = 5


def semantic_matcher(cfg: DictConfig) -> Any:
    """The configured matcher, checked to have a text side (``label_features``, ``features``).

    Raises:
        ConfigError: a visual-only matcher.
    """
    from objm.config.compose import plugin_name
    from objm.commands.benchmark import build_plugin

    name = plugin_name(cfg.matcher, "matcher")
    matcher = build_plugin("matcher", cfg.matcher)
    if not all(callable(getattr(matcher, a, None)) for a in ("label_features", "features")) \
            or not callable(getattr(getattr(matcher, "extractor", None), "encode_texts", None)):
        raise ConfigError(f"matcher={name} has no text side: zero-shot classification needs a CLIP-like "
                          "semantic matcher", hint="use matcher=clip_semfeat (or clip_discrete)")
    return matcher


def text_features(extractor: Any, prompt_set: Any, labels: Sequence[str]) -> np.ndarray:
    """One text feature per label, exactly as the semantic matchers compute it.

    All prompts are embedded in one batch; each label's feature is the normalised mean of
    its normalised prompt embeddings (:func:`objm.method.similarity.label_text_features`).

    Args:
        extractor: an object with ``encode_texts(texts)``.
        prompt_set: an object with ``prompts(label)``.
        labels: the labels.

    Returns:
        ``(len(labels), d)`` float32, unit rows.
    """
    from objm.method.similarity import label_text_features

    prompts = []
    for label in labels:
        texts = list(prompt_set.prompts(label))
        if not texts:
            raise DataError(f"the prompt set gives no prompt for label {label!r}")
        prompts.append(texts)
    emb = np.asarray(extractor.encode_texts([t for texts in prompts for t in texts]))
    bounds = np.cumsum([0] + [len(p) for p in prompts])
    return label_text_features([emb[a:b] for a, b in zip(bounds[:-1], bounds[1:])])


def rank_predictions(scores: np.ndarray, true_idx: Sequence[int], k: int = TOP_K) -> tuple[np.ndarray, np.ndarray]:
    """Each crop's top-``k`` label indices and the 1-based rank of its true label.

    Ties go to the lower label index (as ``argmax``), so top-1 is the argmax label.

    Args:
        scores: ``(n, K)`` crop-to-label scores ``C``.
        true_idx: ``(n,)`` the true label's column.
        k: predictions kept.

    Returns:
        ``(top (n, min(k, K)) int, rank (n,) int)``.
    """
    order = np.argsort(-np.asarray(scores, dtype=np.float64), axis=1, kind="stable")
    truth = np.asarray(true_idx, dtype=np.int64)
    rank = np.argmax(order == truth[:, None], axis=1) + 1
    return order[:, :k], rank


def random_guess(k: int) -> tuple[float, float]:
    """Random guessing's expected top-1 and top-5 accuracy among ``k`` labels: 1/K and min(5, K)/K."""
    return 1.0 / k, min(TOP_K, k) / k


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


def _read_predictions(path: Path, classes: Sequence[str], seal: tuple[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Finished, verified predictions by crop key (:func:`objm.runs.resume.read_sealed_records`).

    A torn last line (a killed run) is dropped; a line of another config refuses the file;
    an unsealed (older objm), edited or inconsistent line is dropped and its crop classified again.
    """
    from objm.runs.resume import read_sealed_records

    return read_sealed_records(path, key=lambda r: str(r["key"]), chash=seal[0], knobs=seal[1],
                               verify=lambda r: verify_prediction(r, classes), what="prediction")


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
    from objm.runs.rundir import RunDir

    with RunDir(run_dir).lock():
        return _classify_locked(cfg, run_dir, overrides, choices, show_progress)


def _classify_locked(cfg: DictConfig, run_dir: str | os.PathLike, overrides: list[str],
                     choices: dict[str, str] | None, show_progress: bool) -> dict[str, Any]:
    """:func:`run_classify`'s work, with the run directory held."""
    from contextlib import nullcontext

    from objm.console import progress
    from objm.config.compose import plugin_name
    from objm.commands.benchmark import validate_knobs
    from objm.runs.provenance import provenance
    from objm.runs.rundir import PRESENTATION_KNOBS, RESULTS_SCHEMA_VERSION, ProblemLog, RunDir
    from objm.method.similarity import semantic_features

    t_start = time.perf_counter()
    knobs = validate_knobs(cfg)
    if knobs.shard is not None:
        raise ConfigError("objm classify does not shard (crops repeat across problems)", hint="use shard=null")
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    # Construct everything first: a bad option fails before anything is written.
    matcher = semantic_matcher(cfg)
    source = crop_source(cfg, knobs.seed, cfg.get("crops"))
    classes = source.classes
    # The text side first: it loads the model and reads the prompt set, so absent weights or a
    # bad prompt file fail here, before the run directory is written.
    s = matcher.label_features(classes)
    rd = RunDir(run_dir)
    if rd.prepare(resolved, overrides, ignore=PRESENTATION_KNOBS):
        log.info("resuming %s", rd.path)
    pred_path = rd.path / PREDICTIONS
    seal = rd.seal_for(resolved)
    done = _read_predictions(pred_path, classes, seal)
    index = {c: i for i, c in enumerate(classes)}
    new = 0
    bar = progress()
    task = bar.add_task("classifying", total=None, completed=len(done))
    with ProblemLog(pred_path, sealed=seal) as plog, (bar if show_progress else nullcontext()):
        for chunk in _batches(source.crops(set(done)), int(cfg.get("chunk_size", 256))):
            scores = semantic_features(matcher.features(chunk), s)
            top, rank = rank_predictions(scores, [index[c.label] for c in chunk])
            for crop, row, order, r in zip(chunk, scores, top, rank):
                record = {"key": crop.key, "label": crop.label, "rank": int(r),
                          "predictions": [{"label": classes[j], "score": round(float(row[j]), 6)} for j in order]}
                plog.add(record)
                done[crop.key] = record
                new += 1
            bar.update(task, advance=len(chunk))
    if not done:
        raise DataError(f"no labelled crops in {source.name}: nothing to classify",
                        hint="check the dataset (n_problems, classes) or the crops folder")
    metrics = summarise(done.values(), classes)
    stats = matcher.stats() if callable(getattr(matcher, "stats", None)) else {}
    prompts_node = cfg.matcher.get("prompts") if "prompts" in cfg.matcher else None
    prompts_name = (prompts_node.get("_name_") if isinstance(prompts_node, DictConfig) else prompts_node) or "template"
    results: dict[str, Any] = {
        "schema_version": RESULTS_SCHEMA_VERSION, "command": "classify", "status": "complete",
        "config_hash": seal[0],
        "metrics": metrics,
        "confusion": metrics["confusion"],  # where `objm report` reads it
        "n_problems": source.stats.get("problems", 0), "n_crops": metrics["n_crops"], "classes": classes,
        "crops_reused": len(done) - new, "crops_classified": new, "crop_source": source.name,
        "crop_stats": dict(source.stats),
        "setting": _setting(cfg) if cfg.get("crops") in (None, "") else None, "n_way": None,
        "seed": knobs.seed, "device": knobs.device,
        "dataset": source.name, "matcher": plugin_name(cfg.matcher, "matcher"), "prompts": str(prompts_name),
        "example_prompts": {classes[0]: list(matcher.prompt_set.prompts(classes[0]))}
        if hasattr(matcher, "prompt_set") else None,
        "choices": dict(choices or {}),
        "weights": getattr(matcher, "weights_identity", None) or "none",
        "crops_embedded": stats.get("crops_embedded"), "cache_hits": stats.get("cache_hits"),
        "timings_s": {"total": round(time.perf_counter() - t_start, 4)},
        "run_dir": str(rd.path.resolve()), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "provenance": {**provenance(), "pid": os.getpid(), "host": socket.gethostname()},
    }
    if knobs.plots:
        _plot(metrics, rd.path / "plots" / "confusion.png", f"{prompts_name}: zero-shot confusion "
              f"(top-1 {100 * (metrics['top1'] or 0):.1f}%)")
    rd.write_results(results)
    return results


def _setting(cfg: DictConfig) -> str | None:
    parts = [str(cfg.dataset.get(k)) for k in ("setting", "difficulty") if cfg.dataset.get(k) is not None]
    return "/".join(parts) or None


def _plot(metrics: dict[str, Any], path: Path, title: str) -> None:
    from objm.reports.plots import plot_confusion

    try:
        plot_confusion(metrics["confusion"]["matrix"], metrics["confusion"]["classes"], path, title=title)
    except Exception as exc:  # a plot is a by-product: it must not cost the run its results
        log.warning("confusion plot not written: %s: %s", type(exc).__name__, exc)
