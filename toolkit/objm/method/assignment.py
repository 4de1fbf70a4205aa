"""From a similarity matrix to a target → source assignment (DESIGN.md, "Assignment").

Both assigners read ``S`` as ``(n_target, n_source)`` and return an int64 array of
shape ``(n_target,)``: the index of the source matched to each target, or ``-1``
when that target is left unmatched.

- :func:`argmax_assignment`: each target independently takes its most similar
  source; two targets may take the same source.
- :func:`hungarian_assignment`: one-to-one, maximising the total similarity
  (``scipy.optimize.linear_sum_assignment(S, maximize=True)``).

An optional ``threshold`` forbids every entry below it: such a pair is never
matched, and a target whose allowed entries are all taken (or absent) gets ``-1``.

Raw similarity scales differ by matcher and model (cosines of colour histograms near 1,
CLIP-SemFeat's ``C_t C_sᵀ`` about 0.001–0.01), so a fixed threshold means nothing across
them. :func:`normalise_similarity` rescales one problem's ``S`` first (``assigner.normalise``):

- ``none`` (default, the paper's): ``S`` as the matcher gave it;
- ``zscore``: ``Z = (S - mean(S)) / std(S)`` over all the problem's entries (population
  standard deviation; a constant ``S`` gives ``Z = 0``): the threshold is then in standard
  deviations above the problem's mean score. An increasing affine map, so without a
  threshold every assigner's answer is unchanged;
- ``softmax``: the dual softmax of those z-scores at temperature ``T``
  (``assigner.temperature``): ``P[i, j] = exp(Z[i, j]/T) / Σ_k exp(Z[i, k]/T)`` (a softmax
  along target ``i``'s row, over the sources) ``× exp(Z[i, j]/T) / Σ_k exp(Z[k, j]/T)`` (along
  source ``j``'s column, over the targets). ``P`` lies in (0, 1] and is near 1 only where
  target and source are each other's clear best; unchanged by adding a constant to ``S``
  or multiplying it by a positive one. The assigner then works on ``P`` (a Hungarian
  assignment may differ from the one on ``S``).

``objm calibrate`` fits the normalisation, the temperature and the threshold for a matcher
(:mod:`objm.method.calibration`).

Reading ``S`` by columns instead (:func:`argmax_by_source`): each *source* takes its most
similar target, so one target may be matched to many sources (the paper's Fig. 5). Its
result is ``(n_source,)``; :func:`targets_from_sources` projects it onto the targets for
callers that need the ``(n_target,)`` shape.

Two optional capabilities refine this, each a :class:`typing.Protocol` of :mod:`objm.protocols`
(re-exported here) checked with ``isinstance`` (never by probing attributes):

- :class:`SelfAssigningMatcher`: a matcher whose rule is itself an assignment (CLIP-Discrete's
  "same label = match") returns it from ``matcher_assignment(S)``; the assigner is then not asked.
- :class:`SourceAssigner`: an assigner that can read ``S`` by columns (``direction == "source"``)
  returns each source's target from ``assign_sources(S)``; the accuracy then counts sources.

:func:`assign_problem` applies both, in that order; every caller (``objm run``, the robot)
goes through it.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from objm.errors import ConfigError, DataError
from objm.protocols import SelfAssigningMatcher, SourceAssigner

__all__ = ["OBJECTIVES", "check_objective", "argmax_assignment", "argmax_by_source", "targets_from_sources", "hungarian_assignment",
           "check_similarity", "check_threshold", "SelfAssigningMatcher", "SourceAssigner", "assign_problem",
           "DIRECTIONS", "NORMALISATIONS", "check_normalisation", "normalise_similarity", "zscore_similarity",
           "dual_softmax"]

#: Per-problem score normalisations (``assigner.normalise``), the paper's (none) first.
NORMALISATIONS = ("none", "zscore", "softmax")

#: Directions an argmax reads ``S`` in: ``target`` (per row: each target takes a source) or
#: ``source`` (per column: each source takes a target; the paper's Fig. 5).
DIRECTIONS = ("target", "source")


def assign_problem(matcher: Any, assigner: Any, similarity: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The assignment of one problem, honouring the optional capabilities above.

    1. A :class:`SelfAssigningMatcher` that returns an assignment wins (its rule is the
       paper's, whatever the assigner);
    2. else a :class:`SourceAssigner` with ``direction == "source"`` gives each source's target,
       and its ``(n_target,)`` projection;
    3. else ``assigner.assign(similarity)``.

    Args:
        matcher: the matcher that produced ``similarity``.
        assigner: the configured assigner.
        similarity: ``(n_target, n_source)``.

    Returns:
        ``(assignment, source_assignment)``: int64 ``(n_target,)`` and, in case 2 only,
        int64 ``(n_source,)`` (else None). Score with
        ``objm.method.metrics.score_problem(problem, assignment, source_assignment=...)``.

    Raises:
        DataError: an invalid similarity matrix or a wrong-shaped assignment.
    """
    s = np.asarray(similarity)
    if isinstance(matcher, SelfAssigningMatcher):
        own = matcher.matcher_assignment(s)
        if own is not None:
            return _checked(own, s.shape[0], s.shape[1], "the matcher's assignment"), None
    if isinstance(assigner, SourceAssigner) and assigner.direction == "source":
        by_source = _checked(assigner.assign_sources(s), s.shape[1], s.shape[0], "the assigner's source assignment")
        return targets_from_sources(s, by_source), by_source
    return np.asarray(assigner.assign(s)), None


def _checked(values: Any, n: int, n_other: int, what: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.shape != (n,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)) \
            or (arr.size and ((arr < -1) | (arr >= n_other)).any()):
        raise DataError(f"{what} must be {n} integer(s) in -1..{n_other - 1}, got shape {arr.shape} "
                        f"dtype {arr.dtype}")
    return arr.astype(np.int64)


def check_similarity(similarity: np.ndarray) -> np.ndarray:
    """Validate a similarity matrix.

    Args:
        similarity: ``(n_target, n_source)`` scores from a matcher.

    Returns:
        The matrix as a float64 array.

    Raises:
        DataError: if it is not 2-D, not numeric, or holds NaN/inf values.
    """
    arr = np.asarray(similarity)
    if arr.ndim != 2:
        raise DataError(
            f"similarity matrix must be 2-D (n_target × n_source), got shape {arr.shape}: "
            "the matcher returned the wrong shape"
        )
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise DataError(f"similarity matrix must hold real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if np.isfinite(arr).all():  # the common case in one pass; the counts only for the message
        return arr
    n_nan = int(np.isnan(arr).sum())
    n_inf = int(np.isinf(arr).sum())
    if n_nan or n_inf:
        parts = [f"{n_nan} NaN value(s)"] if n_nan else []
        parts += [f"{n_inf} infinite value(s)"] if n_inf else []
        raise DataError(
            f"similarity matrix has {' and '.join(parts)} (shape {arr.shape}): the matcher produced invalid scores"
        )
    return arr


def check_threshold(threshold: float | None) -> float | None:
    """Validate an assignment threshold.

    Args:
        threshold: ``None`` (no threshold) or a finite real number.

    Returns:
        The threshold as a float, or None.

    Raises:
        ConfigError: if it is not None and not a finite real number.
    """
    if threshold is None:
        return None
    if isinstance(threshold, bool) or not isinstance(threshold, numbers.Real) or not math.isfinite(threshold):
        raise ConfigError(
            f"threshold must be a finite number or null (no threshold), got {threshold!r}",
            hint="e.g. assigner.threshold=0.5",
        )
    return float(threshold)


def check_normalisation(normalise: str, temperature: float) -> tuple[str, float]:
    """Validate ``assigner.normalise`` and ``assigner.temperature``.

    Returns:
        ``(normalise, temperature)`` (the temperature as a float).

    Raises:
        ConfigError: an unknown normalisation, or a temperature that is not a finite number > 0.
    """
    if normalise not in NORMALISATIONS:
        raise ConfigError(f"assigner.normalise must be one of {', '.join(NORMALISATIONS)}, got {normalise!r}",
                          hint="e.g. assigner.normalise=softmax assigner.temperature=0.5")
    if isinstance(temperature, bool) or not isinstance(temperature, numbers.Real) \
            or not math.isfinite(temperature) or temperature <= 0:
        raise ConfigError(f"assigner.temperature must be a finite number > 0, got {temperature!r}",
                          hint="e.g. assigner.temperature=0.5")
    return normalise, float(temperature)


def zscore_similarity(similarity: np.ndarray) -> np.ndarray:
    """``(S - mean(S)) / std(S)`` over all entries (population std); zeros where ``S`` is constant or empty.

    Raises:
        DataError: on an invalid similarity matrix.
    """
    s = check_similarity(similarity)
    if s.size == 0:
        return s.copy()
    std = float(s.std())
    centred = s - float(s.mean())
    # A spread at rounding level of the values is no spread: a constant S stays all zeros.
    if std <= 1e-12 * max(1.0, float(np.abs(s).max())):
        return np.zeros_like(s)
    return centred / std


def dual_softmax(similarity: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """The dual softmax of ``S``'s z-scores at ``temperature`` (the module docstring's ``P``).

    Args:
        similarity: ``(n_target, n_source)`` scores.
        temperature: ``T`` > 0; smaller is sharper.

    Returns:
        float64 ``(n_target, n_source)`` in (0, 1].

    Raises:
        DataError: on an invalid similarity matrix.
        ConfigError: on an invalid temperature.
    """
    _, t = check_normalisation("softmax", temperature)
    z = zscore_similarity(similarity) / t
    if z.size == 0:
        return z
    rows = np.exp(z - z.max(axis=1, keepdims=True))
    rows /= rows.sum(axis=1, keepdims=True)
    cols = np.exp(z - z.max(axis=0, keepdims=True))
    cols /= cols.sum(axis=0, keepdims=True)
    return rows * cols


def normalise_similarity(similarity: np.ndarray, normalise: str = "none", temperature: float = 1.0) -> np.ndarray:
    """One problem's ``S`` normalised as ``assigner.normalise`` says (the module docstring).

    Args:
        similarity: ``(n_target, n_source)`` scores.
        normalise: ``none``, ``zscore`` or ``softmax``.
        temperature: the softmax's ``T`` (unused otherwise).

    Returns:
        float64 ``(n_target, n_source)``.

    Raises:
        DataError: on an invalid similarity matrix.
        ConfigError: on an unknown normalisation or an invalid temperature.
    """
    normalise, temperature = check_normalisation(normalise, temperature)
    if normalise == "zscore":
        return zscore_similarity(similarity)
    if normalise == "softmax":
        return dual_softmax(similarity, temperature)
    return check_similarity(similarity)


def argmax_assignment(similarity: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """Each target takes its most similar source (not one-to-one).

    Ties go to the lowest source index (``np.argmax``), so results are deterministic.

    Args:
        similarity: ``(n_target, n_source)`` scores.
        threshold: if given, a target whose best score is below it gets ``-1``.

    Returns:
        int64 ``(n_target,)``: source index per target, ``-1`` = unmatched (always
        ``-1`` when there is no source).

    Raises:
        DataError: on an invalid similarity matrix.
        ConfigError: on an invalid threshold.
    """
    s = check_similarity(similarity)
    threshold = check_threshold(threshold)
    n_target, n_source = s.shape
    if n_target == 0 or n_source == 0:
        return np.full(n_target, -1, dtype=np.int64)
    best = np.argmax(s, axis=1).astype(np.int64)
    if threshold is not None:
        best[s[np.arange(n_target), best] < threshold] = -1
    return best


def argmax_by_source(similarity: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """Each source takes its most similar target (many-to-one: a target may get many sources).

    The paper's Fig. 5 ("one target object matched to many source objects"). Ties go to the
    lowest target index.

    Args:
        similarity: ``(n_target, n_source)`` scores.
        threshold: if given, a source whose best score is below it gets ``-1``.

    Returns:
        int64 ``(n_source,)``: target index per source, ``-1`` = none (always ``-1`` when
        there is no target).

    Raises:
        DataError: on an invalid similarity matrix.
        ConfigError: on an invalid threshold.
    """
    s = check_similarity(similarity)
    return argmax_assignment(s.T, threshold=threshold)


def targets_from_sources(similarity: np.ndarray, by_source: np.ndarray) -> np.ndarray:
    """The ``(n_target,)`` view of a per-source assignment.

    Each target gets, of the sources that chose it, the one scoring highest with it (ties:
    the lowest source index); a target no source chose gets ``-1``. This is what callers
    that need a target→source map (the problem log, plots, the robot planner) receive.

    Args:
        similarity: ``(n_target, n_source)`` scores.
        by_source: ``(n_source,)`` target per source, -1 = none.

    Returns:
        int64 ``(n_target,)``.
    """
    s = check_similarity(similarity)
    out = np.full(s.shape[0], -1, dtype=np.int64)
    best = np.full(s.shape[0], -np.inf)
    for j, i in enumerate(np.asarray(by_source).tolist()):
        if i >= 0 and s[i, j] > best[i]:
            out[i], best[i] = j, s[i, j]
    return out


#: How the Hungarian assigner treats a threshold (``assigner.objective``).
OBJECTIVES = ("pairs", "margin")


def check_objective(objective: str) -> str:
    """Validate ``assigner.objective`` (one of :data:`OBJECTIVES`)."""
    if objective not in OBJECTIVES:
        raise ConfigError(f"unknown assigner objective {objective!r}",
                          hint=f"choose one of {', '.join(OBJECTIVES)} (e.g. assigner.objective=margin)")
    return objective


def hungarian_assignment(similarity: np.ndarray, threshold: float | None = None,
                         objective: str = "pairs") -> np.ndarray:
    """One-to-one assignment maximising the total similarity (Hungarian method).

    With ``n_target > n_source`` the extra targets get ``-1``; with
    ``n_target < n_source`` some sources stay unused.

    With a ``threshold``, entries below it are forbidden and the result is the
    matching that uses the most allowed pairs and, among those, has the highest
    total similarity. So ``threshold=-inf`` is exactly no threshold, and a low score
    never steals a target from a pair above the threshold. (Merely dropping the
    below-threshold pairs of the unthresholded optimum would not be optimal: the
    optimum may have paired a target with a forbidden source while an allowed
    one stayed free.)

    ``objective="margin"`` reads the threshold as the value of leaving a target unmatched
    instead: the matching maximises ``Σ (S[i, j] - threshold)`` over the chosen pairs, so a
    pair is taken only where it is worth more than the threshold *and* taking it does not
    cost the other pairs more than it gains (it never re-routes a target to a worse source
    just to fit one more pair in). Without a threshold both objectives are the plain
    Hungarian optimum.

    Args:
        similarity: ``(n_target, n_source)`` scores.
        threshold: if given, pairs scoring below it are never matched.
        objective: ``pairs`` (default: the most allowed pairs, then the highest total) or
            ``margin`` (the highest total margin over the threshold).

    Returns:
        int64 ``(n_target,)``: source index per target, ``-1`` = unmatched.

    Raises:
        DataError: on an invalid similarity matrix.
        ConfigError: on an invalid threshold or objective.
    """
    s = check_similarity(similarity)
    threshold = check_threshold(threshold)
    objective = check_objective(objective)
    n_target, n_source = s.shape
    out = np.full(n_target, -1, dtype=np.int64)
    if n_target == 0 or n_source == 0:
        return out
    if threshold is not None and objective == "margin":
        # Each target may instead take its own "unmatched" column, worth 0; a real pair is
        # worth its margin S - t and only allowed when positive-or-zero (S >= t).
        margin = s - threshold
        allowed = margin >= 0
        if not allowed.any():
            return out
        big = float(np.abs(margin[allowed]).sum()) + 1.0
        real = np.where(allowed, margin, -big)
        alone = np.full((n_target, n_target), -big)
        np.fill_diagonal(alone, 0.0)
        rows, cols = linear_sum_assignment(np.hstack([real, alone]), maximize=True)
        keep = cols < n_source
        keep &= allowed[rows, np.minimum(cols, n_source - 1)]
        out[rows[keep]] = cols[keep]
        return out
    if threshold is None:
        rows, cols = linear_sum_assignment(s, maximize=True)
        out[rows] = cols
        return out
    allowed = s >= threshold
    if not allowed.any():
        return out
    # Lexicographic objective in one solve: each allowed pair is worth a bonus
    # larger than any possible difference in total similarity, so the solver first
    # maximises the number of allowed pairs, then their total. Forbidden pairs
    # score 0 (< any allowed entry) and are dropped afterwards.
    lo, hi = float(s[allowed].min()), float(s[allowed].max())
    k = min(n_target, n_source)
    bonus = (hi - lo) * k + 1.0
    weights = np.where(allowed, s - lo + bonus, 0.0)
    rows, cols = linear_sum_assignment(weights, maximize=True)
    keep = allowed[rows, cols]
    out[rows[keep]] = cols[keep]
    return out
