"""Built-in assigners (entry-point group ``objm.assigners``): similarity → assignment.

Thin, configurable wrappers over :mod:`objm.method.assignment`, which holds the algorithms.

Both take the same "no match" options:

- ``threshold``: pairs scoring below it stay unmatched (None: always match);
- ``normalise`` (``none`` | ``zscore`` | ``softmax``) and ``temperature``: each problem's ``S`` is
  normalised first (:func:`objm.method.assignment.normalise_similarity`) and the threshold
  applies to the normalised scores;
- ``calibration``: a calibration file (``objm calibrate … --out cal.yaml``) that sets the three
  above (:mod:`objm.method.calibration`); they must then stay at their defaults. ``objm run``
  also checks that the file was fitted for the run's matcher and assigner.
"""

from __future__ import annotations

import numpy as np

from objm.method.assignment import (DIRECTIONS, argmax_assignment, argmax_by_source, check_normalisation,
                                    check_objective, check_threshold, hungarian_assignment, normalise_similarity,
                                    targets_from_sources)
from objm.method.calibration import Calibration, read_calibration
from objm.errors import ConfigError

__all__ = ["ArgmaxAssigner", "HungarianAssigner"]


class _NoMatchOptions:
    """The threshold, normalisation and calibration both assigners share (the module docstring)."""

    threshold: float | None
    normalise: str
    temperature: float
    calibration: Calibration | None

    def _no_match(self, threshold: float | None, normalise: str, temperature: float,
                  calibration: str | None) -> None:
        self.threshold = check_threshold(threshold)
        self.normalise, self.temperature = check_normalisation(normalise, temperature)
        self.calibration = None
        if calibration is None:
            return
        set_here = [f"{k}={v}" for k, v, default in (("threshold", threshold, None), ("normalise", normalise, "none"),
                                                     ("temperature", temperature, 1.0)) if v != default]
        if set_here:
            raise ConfigError(f"assigner.calibration={calibration} sets threshold, normalise and temperature; "
                              f"it cannot be combined with assigner.{', assigner.'.join(set_here)}",
                              hint="drop those overrides, or drop assigner.calibration")
        self.calibration = read_calibration(str(calibration))
        self.threshold = self.calibration.threshold
        self.normalise, self.temperature = self.calibration.normalise, self.calibration.temperature

    def normalised(self, similarity: np.ndarray) -> np.ndarray:
        """``S`` normalised as configured (``S`` itself, checked, with ``normalise=none``)."""
        return normalise_similarity(similarity, self.normalise, self.temperature)


class ArgmaxAssigner(_NoMatchOptions):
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
            (normalised) score is below it stays unmatched (-1). None (default) always matches.
        direction: ``target`` (default) or ``source``.
        normalise: ``none`` (default), ``zscore`` or ``softmax``: each problem's ``S`` first.
        temperature: the softmax's temperature (> 0).
        calibration: a calibration file that sets the three above; None (default) = none.

    Raises:
        ConfigError: if ``threshold`` is not None or a finite number, ``direction`` or ``normalise``
            is unknown, ``temperature`` is not > 0, or ``calibration`` is combined with them.
        DataError: the calibration file is missing or invalid.
    """

    def __init__(self, threshold: float | None = None, direction: str = "target", normalise: str = "none",
                 temperature: float = 1.0, calibration: str | None = None) -> None:
        self._no_match(threshold, normalise, temperature, calibration)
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
        s = self.normalised(similarity)
        if self.direction == "source":
            return targets_from_sources(s, self.assign_sources(s))
        return argmax_assignment(s, threshold=self.threshold)

    def assign_sources(self, similarity: np.ndarray) -> np.ndarray:
        """Argmax per source column: each source's most similar target.

        Args:
            similarity: ``(n_target, n_source)`` scores.

        Returns:
            int64 ``(n_source,)``: target index per source, -1 = none.

        Raises:
            DataError: if the matrix is not 2-D or holds NaN/inf.
        """
        return argmax_by_source(self.normalised(similarity), threshold=self.threshold)


class HungarianAssigner(_NoMatchOptions):
    """One-to-one assignment maximising total similarity (Hungarian method).

    Args:
        threshold: if not None, pairs scoring (after normalisation) below it are never
            matched; the result is the matching with the most allowed pairs and, among
            those, the highest total. None (default) matches min(n_target, n_source) pairs.
        normalise: ``none`` (default), ``zscore`` or ``softmax``: each problem's ``S`` first
            (the assignment maximises the normalised total).
        temperature: the softmax's temperature (> 0).
        calibration: a calibration file that sets the three above; None (default) = none.
        objective: with a threshold, ``pairs`` (default: the most allowed pairs, then the
            highest total) or ``margin`` (the highest total of ``S - threshold``: a target is
            left unmatched rather than re-routed to a worse source to fit one more pair in);
            see :func:`objm.method.assignment.hungarian_assignment`.

    Raises:
        ConfigError: if ``threshold`` is not None or a finite number, ``normalise`` or
            ``objective`` is unknown, ``temperature`` is not > 0, or ``calibration`` is combined
            with the fitted options.
        DataError: the calibration file is missing or invalid.
    """

    def __init__(self, threshold: float | None = None, normalise: str = "none", temperature: float = 1.0,
                 calibration: str | None = None, objective: str = "pairs") -> None:
        self.objective = check_objective(objective)
        self._no_match(threshold, normalise, temperature, calibration)

    def assign(self, similarity: np.ndarray) -> np.ndarray:
        """Hungarian assignment.

        Args:
            similarity: ``(n_target, n_source)`` scores.

        Returns:
            int64 ``(n_target,)``: source index per target, -1 = unmatched.

        Raises:
            DataError: if the matrix is not 2-D or holds NaN/inf.
        """
        return hungarian_assignment(self.normalised(similarity), threshold=self.threshold,
                                    objective=self.objective)
