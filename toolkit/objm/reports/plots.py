"""PNG plots of runs and reports (matplotlib, Agg canvas, no pyplot).

* :func:`plot_match` — one problem: target crops above source crops, a line from each
  target to the source it was assigned, green if correct, red if wrong, grey dashed if
  the target has no valid partner (not counted).
* :func:`plot_similarity` — one problem's similarity matrix (targets × sources) as a heat
  map, the assignment outlined in the same colours.
* :func:`plot_deterioration` — accuracy against setting difficulty per matcher (the
  paper's deterioration curve), the paper's figures dashed in the same colour.
* :func:`plot_confusion` — a per-class confusion matrix (``objm classify``).

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
pyplot: no global backend is chosen or changed, nothing opens a window, and parallel jobs
share no state. matplotlib is imported only when a plot is drawn, so ``objm --help`` and
a run with ``plots=false`` never load it.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["RunPlots", "CurveGroup", "problem_plot_paths", "plot_match", "plot_similarity",
           "plot_deterioration", "plot_confusion", "safe_name"]

log = logging.getLogger("objm.plots")

CORRECT, WRONG, UNCOUNTED = "#1a9850", "#d73027", "#8c8c8c"
_DPI = 100


def safe_name(text: str) -> str:
    """``text`` as a file-name part (``sim:000042`` → ``sim_000042``)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", str(text)).strip("_") or "_"


def problem_plot_paths(folder: Path, problem_id: str) -> tuple[Path, Path]:
    """Where the match and similarity PNGs of ``problem_id`` go in ``folder``."""
    name = safe_name(problem_id)
    return folder / f"match_{name}.png", folder / f"similarity_{name}.png"


def _figure(width: float, height: float, layout: str | None = None) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=_DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG atomically (a reader never sees half a file)."""
    from objm.io.atomic import atomic_open

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb", fsync=False) as fh:
        fig.savefig(fh, format="png", dpi=_DPI, bbox_inches="tight")
    return path


def _line_colour(ok: bool | None) -> tuple[str, str]:
    return (CORRECT, "-") if ok is True else (WRONG, "-") if ok is False else (UNCOUNTED, "--")


def _score(per_target: Sequence[bool | None]) -> tuple[int, int]:
    return sum(1 for v in per_target if v is True), sum(1 for v in per_target if v is not None)


def plot_match(problem: Any, assignment: Sequence[int], per_target: Sequence[bool | None], path: Path,
               title: str | None = None) -> Path:
    """Draw one problem's matches: targets on top, sources below, a line per assignment.

    Args:
        problem: the :class:`~objm.types.MatchingProblem` (its crops' images and labels).
        assignment: per target, the source index it was assigned, or -1.
        per_target: per target, True (correct), False (wrong) or None (no valid partner).
        path: the PNG to write.
        title: the figure title; default the problem id and its score.

    Returns:
        ``path``.
    """
    from matplotlib.lines import Line2D

    targets, sources = list(problem.target), list(problem.source)
    cols = max(len(targets), len(sources), 1)
    fig = _figure(min(24.0, max(4.0, 1.0 * cols)), 3.4)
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
        ax.text(i + box / 2, top + box + 0.05, crop.label or "?", ha="center", va="bottom", fontsize=7)
    for j, crop in enumerate(sources):
        place(crop, j, 0.0)
        ax.text(j + box / 2, -0.05, crop.label or "?", ha="center", va="top", fontsize=7)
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
    return _save(fig, path)


def plot_similarity(similarity: np.ndarray, problem: Any, assignment: Sequence[int],
                    per_target: Sequence[bool | None], path: Path, title: str | None = None) -> Path:
    """Draw a similarity matrix (rows targets, columns sources) with the assignment outlined.

    Args:
        similarity: the ``(n_target, n_source)`` matrix the assigner saw.
        problem: the problem (tick labels: crop labels).
        assignment: per target, the assigned source index or -1.
        per_target: per target, True / False / None (outline colour).
        path: the PNG to write.
        title: the figure title; default the problem id.

    Returns:
        ``path``.
    """
    from matplotlib.patches import Rectangle

    sim = np.asarray(similarity, dtype=float)
    n_t, n_s = sim.shape
    fig = _figure(min(16.0, 2.5 + 0.45 * n_s), min(14.0, 1.8 + 0.42 * n_t))
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(sim, cmap="viridis", aspect="auto", interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="similarity")
    ax.set_yticks(range(n_t), [f"t{i} {c.label or '?'}" for i, c in enumerate(problem.target)], fontsize=7)
    ax.set_xticks(range(n_s), [f"s{j} {c.label or '?'}" for j, c in enumerate(problem.source)], fontsize=7,
                  rotation=45, ha="right")
    ax.set_ylabel("target")
    ax.set_xlabel("source")
    if n_t * n_s <= 144:  # numbers stay legible up to about 12 × 12
        finite = sim[np.isfinite(sim)]
        middle = float(finite.mean()) if finite.size else 0.0
        for i in range(n_t):
            for j in range(n_s):
                ax.text(j, i, f"{sim[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="black" if sim[i, j] > middle else "white")
    for i, a in enumerate(assignment):
        if 0 <= int(a) < n_s:
            colour, style = _line_colour(per_target[i] if i < len(per_target) else None)
            ax.add_patch(Rectangle((int(a) - 0.5, i - 0.5), 1, 1, fill=False, edgecolor=colour, lw=2.5, ls=style))
    ax.set_title(title or f"{problem.id}: similarity (targets × sources)", fontsize=9)
    return _save(fig, path)


@dataclass
class CurveGroup:
    """One panel of the deterioration plot: settings along x, one curve per matcher.

    Attributes:
        title: the panel title (dataset and setting family).
        x_labels: the settings, easiest first.
        ours: matcher → values in percent per setting (None = missing: a gap, never 0).
        paper: matcher → the paper's percent per setting (None where it has none).
    """

    title: str
    x_labels: list[str]
    ours: dict[str, list[float | None]] = field(default_factory=dict)
    paper: dict[str, list[float | None]] = field(default_factory=dict)
    paper_source: str = ""  # e.g. "Table I"; shown in the panel title


def _nan(values: Sequence[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def plot_deterioration(groups: Sequence[CurveGroup], path: Path, ylabel: str = "accuracy [%]") -> Path:
    """Draw accuracy against setting difficulty per matcher, one panel per group.

    Our values are solid lines with dots; the paper's are dashed in the same colour with
    open markers. A missing value breaks the line (NaN) instead of dropping to zero.

    Args:
        groups: the panels.
        path: the PNG to write.
        ylabel: the y-axis label.

    Returns:
        ``path``.
    """
    n = max(1, len(groups))
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig = _figure(5.2 * cols, 3.8 * rows, layout="constrained")  # panel titles clear of the row above
    names = sorted({name for g in groups for name in (*g.ours, *g.paper)}, key=list(
        dict.fromkeys(name for g in groups for name in (*g.ours, *g.paper))).index)
    palette = {name: f"C{k % 10}" for k, name in enumerate(names)}
    for k, group in enumerate(groups):
        ax = fig.add_subplot(rows, cols, k + 1)
        x = np.arange(len(group.x_labels))
        for name in names:
            if name in group.ours:
                ax.plot(x, _nan(group.ours[name]), "-o", color=palette[name], lw=2, ms=5, label=name)
            if any(v is not None for v in group.paper.get(name, ())):
                ax.plot(x, _nan(group.paper[name]), "--", marker="o", mfc="none", color=palette[name], lw=1.2,
                        ms=5, alpha=0.8, label=f"{name} (paper)")
        ax.set_xticks(x, group.x_labels, rotation=20 if len(group.x_labels) > 3 else 0, fontsize=8)
        ax.set_xlim(-0.3, max(len(group.x_labels) - 0.7, 0.3))
        ax.set_ylim(0, 102)  # a curve at 100 % stays visible
        ax.set_ylabel(ylabel)
        ax.set_title(group.title + (f"\n(paper: {group.paper_source})" if group.paper_source and group.paper else ""),
                     fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle("accuracy against setting difficulty (paper: dashed)", fontsize=11)
    return _save(fig, path)


def plot_confusion(matrix: Any, classes: Sequence[str], path: Path, title: str = "confusion matrix") -> Path:
    """Draw a per-class confusion matrix, rows true class, columns predicted, rows normalised.

    Args:
        matrix: ``(K, K)`` counts, ``matrix[true][predicted]``.
        classes: the K class names.
        path: the PNG to write.
        title: the figure title.

    Returns:
        ``path``.
    """
    counts = np.asarray(matrix, dtype=float)
    totals = counts.sum(axis=1, keepdims=True)
    share = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    k = len(classes)
    size = min(18.0, 3.0 + 0.3 * k)
    fig = _figure(size + 1.0, size)
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(share, cmap="Blues", vmin=0, vmax=1, interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="share of the true class")
    font = 8 if k <= 12 else 5
    ax.set_xticks(range(k), list(classes), rotation=90, fontsize=font)
    ax.set_yticks(range(k), list(classes), fontsize=font)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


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
    """

    def __init__(self, folder: Path, *, enabled: bool, first: int = 1, problem_id: str | None = None,
                 matcher: str = "") -> None:
        self.folder, self.enabled, self.first = Path(folder), enabled, first
        self.problem_id, self.matcher = problem_id, matcher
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
                                          title=f"{head}: {correct}/{valid} correct"))
                if similarity.size:
                    written.append(plot_similarity(similarity, problem, assignment, per_target, sim_png,
                                                   title=f"{head}: similarity (targets × sources)"))
            except Exception as exc:  # noqa: BLE001 - see the class docstring
                log.warning("could not draw the plots of problem %s: %s", problem.id, exc)
        self._items.clear()
        return written
