"""Fitting a calibrated "no match": the normalisation, temperature and threshold that maximise F1.

``objm calibrate`` (:mod:`objm.commands.calibrate`) computes each problem's ``S`` once and
hands the problems here as :class:`CalibrationProblem` s. For each setting of the grid
(every ``normalise`` of :data:`objm.method.assignment.NORMALISATIONS` asked for; for
``softmax``, every temperature) :func:`fit_setting`:

1. normalises every ``S`` (:func:`objm.method.assignment.normalise_similarity`);
2. takes the scores of the pairs the assigner makes *without* a threshold, over all
   problems, sorted and de-duplicated (at most ``n_thresholds + 1`` of them, by quantile);
3. tries no threshold and every midpoint between two consecutive such scores, running the
   real assigner with that threshold on every problem (so a Hungarian assignment that
   re-routes a target around a forbidden pair is scored as it will run);
4. keeps the threshold with the highest micro-averaged F1 (:mod:`objm.method.metrics`);
   of equal F1s, the middle one of those thresholds (the most room on both sides).

:func:`fit_calibration` keeps the setting with the highest F1 (of equal ones, the first in
grid order: ``none`` before ``zscore`` before ``softmax``, lower temperatures first). The
held-out figures come from :func:`evaluate` on problems the fit never saw.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from objm.errors import ConfigError, DataError
from objm.method.assignment import check_normalisation, normalise_similarity
from objm.method.metrics import OpenWorldCounts, open_world_metrics
from objm.types import MatchingProblem

__all__ = ["CalibrationProblem", "CurvePoint", "SettingFit", "FitResult", "Assign", "evaluate",
           "candidate_thresholds", "fit_setting", "fit_calibration", "curve"]

#: ``assign(normalised S, threshold)`` → ``(n_target,)`` source index per target, -1 = unmatched.
Assign = Callable[[np.ndarray, "float | None"], np.ndarray]


@dataclass(frozen=True)
class CalibrationProblem:
    """One problem as calibration needs it: its ``S`` and which pairs are right.

    Attributes:
        similarity: ``(n_target, n_source)`` raw scores of the matcher.
        right: bool ``(n_target, n_source)``: target and source share an identity (label, or
            instance in same-instance problems; an unknown identity is never right).
        key: what tells problems apart (the sorted crop keys; overlap checks).
    """

    similarity: np.ndarray
    right: np.ndarray
    key: str = ""

    @classmethod
    def from_problem(cls, problem: MatchingProblem, similarity: np.ndarray) -> "CalibrationProblem":
        """From a dataset's problem and its ``S``."""
        s = np.asarray(similarity, dtype=np.float64)
        t_ids = [problem.identity(c) for c in problem.target]
        s_ids = [problem.identity(c) for c in problem.source]
        right = np.array([[t is not None and t == si for si in s_ids] for t in t_ids], dtype=bool).reshape(s.shape)
        key = "|".join(sorted(c.key for c in problem.source)) + "||" + "|".join(sorted(c.key for c in problem.target))
        return cls(similarity=s, right=right, key=key)

    def counts(self, assignment: np.ndarray) -> OpenWorldCounts:
        """The open-world counts of an assignment of this problem."""
        a = np.asarray(assignment, dtype=np.int64).reshape(-1)
        n_t, n_s = self.right.shape
        if a.shape != (n_t,) or ((a < -1) | (a >= n_s)).any():
            raise DataError(f"an assignment of shape {a.shape} does not fit a {n_t}×{n_s} problem")
        partnered = self.right.any(axis=1)
        matched = a >= 0
        correct = np.zeros(n_t, dtype=bool)
        correct[matched] = self.right[np.flatnonzero(matched), a[matched]]
        return OpenWorldCounts(targets=n_t, partnered=int(partnered.sum()), pairs_predicted=int(matched.sum()),
                               pairs_correct=int(correct.sum()), left_unmatched=int((~partnered & ~matched).sum()))


@dataclass(frozen=True)
class CurvePoint:
    """One threshold's figures (None = no threshold)."""

    threshold: float | None
    counts: OpenWorldCounts

    @property
    def metrics(self) -> dict[str, float | int | None]:
        return open_world_metrics(self.counts)

    @property
    def f1(self) -> float | None:
        return self.metrics["f1"]  # type: ignore[return-value]

    @property
    def precision(self) -> float | None:
        return self.metrics["precision"]  # type: ignore[return-value]

    @property
    def recall(self) -> float | None:
        return self.metrics["recall"]  # type: ignore[return-value]


@dataclass(frozen=True)
class SettingFit:
    """The fit of one (normalise, temperature): its precision–recall curve and best point."""

    normalise: str
    temperature: float
    curve: list[CurvePoint]
    best: CurvePoint


@dataclass(frozen=True)
class FitResult:
    """Every setting's fit and the chosen one."""

    settings: list[SettingFit]
    chosen: SettingFit

    @property
    def normalise(self) -> str:
        return self.chosen.normalise

    @property
    def temperature(self) -> float:
        return self.chosen.temperature

    @property
    def threshold(self) -> float | None:
        return self.chosen.best.threshold


def _normalised(problems: Sequence[CalibrationProblem], normalise: str, temperature: float) -> list[np.ndarray]:
    return [normalise_similarity(p.similarity, normalise, temperature) for p in problems]


def evaluate(problems: Sequence[CalibrationProblem], assign: Assign, threshold: float | None, *,
             normalise: str = "none", temperature: float = 1.0,
             matrices: Sequence[np.ndarray] | None = None) -> OpenWorldCounts:
    """The summed open-world counts of ``assign`` at ``threshold`` over ``problems``.

    Args:
        problems: the problems.
        assign: the assigner, ``assign(normalised S, threshold)``.
        threshold: None = no threshold.
        normalise, temperature: how each ``S`` is normalised first.
        matrices: the normalised matrices, where already computed.
    """
    mats = matrices if matrices is not None else _normalised(problems, normalise, temperature)
    total = OpenWorldCounts()
    for problem, m in zip(problems, mats):
        total = total + problem.counts(assign(m, threshold))
    return total


def candidate_thresholds(matrices: Sequence[np.ndarray], assign: Assign, n_thresholds: int) -> list[float | None]:
    """No threshold, then the midpoints between the sorted distinct scores of the unthresholded pairs.

    Args:
        matrices: the normalised ``S`` of every problem.
        assign: the assigner.
        n_thresholds: the most midpoints (scores are thinned to ``n_thresholds + 1`` quantiles).
    """
    values: list[float] = []
    for m in matrices:
        a = np.asarray(assign(m, None), dtype=np.int64)
        rows = np.flatnonzero(a >= 0)
        values.extend(m[rows, a[rows]].tolist())
    v = np.unique(np.asarray(values, dtype=np.float64))
    if v.size > n_thresholds + 1:
        v = np.unique(np.quantile(v, np.linspace(0.0, 1.0, n_thresholds + 1)))
    return [None, *((v[:-1] + v[1:]) / 2.0).tolist()]


def _best(points: list[CurvePoint]) -> CurvePoint:
    scores = [-1.0 if p.f1 is None else float(p.f1) for p in points]
    top = max(scores)
    tied = [p for p, s in zip(points, scores) if s >= top - 1e-12]
    return tied[(len(tied) - 1) // 2]


def curve(problems: Sequence[CalibrationProblem], assign: Assign, thresholds: Sequence[float | None], *,
          normalise: str = "none", temperature: float = 1.0) -> list[CurvePoint]:
    """The figures at each of ``thresholds`` (the precision–recall curve of one setting)."""
    mats = _normalised(problems, normalise, temperature)
    return [CurvePoint(t, evaluate(problems, assign, t, matrices=mats)) for t in thresholds]


def fit_setting(problems: Sequence[CalibrationProblem], assign: Assign, *, normalise: str = "none",
                temperature: float = 1.0, n_thresholds: int = 64) -> SettingFit:
    """The best threshold of one (normalise, temperature) on ``problems`` (steps 1–4 of the module docstring)."""
    mats = _normalised(problems, normalise, temperature)
    points = [CurvePoint(t, evaluate(problems, assign, t, matrices=mats))
              for t in candidate_thresholds(mats, assign, n_thresholds)]
    return SettingFit(normalise=normalise, temperature=float(temperature), curve=points, best=_best(points))


def fit_calibration(problems: Sequence[CalibrationProblem], assign: Assign, *,
                    normalisations: Sequence[str] = ("none", "zscore", "softmax"),
                    temperatures: Sequence[float] = (0.1, 0.2, 0.5, 1.0, 2.0),
                    n_thresholds: int = 64) -> FitResult:
    """Fit the normalisation, temperature and threshold that maximise F1 on ``problems``.

    Args:
        problems: the fit set (at least one problem).
        assign: the assigner, ``assign(normalised S, threshold)``.
        normalisations: the normalisations to try.
        temperatures: the softmax temperatures to try (``softmax`` only).
        n_thresholds: the most candidate thresholds per setting.

    Raises:
        ConfigError: an empty grid, an unknown normalisation or a bad temperature.
        DataError: no problem to fit on.
    """
    if not problems:
        raise DataError("no problem to calibrate on", hint="raise n_problems")
    if isinstance(n_thresholds, bool) or not isinstance(n_thresholds, int) or n_thresholds < 1:
        raise ConfigError(f"calibrate.n_thresholds must be an integer >= 1, got {n_thresholds!r}")
    grid: list[tuple[str, float]] = []
    for normalise in normalisations:
        temps = sorted(float(check_normalisation(normalise, t)[1]) for t in temperatures) if normalise == "softmax" \
            else [1.0]
        check_normalisation(normalise, 1.0)
        grid.extend((normalise, t) for t in temps)
    if not grid:
        raise ConfigError("calibrate.normalise is empty: nothing to fit",
                          hint="e.g. calibrate.normalise=[none,zscore,softmax]")
    fits = [fit_setting(problems, assign, normalise=n, temperature=t, n_thresholds=n_thresholds) for n, t in grid]
    chosen = fits[0]
    for fit in fits[1:]:
        if (fit.best.f1 or 0.0) > (chosen.best.f1 or 0.0) + 1e-12:
            chosen = fit
    return FitResult(settings=fits, chosen=chosen)
