"""``matches.png``: the goal image beside the current image, each object's box numbered, a line per match.

Matched objects share a colour on both sides and their line carries the score; unmatched
objects are boxed in grey (dashed), skipped ones (under ``min_area``) in red (dotted).
Drawn on a :class:`matplotlib.figure.Figure` with an Agg canvas (no pyplot, no window) and
written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from objm.deploy.result import MatchResult

__all__ = ["draw_matches"]

_UNMATCHED, _SKIPPED = "#8c8c8c", "#d73027"


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def draw_matches(path: str | os.PathLike, result: MatchResult, goal_rgb: np.ndarray, current_rgb: np.ndarray,
                 goal_masks: Sequence[np.ndarray], current_masks: Sequence[np.ndarray],
                 goal_names: Sequence[str] | None = None, current_names: Sequence[str] | None = None,
                 title: str | None = None) -> Path:
    """Write the picture of one match (see the module docstring).

    Args:
        path: the PNG to write.
        result: the match.
        goal_rgb, current_rgb: the two images.
        goal_masks, current_masks: their object masks, as matched.
        goal_names, current_names: object names drawn beside the indices (mask file names).
        title: the figure's title (default: the number of pairs).

    Returns:
        ``path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    from objm.io.atomic import atomic_open

    gh, gw = goal_rgb.shape[:2]
    ch, cw = current_rgb.shape[:2]
    gap = max(8, (gw + cw) // 40)
    height = max(gh, ch)
    canvas = np.full((height, gw + gap + cw, 3), 255, np.uint8)
    canvas[:gh, :gw] = goal_rgb
    canvas[:ch, gw + gap:] = current_rgb
    width_in = min(20.0, max(6.0, canvas.shape[1] / 80))
    fig = Figure(figsize=(width_in, width_in * height / canvas.shape[1] + 0.6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(canvas, interpolation="nearest")
    ax.axis("off")
    colours = colormaps["tab10"]
    colour_of_goal = {p.goal: colours(k % 10) for k, p in enumerate(result.pairs)}
    colour_of_current = {p.current: colour_of_goal[p.goal] for p in result.pairs}
    skipped = {("goal", i) for i in result.skipped_goal} | {("current", j) for j in result.skipped_current}

    def boxes(side: str, masks: Sequence[np.ndarray], names: Sequence[str] | None, dx: int,
              colour_of: dict[int, object]) -> dict[int, tuple[float, float]]:
        centres = {}
        for i, mask in enumerate(masks):
            x0, y0, x1, y1 = _box(mask)
            if (side, i) in skipped:
                colour, style = _SKIPPED, ":"
            elif i in colour_of:
                colour, style = colour_of[i], "-"
            else:
                colour, style = _UNMATCHED, "--"
            ax.add_patch(Rectangle((x0 + dx - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, edgecolor=colour,
                                   linestyle=style, linewidth=1.5))
            text = f"{i}" + (f" {names[i]}" if names is not None and names[i] != str(i) else "")
            ax.text(x0 + dx, y0 - 2, text, color="white", fontsize=7, va="bottom",
                    bbox={"facecolor": colour, "edgecolor": "none", "pad": 1, "alpha": 0.85})
            centres[i] = ((x0 + x1) / 2 + dx, (y0 + y1) / 2)
        return centres

    g_centre = boxes("goal", goal_masks, goal_names, 0, colour_of_goal)
    c_centre = boxes("current", current_masks, current_names, gw + gap, colour_of_current)
    for k, p in enumerate(result.pairs):
        (xa, ya), (xb, yb) = g_centre[p.goal], c_centre[p.current]
        ax.plot([xa, xb], [ya, yb], color=colour_of_goal[p.goal], linewidth=1.5)
        t = 0.2 + 0.6 * (k + 0.5) / len(result.pairs)  # scores spread along their lines, not stacked mid-way
        ax.text(xa + t * (xb - xa), ya + t * (yb - ya), f"{p.score:.2f}", fontsize=7, ha="center", va="center",
                bbox={"facecolor": "white", "edgecolor": colour_of_goal[p.goal], "pad": 1, "alpha": 0.9})
    ax.text(gw / 2, -4, "goal", ha="center", va="bottom", fontsize=9)
    ax.text(gw + gap + cw / 2, -4, "current", ha="center", va="bottom", fontsize=9)
    ax.set_xlim(-0.5, canvas.shape[1] - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    n_unmatched = len(result.unmatched_goal) + len(result.unmatched_current)
    fig.suptitle(title or f"{len(result.pairs)} pair(s), {n_unmatched} unmatched object(s)", fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb", fsync=False) as fh:
        fig.savefig(fh, format="png", dpi=100, bbox_inches="tight")
    return path
