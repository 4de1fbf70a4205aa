"""The selection steps of prompt tuning (:mod:`objm.prompts.tuning`), on embeddings only.

- :func:`split_per_class`: the deterministic tuning / held-out split;
- :func:`select_by_cosine`: per class, the candidates closest to its reference crops;
- :func:`select_by_accuracy`: coordinate ascent on classification accuracy over all classes.

A candidate is represented by the sum of its prompts' normalised embeddings, so a set of
candidates has the text feature ``normalise(sum of their sums)``: the normalised mean of
all their prompts' embeddings, exactly the feature a matcher computes for the label.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from objm.method.classification import TOP_K
from objm.errors import ConfigError
from objm.method.similarity import l2_normalise

__all__ = ["split_per_class", "select_by_cosine", "select_by_accuracy", "objective"]


def split_per_class(keys: Sequence[str], labels: Sequence[str], shots: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic tuning / held-out split: per class, ``shots`` tuning crops, the rest held out.

    A class keeps at least one held-out crop (it gets ``min(shots, n - 1)`` tuning crops).
    The choice depends only on (seed, label, the class's crop keys), not on crop order.

    Args:
        keys: every crop's key.
        labels: every crop's label.
        shots: tuning crops per class (>= 1).
        seed: the seed.

    Returns:
        ``(tuning indices, held-out indices)`` into ``keys``, each sorted.
    """
    if isinstance(shots, bool) or not isinstance(shots, int) or shots < 1:
        raise ConfigError(f"--shots must be an integer >= 1, got {shots!r}")
    by_class: dict[str, list[int]] = {}
    for i, label in enumerate(labels):
        by_class.setdefault(label, []).append(i)
    tune: list[int] = []
    for label, rows in by_class.items():
        rows = sorted(rows, key=lambda i: keys[i])
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(label.encode("utf-8"))])
        tune.extend(rows[int(j)] for j in rng.permutation(len(rows))[:min(shots, len(rows) - 1)])
    chosen = set(tune)
    return np.array(sorted(tune), dtype=np.int64), np.array([i for i in range(len(keys)) if i not in chosen],
                                                            dtype=np.int64)


def _ranks(scores: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """1-based rank of the true label per row, ties to the lower index (as :func:`objm.method.classification.rank_predictions`)."""
    true = scores[np.arange(len(truth)), truth][:, None]
    cols = np.arange(scores.shape[1])[None, :]
    return 1 + (scores > true).sum(1) + ((scores == true) & (cols < truth[:, None])).sum(1)


def objective(scores: np.ndarray, truth: np.ndarray) -> tuple[int, int, float]:
    """How well label scores classify: the tuning objective.

    Args:
        scores: ``(n, K)`` crop-to-label scores.
        truth: ``(n,)`` true label indices.

    Returns:
        ``(top-1 correct, top-5 correct, mean margin of the true label's score over the best other's)``.
    """
    if not len(truth):
        return 0, 0, 0.0
    rank = _ranks(scores, truth)
    true = scores[np.arange(len(truth)), truth]
    other = scores.copy()
    other[np.arange(len(truth)), truth] = -np.inf
    return int((rank == 1).sum()), int((rank <= TOP_K).sum()), float((true - other.max(1)).mean())


def select_by_cosine(feats: np.ndarray, truth: np.ndarray, sums: dict[int, np.ndarray],
                     keep: int) -> dict[int, list[int]]:
    """Per class, the ``keep`` candidates of highest mean cosine to the class's tuning crops.

    Args:
        feats: ``(n, d)`` normalised tuning-crop features.
        truth: ``(n,)`` their class indices.
        sums: class index → ``(m, d)`` per candidate, the sum of its normalised prompt embeddings.
        keep: candidates kept per class.

    Returns:
        class index → kept candidate indices, best first (classes without tuning crops left out).
    """
    out = {}
    for c, s in sums.items():
        own = feats[truth == c]
        if len(own):
            cosine = (own @ l2_normalise(s).T).mean(0)
            out[c] = [int(j) for j in np.argsort(-cosine, kind="stable")[:keep]]
    return out


def select_by_accuracy(feats: np.ndarray, truth: np.ndarray, base: np.ndarray, sums: dict[int, np.ndarray],
                       start: dict[int, list[int]], keep: int, rounds: int = 3) -> dict[int, list[int]]:
    """Coordinate ascent on tuning accuracy over all classes (see the module docstring).

    Args:
        feats: ``(n, d)`` normalised tuning-crop features.
        truth: ``(n,)`` their class indices.
        base: ``(K, d)`` label features of classes whose selection does not change.
        sums: class index → ``(m, d)`` per-candidate sums of normalised prompt embeddings.
        start: the starting selection (the cosine one); only its classes are changed.
        keep: the most candidates per class.
        rounds: passes over the classes (stops early when a pass changes nothing).

    Returns:
        class index → chosen candidate indices.
    """
    labels = base.copy()
    chosen = {c: list(js) for c, js in start.items()}
    for c, js in chosen.items():
        labels[c] = l2_normalise(sums[c][js].sum(0))
    scores = feats @ labels.T

    def with_column(c: int, vector: np.ndarray) -> tuple[int, float, int]:
        trial = scores.copy()
        trial[:, c] = feats @ vector
        obj = objective(trial, truth)
        return obj[0], obj[2], obj[1]  # top-1 first, then the margin separates near-ties

    for _ in range(rounds):
        changed = False
        for c in chosen:
            current = with_column(c, labels[c])
            picked: list[int] = []
            best = None
            for _step in range(min(keep, len(sums[c]))):
                options = [(with_column(c, l2_normalise(sums[c][picked + [j]].sum(0))), -j)
                           for j in range(len(sums[c])) if j not in picked]
                obj, neg_j = max(options)
                if best is not None and obj <= best:
                    break  # another description does not help: keep fewer than `keep`
                picked.append(-neg_j)
                best = obj
            if best is not None and best > current:
                chosen[c] = picked
                labels[c] = l2_normalise(sums[c][picked].sum(0))
                scores[:, c] = feats @ labels[c]
                changed = True
        if not changed:
            break
    return chosen
