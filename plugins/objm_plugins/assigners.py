"""Built-in assigners (entry-point group ``objm.assigners``): similarity → assignment.

Thin, configurable wrappers over :mod:`objm.method.assignment`, which holds the algorithms.
"""

from __future__ import annotations

import numpy as np

from objm.method.assignment import (DIRECTIONS, argmax_assignment, argmax_by_source, check_threshold, hungarian_assignment,
                             targets_from_sources)
from objm.errors import ConfigError

__all__ = ["ArgmaxAssigner", "HungarianAssigner"]


class ArgmaxAssigner:
    """Argmax assignment, read per target (default) or per source.

    - ``direction="target"``: each target takes its most similar source (two targets may
      share one); the accuracy counts targets (DESIGN.md).
    - ``direction="source"``: each source takes its most similar target, so one target may be
      matched to many sources: the reading of the paper's Fig. 5 ("one target object matched
      to many source objects"). The accuracy then counts *sources*: a source is valid if its
      identity (label, or instance in same-instance problems) appears among the targets,
      correct if its chosen target has that identity; accuracy = total correct sources /
      total valid sources over all problems (:func:`objm.method.metrics.score_problem` with
      ``source_assignment``). ``assign(S)`` still returns ``(n_target,)``: per target, the
      best-scoring source that chose it, or -1 (:func:`objm.method.assignment.targets_from_sources`),
      and :meth:`assign_sources` the ``(n_source,)`` choice itself
      (the :class:`objm.method.assignment.SourceAssigner` capability).

    Args:
        threshold: if not None, a target (a source, with ``direction="source"``) whose best
            score is below it stays unmatched (-1). None (default) always matches.
        direction: ``target`` (default) or ``source``.

    Raises:
        ConfigError: if ``threshold`` is not None or a finite number, or ``direction`` is unknown.
    """

    def __init__(self, threshold: float | None = None, direction: str = "target") -> None:
        self.threshold = check_threshold(threshold)
        if direction not in DIRECTIONS:
            raise ConfigError(f"assigner.direction must be 'target' (each target takes a source) or 'source' "
                              f"(each source takes a target), got {direction!r}", hint="e.g. assigner.direction=source")
        self.direction = direction

    def assign(self, similarity: np.ndarray) -> np.ndarray:
        """Argmax per target row (``direction=target``), or the target view of the per-source argmax.

        Args:
            similarity: ``(n_target, n_source)`` scores.

        Returns:
            int64 ``(n_target,)``: source index per target, -1 = unmatched.

        Raises:
            DataError: if the matrix is not 2-D or holds NaN/inf.
        """
        if self.direction == "source":
            return targets_from_sources(similarity, self.assign_sources(similarity))
        return argmax_assignment(similarity, threshold=self.threshold)

    def assign_sources(self, similarity: np.ndarray) -> np.ndarray:
        """Argmax per source column: each source's most similar target.

        Args:
            similarity: ``(n_target, n_source)`` scores.

        Returns:
            int64 ``(n_source,)``: target index per source, -1 = none.

        Raises:
            DataError: if the matrix is not 2-D or holds NaN/inf.
        """
        return argmax_by_source(similarity, threshold=self.threshold)


class HungarianAssigner:
    """One-to-one assignment maximising total similarity (Hungarian method).

    Args:
        threshold: if not None, pairs scoring below it are never matched; the
            result is the matching with the most allowed pairs and, among those,
            the highest total. None (default) matches min(n_target, n_source) pairs.

    Raises:
        ConfigError: if ``threshold`` is not None or a finite number.
    """

    def __init__(self, threshold: float | None = None) -> None:
        self.threshold = check_threshold(threshold)

    def assign(self, similarity: np.ndarray) -> np.ndarray:
        """Hungarian assignment.

        Args:
            similarity: ``(n_target, n_source)`` scores.

        Returns:
            int64 ``(n_target,)``: source index per target, -1 = unmatched.

        Raises:
            DataError: if the matrix is not 2-D or holds NaN/inf.
        """
        return hungarian_assignment(similarity, threshold=self.threshold)
