"""PNG plots of runs and reports (matplotlib, Agg canvas, no pyplot).

* :func:`plot_match` — one problem: target crops above source crops, a line from each
  target to the source it was assigned, green if correct, red if wrong, grey dashed if
  the target has no valid partner (not counted).
* :func:`plot_similarity` — one problem's similarity matrix (targets × sources) as a heat
  map, its values printed with the decimals their range needs, the chosen match outlined
  in the same colours, the true match (ground truth) as a white dashed box, a legend below.
* :func:`plot_deterioration` — accuracy per setting and matcher (the paper's deterioration
  curve), the paper's figures dashed in the same colour where they are of the same setting
  (:mod:`objm.reports.deterioration`, re-exported here).
* :func:`plot_confusion` — a per-class confusion matrix (``objm classify``).

Each ``plot_*`` writes the figure its ``*_figure`` twin builds (tests read a figure's texts
back from the twin). With ``random_weights=True`` (a run whose matcher used random weights)
a picture carries a red "random weights" label (:func:`mark_random_weights`). What the
plots write on themselves is computed, as plain data, in :mod:`objm.reports.plot_marks`.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
pyplot (:mod:`objm.reports.figures`): no global backend is chosen or changed, nothing opens
a window, and parallel jobs share no state. matplotlib is imported only when a plot is
drawn, so ``objm --help`` and a run with ``plots=false`` never load it.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from objm.reports.deterioration import CurveGroup, deterioration_figure, plot_deterioration
from objm.reports.figures import CORRECT, UNCOUNTED, WRONG, mark_random_weights, new_figure, plain_text, save_png
from objm.reports.plot_marks import (BOX_KINDS, RANDOM_WEIGHTS_LABEL, scale_label, similarity_boxes,
                                     similarity_cell_texts, similarity_decimals)

__all__ = ["RunPlots", "CurveGroup", "problem_plot_paths", "plot_match", "plot_similarity",
           "plot_deterioration", "plot_confusion", "safe_name", "mark_random_weights", "match_figure",
           "similarity_figure", "deterioration_figure", "confusion_figure", "RANDOM_WEIGHTS_LABEL",
           "similarity_decimals", "CORRECT", "WRONG", "UNCOUNTED"]

log = logging.getLogger("objm.plots")

def safe_name(text: str) -> str:
    """``text`` as a file-name part (``sim:000042`` → ``sim_000042``)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", str(text)).strip("_") or "_"


def problem_plot_paths(folder: Path, problem_id: str) -> tuple[Path, Path]:
    """Where the match and similarity PNGs of ``problem_id`` go in ``folder``."""
    name = safe_name(problem_id)
    return folder / f"match_{name}.png", folder / f"similarity_{name}.png"


def _line_colour(ok: bool | None) -> tuple[str, str]:
    return (CORRECT, "-") if ok is True else (WRONG, "-") if ok is False else (UNCOUNTED, "--")


def _score(per_target: Sequence[bool | None]) -> tuple[int, int]:
    return sum(1 for v in per_target if v is True), sum(1 for v in per_target if v is not None)


def match_figure(problem: Any, assignment: Sequence[int], per_target: Sequence[bool | None],
                 title: str | None = None, *, random_weights: bool = False) -> Any:
    """The figure :func:`plot_match` writes (its arguments, without the path)."""
    from matplotlib.lines import Line2D

    targets, sources = list(problem.target), list(problem.source)
    cols = max(len(targets), len(sources), 1)
    fig = new_figure(min(24.0, max(4.0, 1.0 * cols)), 3.4)
    ax = fig.add_subplot(1, 1, 1)
    box, top = 0.9, 1.7  # crop cell size; bottom edge of the target row

    def place(crop: Any, x: float, y: float) -> None:
        h, w = crop.image.shape[:2]
        scale = box / max(h, w, 1)
        dw, dh = w * scale, h * scale
        left, bottom = x + (box - dw) / 2, y + (box - dh) / 2
        ax.imshow(crop.image, extent=(left, left + dw, bottom, bottom + dh), interpolation="antialiased")

    for i, crop in enumerate(targets):
        place(crop, i, top)
        plain_text(ax, i + box / 2, top + box + 0.05, crop.label or "?", ha="center", va="bottom", fontsize=7,
                   color="black", in_layout=True)
    for j, crop in enumerate(sources):
        place(crop, j, 0.0)
        plain_text(ax, j + box / 2, -0.05, crop.label or "?", ha="center", va="top", fontsize=7, color="black",
                   in_layout=True)
    for i, a in enumerate(assignment):
        ok = per_target[i] if i < len(per_target) else None
        if 0 <= int(a) < len(sources):
            colour, style = _line_colour(ok)
            ax.plot([i + box / 2, int(a) + box / 2], [top - 0.02, box + 0.02], color=colour, linestyle=style, lw=2)
        elif ok is False:  # left unassigned although its partner is there: wrong, and no line to show it
            ax.text(i + box / 2, top - 0.08, "×", color=WRONG, ha="center", va="top", fontsize=14, fontweight="bold")
    correct, valid = _score(per_target)
    ax.set_title(title or f"{problem.id}: {correct}/{valid} correct", fontsize=9)
    ax.text(-0.15, top + box / 2, "target", rotation=90, ha="right", va="center", fontsize=8)
    ax.text(-0.15, box / 2, "source", rotation=90, ha="right", va="center", fontsize=8)
    ax.set_xlim(-0.3, cols)
    ax.set_ylim(-0.35, top + box + 0.35)
    ax.set_aspect("equal")
    ax.axis("off")
    kinds = set(per_target)  # a legend entry only for what the figure shows
    handles = [Line2D([], [], color=c, lw=2, ls=ls, label=name) for ok, c, ls, name in (
        (True, CORRECT, "-", "correct"), (False, WRONG, "-", "wrong"), (None, UNCOUNTED, "--", "no valid partner"))
        if ok in kinds]
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=7, frameon=False)
    if random_weights:
        mark_random_weights(fig)
    return fig


def plot_match(problem: Any, assignment: Sequence[int], per_target: Sequence[bool | None], path: Path,
               title: str | None = None, *, random_weights: bool = False) -> Path:
    """Draw one problem's matches: targets on top, sources below, a line per assignment.

    Args:
        problem: the :class:`~objm.types.MatchingProblem` (its crops' images and labels).
        assignment: per target, the source index it was assigned, or -1.
        per_target: per target, True (correct), False (wrong) or None (no valid partner).
        path: the PNG to write.
        title: the figure title; default the problem id and its score.
        random_weights: the matcher used random weights: mark the picture so (:func:`mark_random_weights`).

    Returns:
        ``path``.
    """
    return save_png(match_figure(problem, assignment, per_target, title, random_weights=random_weights), path)


#: Outline styles of the heat map's boxes (:data:`~objm.reports.plot_marks.BOX_KINDS`): colour, width, dashes.
_BOX_STYLE = {"correct": (CORRECT, 2.8, "-"), "wrong": (WRONG, 2.8, "-"), "uncounted": (UNCOUNTED, 2.2, "--"),
              "truth": ("white", 1.6, (0, (2.0, 1.4)))}
_TRUTH_INSET = 0.15  # the true-match box sits inside the cell, so a chosen box around it stays visible


def _box_artist(kind: str, row: float = 0.0, col: float = 0.0, legend: bool = False) -> Any:
    from matplotlib import patheffects
    from matplotlib.patches import Rectangle

    colour, width, style = _BOX_STYLE[kind]
    inset = _TRUTH_INSET if kind == "truth" else 0.0
    patch = Rectangle((col - 0.5 + inset, row - 0.5 + inset), 1 - 2 * inset, 1 - 2 * inset, fill=False,
                      edgecolor=colour, lw=width, ls=style, label=BOX_KINDS[kind] if legend else None)
    if kind == "truth":  # white on a dark outline: seen on every colour of the map (and on the legend's white)
        patch.set_path_effects([patheffects.withStroke(linewidth=width + 1.8, foreground="black")])
    return patch


def similarity_figure(similarity: np.ndarray, problem: Any, assignment: Sequence[int],
                      per_target: Sequence[bool | None], title: str | None = None, *,
                      random_weights: bool = False) -> Any:
    """The figure :func:`plot_similarity` writes (its arguments, without the path)."""
    sim = np.asarray(similarity, dtype=float)
    n_t, n_s = sim.shape
    texts, exponent = similarity_cell_texts(sim)
    shown = sim / 10.0 ** exponent  # the colour bar reads in the cells' scale
    fig = new_figure(min(16.0, 3.2 + 0.5 * n_s), min(14.0, 2.6 + 0.42 * n_t), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(shown, cmap="viridis", aspect="auto", interpolation="nearest")
    scale = scale_label(exponent)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label=f"similarity{scale}")
    ax.set_yticks(range(n_t), [f"t{i} {c.label or '?'}" for i, c in enumerate(problem.target)], fontsize=7)
    ax.set_xticks(range(n_s), [f"s{j} {c.label or '?'}" for j, c in enumerate(problem.source)], fontsize=7,
                  rotation=45, ha="right")
    ax.set_ylabel("target")
    ax.set_xlabel("source")
    if n_t * n_s <= 144:  # numbers stay legible up to about 12 × 12
        finite = shown[np.isfinite(shown)]
        middle = float(finite.min() + finite.max()) / 2 if finite.size else 0.0
        size = 6 if max((len(t) for row in texts for t in row), default=0) > 6 else 7
        for i in range(n_t):
            for j in range(n_s):
                plain_text(ax, j, i, texts[i][j], fontsize=size, color="black" if shown[i, j] > middle else "white")
    kinds = []
    for box in similarity_boxes(problem, assignment, per_target):
        ax.add_patch(_box_artist(box.kind, box.row, box.col))
        kinds.append(box.kind)
    handles = [_box_artist(k, legend=True) for k in BOX_KINDS if k in kinds]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=7, frameon=False,
                   handlelength=1.6, handleheight=1.2)
    ax.set_title(title or f"{problem.id}: similarity (targets × sources)", fontsize=9)
    if random_weights:
        mark_random_weights(fig)
    return fig


def plot_similarity(similarity: np.ndarray, problem: Any, assignment: Sequence[int],
                    per_target: Sequence[bool | None], path: Path, title: str | None = None, *,
                    random_weights: bool = False) -> Path:
    """Draw a similarity matrix (rows targets, columns sources): the chosen and the true matches outlined.

    Cells print their values with as many decimals as the range needs to tell them apart,
    values under 0.01 scaled (the scale in the colour bar's label;
    :func:`~objm.reports.plot_marks.similarity_cell_texts`). Each target's chosen source is
    outlined in its outcome's colour (green correct, red wrong, grey dashed not counted);
    its true match(es) by a white dashed box inside the cell; a legend names them.

    Args:
        similarity: the ``(n_target, n_source)`` matrix the assigner saw.
        problem: the problem (tick labels: crop labels; true matches: its ground truth).
        assignment: per target, the assigned source index or -1.
        per_target: per target, True / False / None (outline colour).
        path: the PNG to write.
        title: the figure title; default the problem id.
        random_weights: the matcher used random weights: mark the picture so.

    Returns:
        ``path``.
    """
    return save_png(similarity_figure(similarity, problem, assignment, per_target, title,
                                   random_weights=random_weights), path)


def confusion_figure(matrix: Any, classes: Sequence[str], title: str = "confusion matrix", *,
                     random_weights: bool = False) -> Any:
    """The figure :func:`plot_confusion` writes (its arguments, without the path)."""
    counts = np.asarray(matrix, dtype=float)
    totals = counts.sum(axis=1, keepdims=True)
    share = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    k = len(classes)
    size = min(18.0, 3.0 + 0.3 * k)
    fig = new_figure(size + 1.0, size)
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(share, cmap="Blues", vmin=0, vmax=1, interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="share of the true class")
    font = 8 if k <= 12 else 5
    ax.set_xticks(range(k), list(classes), rotation=90, fontsize=font)
    ax.set_yticks(range(k), list(classes), fontsize=font)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=10)
    if random_weights:
        mark_random_weights(fig)
    return fig


def plot_confusion(matrix: Any, classes: Sequence[str], path: Path, title: str = "confusion matrix", *,
                   random_weights: bool = False) -> Path:
    """Draw a per-class confusion matrix, rows true class, columns predicted, rows normalised.

    Args:
        matrix: ``(K, K)`` counts, ``matrix[true][predicted]``.
        classes: the K class names.
        path: the PNG to write.
        title: the figure title.
        random_weights: the model used random weights: mark the picture so.

    Returns:
        ``path``.
    """
    return save_png(confusion_figure(matrix, classes, title, random_weights=random_weights), path)


class RunPlots:
    """Collects the problems a run plots, while they are in memory, and draws them at the end.

    The pipeline offers every problem it scores; this keeps the first ``first`` of them
    and ``problem_id``, so a run draws a few plots whatever its size. A plot that fails
    is logged, never raised: plots are a by-product and must not cost a run its results.

    Args:
        folder: where the PNGs go (the run directory's ``plots/``).
        enabled: the ``plots`` knob.
        first: how many of the first scored problems to plot.
        problem_id: one more problem to plot, by id (or None).
        matcher: the matcher's name, for titles.
        random_weights: the matcher used random weights: every picture is marked so.
    """

    def __init__(self, folder: Path, *, enabled: bool, first: int = 1, problem_id: str | None = None,
                 matcher: str = "", random_weights: bool = False) -> None:
        self.folder, self.enabled, self.first = Path(folder), enabled, first
        self.problem_id, self.matcher, self.random_weights = problem_id, matcher, bool(random_weights)
        self._items: list[tuple[Any, np.ndarray, np.ndarray, list[bool | None]]] = []
        self._taken = 0

    def offer(self, problem: Any, similarity: np.ndarray, assignment: np.ndarray,
              per_target: Sequence[bool | None]) -> None:
        """Keep ``problem`` if it is one to plot."""
        if not self.enabled:
            return
        # A problem with an empty side has nothing to draw: the first plots are of ones that have.
        early = self._taken < self.first and np.asarray(similarity).size > 0
        self._taken += early
        if early or problem.id == self.problem_id:
            self._items.append((problem, np.array(similarity), np.array(assignment), list(per_target)))

    @property
    def missing(self) -> str | None:
        """The chosen ``problem_id`` if it was not offered and its PNGs are absent (to rebuild)."""
        if not self.enabled or self.problem_id is None or any(p.id == self.problem_id for p, *_ in self._items):
            return None
        if all(p.exists() for p in problem_plot_paths(self.folder, self.problem_id)):
            return None
        return self.problem_id

    def write(self) -> list[Path]:
        """Draw every kept problem; returns the PNGs written."""
        written: list[Path] = []
        for problem, similarity, assignment, per_target in self._items:
            match_png, sim_png = problem_plot_paths(self.folder, problem.id)
            correct, valid = _score(per_target)
            head = f"{self.matcher} · {problem.id}" if self.matcher else problem.id
            try:
                written.append(plot_match(problem, assignment, per_target, match_png,
                                          title=f"{head}: {correct}/{valid} correct",
                                          random_weights=self.random_weights))
                if similarity.size:
                    written.append(plot_similarity(similarity, problem, assignment, per_target, sim_png,
                                                   title=f"{head}: similarity (targets × sources)",
                                                   random_weights=self.random_weights))
            except Exception as exc:  # noqa: BLE001 - see the class docstring
                log.warning("could not draw the plots of problem %s: %s", problem.id, exc)
        self._items.clear()
        return written
