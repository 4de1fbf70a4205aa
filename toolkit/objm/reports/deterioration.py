"""The deterioration plot: accuracy per setting and matcher, one panel per :class:`CurveGroup`
(:func:`objm.reports.table.curve_groups` builds them from a report), the paper's figures
dashed beside ours where they measured the same setting.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from objm.reports.figures import mark_random_weights, new_figure, save_png

__all__ = ["CurveGroup", "deterioration_figure", "plot_deterioration"]


@dataclass
class CurveGroup:
    """One panel of the deterioration plot: settings along x, one curve per matcher.

    Attributes:
        title: the panel title (dataset and setting family).
        x_labels: the settings, easiest first.
        ours: matcher → values in percent per setting (None = missing: a gap, never 0).
        paper: matcher → the paper's percent per setting (None where it has none).
        paper_source: where the paper's figures come from, e.g. ``"Table I, APC"``.
        note: a line under the title, e.g. why no paper line is drawn.
        random_weights: the matchers (keys of ``ours``) whose runs used random weights.
    """

    title: str
    x_labels: list[str]
    ours: dict[str, list[float | None]] = field(default_factory=dict)
    paper: dict[str, list[float | None]] = field(default_factory=dict)
    paper_source: str = ""  # e.g. "Table I"; shown in the panel title
    note: str = ""
    random_weights: list[str] = field(default_factory=list)


def _nan(values: Sequence[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def deterioration_figure(groups: Sequence[CurveGroup], ylabel: str = "accuracy [%]") -> Any:
    """The figure :func:`plot_deterioration` writes (its arguments, without the path)."""
    from matplotlib.lines import Line2D

    n = max(1, len(groups))
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig = new_figure(4.4 * cols, 3.3 * rows + 0.9, layout="constrained")  # titles clear of the row above
    axes = fig.subplots(rows, cols, squeeze=False, sharey=True)
    names = list(dict.fromkeys(name for g in groups for name in (*g.ours, *g.paper)))
    palette = {name: f"C{k % 10}" for k, name in enumerate(names)}
    random = {name for g in groups for name in g.random_weights}
    any_paper = False
    for k, ax in enumerate(axes.flat):
        if k >= len(groups):
            ax.set_visible(False)  # no empty frames in a grid
            continue
        group = groups[k]
        x = np.arange(len(group.x_labels))
        here = [name for name in names if name in group.ours or name in group.paper]
        drawn = False
        for rank, name in enumerate(here):
            # Dodged a little sideways, so that equal values (two matchers at 100 %) stay visible.
            xs = x + (rank - (len(here) - 1) / 2) * min(0.08, 0.3 / max(1, len(here)))
            if name in group.ours:
                ours = _nan(group.ours[name])
                ax.plot(xs, ours, "-o", color=palette[name], lw=2, ms=5)
                if len(x) <= 2:  # a lone point says little without its number
                    for xi, v in zip(xs, ours):
                        if np.isfinite(v):
                            ax.annotate(f"{v:.1f}", (xi, v), textcoords="offset points", xytext=(0, 6),
                                        ha="center", fontsize=7, color=palette[name], va="bottom")
            if any(v is not None for v in group.paper.get(name, ())):
                ax.plot(xs, _nan(group.paper[name]), "--", marker="o", mfc="none", color=palette[name], lw=1.2,
                        ms=5, alpha=0.8)
                drawn = True
        any_paper |= drawn
        ax.set_xticks(x, group.x_labels, rotation=20 if len(group.x_labels) > 3 else 0, fontsize=8)
        ax.set_xlim(-0.5, len(group.x_labels) - 0.5)
        ax.set_ylim(0, 108)  # a curve at 100 % (and its value) stays visible
        if k % cols == 0:
            ax.set_ylabel(ylabel)
        sub = f"dashed: the paper's {group.paper_source}" if drawn and group.paper_source else group.note
        ax.set_title(group.title + (f"\n{textwrap.fill(sub, 56, break_on_hyphens=False)}" if sub else ""), fontsize=9)
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=palette[name], lw=2, marker="o", ms=5,
                      label=name + (" [random weights]" if name in random else "")) for name in names]
    handles.append(Line2D([], [], color="0.2", lw=2, marker="o", ms=5, label="objm (these runs)"))
    if any_paper:
        handles.append(Line2D([], [], color="0.2", lw=1.2, ls="--", marker="o", mfc="none", ms=5,
                              label="the paper (source under each title)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)), fontsize=8, frameon=False)
    fig.suptitle("accuracy per setting: objm solid" + (", the paper dashed" if any_paper else ""), fontsize=11)
    if random:
        mark_random_weights(fig)
    return fig


def plot_deterioration(groups: Sequence[CurveGroup], path: Path, ylabel: str = "accuracy [%]") -> Path:
    """Draw accuracy against setting difficulty per matcher, one panel per group.

    Our values are solid lines with dots; the paper's are dashed in the same colour with
    open markers, each panel naming the table they come from (a panel without them says
    why, :attr:`CurveGroup.note`). One legend below the panels names the matchers (and
    marks those with random weights); a missing value breaks the line (NaN) instead of
    dropping to zero; panels of one or two settings print their values.

    Args:
        groups: the panels (:func:`objm.reports.table.curve_groups`).
        path: the PNG to write.
        ylabel: the y-axis label.

    Returns:
        ``path``.
    """
    return save_png(deterioration_figure(groups, ylabel), path)
