"""The precision–recall curve ``objm calibrate`` draws beside its calibration file (matplotlib, Agg canvas).

One line per problem set (the fit problems, the held-out ones), one point per candidate
threshold; the chosen threshold is a star on each line and the assigner without a threshold
(the default) a black circle on the held-out one, so the picture shows what calibrating bought.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

__all__ = ["plot_precision_recall"]

_DPI = 110


def _xy(points: Sequence[Any]) -> tuple[list[float], list[float]]:
    kept = [p for p in points if p.precision is not None and p.recall is not None]
    return [100 * p.recall for p in kept], [100 * p.precision for p in kept]


def plot_precision_recall(path: Path, fit: Sequence[Any], held_out: Sequence[Any], chosen: Any, plain: Any, *,
                          title: str, random_weights: bool = False) -> Path:
    """Write the curve as a PNG, atomically.

    Args:
        path: the PNG.
        fit: the fit set's :class:`~objm.method.threshold_fit.CurvePoint` s, by threshold.
        held_out: the held-out set's points at the same thresholds.
        chosen: the fit's chosen point (its threshold is marked on both lines).
        plain: the held-out :class:`~objm.method.metrics.OpenWorldCounts` without a threshold.
        title: the figure's title.
        random_weights: mark the picture "random weights".

    Returns:
        ``path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from objm.io.atomic import atomic_open
    from objm.method.metrics import open_world_metrics

    fig = Figure(figsize=(5.2, 4.4), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for points, colour, name in ((fit, "#1f77b4", "fit"), (held_out, "#ff7f0e", "held out")):
        x, y = _xy(points)
        ax.plot(x, y, "-", color=colour, lw=1.4, marker=".", ms=3, label=f"{name} (one point per threshold)")
        at = [p for p in points if p.threshold == chosen.threshold and p.precision is not None]
        if at:
            f1 = at[0].f1
            ax.plot([100 * at[0].recall], [100 * at[0].precision], "*", color=colour, ms=13, mec="black", mew=0.6,
                    label=f"{name}: chosen threshold, F1 {100 * f1:.1f}")
    m = open_world_metrics(plain)
    if m["precision"] is not None and m["recall"] is not None:
        ax.plot([100 * m["recall"]], [100 * m["precision"]], "o", color="black", ms=7,
                label=f"held out: no threshold, F1 {100 * m['f1']:.1f}")
    ax.set_xlabel("recall of the predicted pairs [%]")
    ax.set_ylabel("precision of the predicted pairs [%]")
    ax.set_xlim(0, 101)
    ax.set_ylim(0, 101)
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    if random_weights:  # never passes for a pretrained result
        fig.text(0.995, 0.995, "random weights", ha="right", va="top", fontsize=9, fontweight="bold", color="white",
                 bbox={"boxstyle": "round,pad=0.3", "facecolor": "#d62728", "edgecolor": "none"})
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb", fsync=False) as fh:
        fig.savefig(fh, format="png", dpi=_DPI)
    return path
