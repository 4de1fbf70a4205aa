"""Zero-shot classification maths (the paper's Table II): label text features, ranks, random guessing.

``C = v sᵀ`` scores each crop against the text feature of every label; a crop's top-1 is
its argmax label. ``objm classify`` (:mod:`objm.commands.classify`) and prompt tuning
(:mod:`objm.prompts`) both use these functions.

Open vocabulary (``matcher.labels=vocabulary|auto``, :mod:`objm.method.vocabulary`): the crops are
scored against *candidate* labels that do not come from the dataset — every vocabulary name, or
the ``auto`` set pooled over all the run's crops — and a prediction is correct when it **names the
crop's class**: the candidate is the vocabulary entry whose name or one of whose synonyms is the
class (compared by :func:`~objm.method.vocabulary.vocabulary_key`: case, ``_`` and spaces aside).
A crop's rank is the rank of that candidate (top-1: rank 1, top-5: rank <= 5); a class that no
candidate names (out of the vocabulary, or left out of the auto set) has no rank and counts wrong
at both. Random guessing is then 1/V and min(5, V)/V over the V candidates.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from objm.errors import DataError

__all__ = ["TOP_K", "OTHER", "text_features", "rank_predictions", "random_guess", "open_vocabulary_labels",
           "candidate_truth", "summarise_open", "verify_open_prediction"]

#: Predictions kept per crop (and the "top-5" of the metrics).
TOP_K = 5
#: The confusion column (and empty row) of open-vocabulary predictions that name none of the dataset's classes.
OTHER = "(other)"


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
        true_idx: ``(n,)`` the true label's column; -1 where no column is the true label (an
            open-vocabulary class no candidate names).
        k: predictions kept.

    Returns:
        ``(top (n, min(k, K)) int, rank (n,) int)``; rank 0 where ``true_idx`` is -1.
    """
    order = np.argsort(-np.asarray(scores, dtype=np.float64), axis=1, kind="stable")
    truth = np.asarray(true_idx, dtype=np.int64)
    hit = order == truth[:, None]
    rank = np.where(hit.any(axis=1), np.argmax(hit, axis=1) + 1, 0)
    return order[:, :k], rank


def random_guess(k: int) -> tuple[float, float]:
    """Random guessing's expected top-1 and top-5 accuracy among ``k`` labels: 1/K and min(5, K)/K."""
    return 1.0 / k, min(TOP_K, k) / k


# ---------------------------------------------------------------------------- open vocabulary
def open_vocabulary_labels(matcher: Any, crops: Iterable[Any]) -> tuple[list[str], Any] | None:
    """The candidate labels and vocabulary of an open-vocabulary matcher, or None (the dataset's K labels).

    Args:
        matcher: the matcher (:class:`~objm.protocols.VocabularyMatcher` with an ``open_vocabulary``).
        crops: every crop of the run, read (once, lazily) only for ``labels=auto``.

    Returns:
        ``(candidates, vocabulary)``, or None for a closed-set matcher (``labels=present|all``).
    """
    from objm.protocols import VocabularyMatcher

    if not isinstance(matcher, VocabularyMatcher) or matcher.open_vocabulary is None:
        return None
    candidates = list(matcher.vocabulary_labels(crops))
    if not candidates:
        raise DataError("labels=auto chose no label: there are no crops to choose them from",
                        hint="check the dataset (n_problems, classes) or the crops folder")
    return candidates, matcher.open_vocabulary


def candidate_truth(candidates: Sequence[str], vocabulary: Any, labels: Sequence[str]) -> np.ndarray:
    """Per crop class, the position of the candidate that names it (see the module docstring), or -1.

    Args:
        candidates: the candidate labels (vocabulary names).
        vocabulary: their :class:`~objm.method.vocabulary.Vocabulary`.
        labels: the crops' classes.
    """
    position = {vocabulary.naming(name): i for i, name in enumerate(candidates)}
    position.pop(None, None)
    return np.array([position.get(vocabulary.naming(lab), -1) for lab in labels], dtype=np.int64)


def summarise_open(records: Iterable[dict[str, Any]], classes: Sequence[str], candidates: Sequence[str],
                   vocabulary: Any) -> dict[str, Any]:
    """Open-vocabulary top-1/top-5, per class and overall, from prediction records (``rank`` None: unnamed).

    Args:
        records: ``predictions.jsonl`` lines (``label``, ``rank`` or None, ``predictions``).
        classes: the dataset's K classes (the rows).
        candidates: the candidate labels.
        vocabulary: their vocabulary.

    Returns:
        The ``metrics`` of ``results.json``, shaped as the closed set's; random guessing is over the
        ``len(candidates)`` candidates; the confusion matrix is over the classes plus :data:`OTHER`
        (a top-1 that names none of them; its row stays empty); ``unnamed_classes`` lists the
        classes no candidate names.
    """
    names = list(classes) + [OTHER]
    index = {c: i for i, c in enumerate(classes)}
    of_entry = {vocabulary.naming(c): i for i, c in enumerate(classes)}
    of_entry.pop(None, None)
    k = len(classes)
    confusion = np.zeros((k + 1, k + 1), dtype=np.int64)
    n, top1, top5 = (np.zeros(k, dtype=np.int64) for _ in range(3))
    for r in records:
        t = index[r["label"]]
        rank = r["rank"]
        n[t] += 1
        top1[t] += rank == 1
        top5[t] += rank is not None and rank <= TOP_K
        confusion[t, of_entry.get(vocabulary.naming(r["predictions"][0]["label"]), k)] += 1
    total = int(n.sum())
    rand1, rand5 = random_guess(len(candidates))
    frac = (lambda a, b: a / b if b else None)
    named = candidate_truth(candidates, vocabulary, classes)
    return {
        "top1": frac(int(top1.sum()), total), "top5": frac(int(top5.sum()), total),
        "random_top1": rand1, "random_top5": rand5,
        "correct_top1": int(top1.sum()), "correct_top5": int(top5.sum()), "n_crops": total, "n_classes": k,
        "n_candidates": len(candidates),
        "unnamed_classes": [c for c, i in zip(classes, named) if i < 0],
        "per_class": {c: {"n": int(n[i]), "top1": frac(int(top1[i]), int(n[i])), "top5": frac(int(top5[i]), int(n[i]))}
                      for i, c in enumerate(classes)},
        "confusion": {"classes": names, "matrix": confusion.tolist()},
    }


def verify_open_prediction(record: dict[str, Any], classes: Sequence[str], candidates: Sequence[str],
                           vocabulary: Any) -> str | None:
    """Why an open-vocabulary ``predictions.jsonl`` line cannot be reused, or None (label, rank, top-5 agree)."""
    label, rank, preds = record.get("label"), record.get("rank"), record.get("predictions")
    known = set(candidates)
    if not isinstance(record.get("key"), str) or label not in set(classes):
        return "unknown key or label"
    if not isinstance(preds, list) or len(preds) != min(TOP_K, len(candidates)) \
            or not all(isinstance(p, dict) and p.get("label") in known for p in preds):
        return "malformed predictions"
    scores = [p.get("score") for p in preds]
    if len({p["label"] for p in preds}) != len(preds) \
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in scores) \
            or any(a < b for a, b in zip(scores, scores[1:])):
        return "malformed predictions"
    truth = int(candidate_truth(candidates, vocabulary, [label])[0])
    if rank is None:
        return None if truth < 0 else "rank does not follow from the predictions"
    if isinstance(rank, bool) or not isinstance(rank, int) or not 1 <= rank <= len(candidates) or truth < 0:
        return "rank out of range"
    names = [p["label"] for p in preds]
    if (rank <= len(names) and names[rank - 1] != candidates[truth]) \
            or (rank > len(names) and candidates[truth] in names):
        return "rank does not follow from the predictions"
    return None
