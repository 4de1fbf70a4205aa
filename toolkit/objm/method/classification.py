"""Zero-shot classification maths (the paper's Table II): label text features, ranks, random guessing.

``C = v sᵀ`` scores each crop against the text feature of every label; a crop's top-1 is
its argmax label. ``objm classify`` (:mod:`objm.commands.classify`) and prompt tuning
(:mod:`objm.prompts`) both use these functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from objm.errors import DataError

__all__ = ["TOP_K", "text_features", "rank_predictions", "random_guess"]

#: Predictions kept per crop (and the "top-5" of the metrics).
TOP_K = 5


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
