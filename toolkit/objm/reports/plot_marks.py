"""What the plots write on themselves, as plain data (no matplotlib): testable by value.

* :data:`RANDOM_WEIGHTS_LABEL` — the corner label of every picture of a run with random
  weights (:func:`objm.reports.plots.mark_random_weights` draws it).
* :func:`similarity_decimals` / :func:`similarity_scale` / :func:`similarity_cell_texts` —
  the numbers in a similarity heat map's cells, with as many decimals as the value range
  needs for distinct values to print differently (CLIP-SemFeat's ``S`` often spans
  0.001–0.008, which two decimals print as "0.00" and "0.01"); small values are printed
  scaled, the scale in the colour bar's label.
* :func:`similarity_boxes` — the boxes a heat map outlines: the assigner's choice per
  target (coloured by its outcome) and the true match(es) from the ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["RANDOM_WEIGHTS_LABEL", "similarity_decimals", "similarity_scale", "similarity_cell_texts",
           "scale_label", "SimilarityBox", "similarity_boxes", "BOX_KINDS"]

#: The corner label of pictures of a run with random (not pretrained) weights.
RANDOM_WEIGHTS_LABEL = "RANDOM WEIGHTS: not a pretrained result"

_MAX_DECIMALS = 8
# Below this largest |value|, cells print value / 10**exponent (e.g. "3.5" and "×10⁻³").
_SCALE_BELOW = 0.01


def _finite(values: Any) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    return arr[np.isfinite(arr)]


def similarity_decimals(values: Any) -> int:
    """The decimals (plain, unscaled) that print a matrix's distinct values differently.

    The first guess resolves the value range into about ten steps or more (one decimal
    past the range's leading digit; at least 2); more decimals are added (up to 2 more)
    while values of one row that differ there still print alike (a row is what a target
    chooses from; values in different rows are not compared).

    Args:
        values: the similarity values: a matrix (rows compared within), or any other shape
            (all compared); NaN and infinities are ignored.

    Returns:
        The number of decimals, 2 to 8 (e.g. 2 for 0.1–0.9, 4 for 0.001–0.008).
    """
    arr = np.asarray(values, dtype=float)
    rows = [_finite(r) for r in arr] if arr.ndim == 2 else [_finite(arr)]
    v = _finite(arr)
    if v.size == 0:
        return 2
    span = float(v.max() - v.min())
    size = span if span > 0 else float(np.abs(v).max())
    if size == 0:
        return 2
    decimals = min(_MAX_DECIMALS, max(2, math.ceil(-math.log10(size) + 1e-12) + 1))
    cap = min(_MAX_DECIMALS, decimals + 2)

    def distinct(d: int) -> int:
        return sum(len(np.unique(np.round(r, d))) for r in rows)

    wanted = distinct(cap)
    while decimals < cap and distinct(decimals) < wanted:
        decimals += 1
    return decimals


def similarity_scale(values: Any) -> tuple[int, int]:
    """How cells print: ``(exponent, decimals)`` for ``f"{v / 10**exponent:.{decimals}f}"``.

    Values whose largest magnitude is under 0.01 print scaled (exponent the largest
    magnitude's power of ten: 0.001–0.008 → exponent -3, one decimal: "1.0" … "8.0"); the
    rest print as they are (exponent 0) with :func:`similarity_decimals` decimals.
    """
    v = _finite(values)
    decimals = similarity_decimals(v)
    top = float(np.abs(v).max()) if v.size else 0.0
    if 0 < top < _SCALE_BELOW:
        exponent = math.floor(math.log10(top))
        return exponent, max(0, decimals + exponent)
    return 0, decimals


def similarity_cell_texts(similarity: Any) -> tuple[list[list[str]], int]:
    """Every cell's text and the exponent of the scale they are printed in.

    Args:
        similarity: the ``(n_target, n_source)`` matrix.

    Returns:
        ``(texts, exponent)``: ``texts[i][j]`` for cell (i, j) ("nan" for a non-finite
        value); the cells show ``value / 10**exponent`` (0: as they are).
    """
    sim = np.asarray(similarity, dtype=float)
    exponent, decimals = similarity_scale(sim)
    factor = 10.0 ** exponent
    texts = [[f"{x / factor:.{decimals}f}" if math.isfinite(x) else "nan" for x in row] for row in sim.tolist()]
    return texts, exponent


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def scale_label(exponent: int) -> str:
    """The colour bar's note of the cells' scale: ``" (×10⁻³)"`` for exponent -3, ``""`` for 0.

    Unicode superscripts (in matplotlib's default font), not mathtext: a figure with mathtext
    parsed and laid it out for about a tenth of a second, a third of a heat map's picture.
    """
    return f" (×10{str(int(exponent)).translate(_SUPERSCRIPT)})" if exponent else ""


#: Box kinds of :func:`similarity_boxes`, in legend order, with their legend text.
BOX_KINDS = {
    "correct": "chosen: correct",
    "wrong": "chosen: wrong",
    "uncounted": "chosen: no valid partner (not counted)",
    "truth": "true match (ground truth)",
}


@dataclass(frozen=True)
class SimilarityBox:
    """One outlined cell: target ``row``, source ``col``, and a kind of :data:`BOX_KINDS`."""

    row: int
    col: int
    kind: str


def similarity_boxes(problem: Any, assignment: Sequence[int], per_target: Sequence[bool | None]
                     ) -> list[SimilarityBox]:
    """The cells a heat map outlines: the chosen source of each target and its true match(es).

    A true match is a source with the target's identity (its label, or its instance in a
    same-instance problem: :meth:`objm.types.MatchingProblem.identity`); a target may have
    several (cross-instance twins) or none.

    Args:
        problem: the :class:`~objm.types.MatchingProblem` (its crops' ground truth).
        assignment: per target, the chosen source index or -1.
        per_target: per target, True (correct), False (wrong) or None (not counted).

    Returns:
        The chosen boxes (``correct``/``wrong``/``uncounted``) by target, then the ``truth`` boxes.
    """
    sources = list(problem.source)
    boxes = []
    for i, a in enumerate(assignment):
        if 0 <= int(a) < len(sources):
            ok = per_target[i] if i < len(per_target) else None
            boxes.append(SimilarityBox(i, int(a), "correct" if ok is True else "wrong" if ok is False else "uncounted"))
    identity = getattr(problem, "identity", lambda c: c.label)
    for i, target in enumerate(problem.target):
        want = identity(target)
        if want is None:
            continue
        boxes.extend(SimilarityBox(i, j, "truth") for j, s in enumerate(sources) if identity(s) == want)
    return boxes
