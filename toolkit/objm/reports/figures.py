"""What every objm picture shares: matplotlib figures on an Agg canvas (no pyplot), atomic PNG
writes, the outcome colours, and the red "random weights" label.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
pyplot: no global backend is chosen or changed, nothing opens a window, and parallel jobs
share no state. matplotlib is imported only inside these functions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from objm.reports.plot_marks import RANDOM_WEIGHTS_LABEL

__all__ = ["CORRECT", "WRONG", "UNCOUNTED", "new_figure", "save_png", "mark_random_weights"]

#: Outcome colours: a correct match, a wrong one, one not counted (no valid partner).
CORRECT, WRONG, UNCOUNTED = "#1a9850", "#d73027", "#8c8c8c"
_DPI = 100


def new_figure(width: float, height: float, layout: str | None = None) -> Any:
    """A :class:`matplotlib.figure.Figure` of ``width`` × ``height`` inches on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=_DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` as a PNG atomically (a reader never sees half a file), cropped to what it shows."""
    from objm.io.atomic import atomic_open

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    crop: Any = "tight"
    if _marks(fig):
        # The label sits just above the content, so the content is measured first: the layout
        # (constrained layouts too) is solved once and kept, the crop measured on it with the
        # label placed — what ``bbox_inches="tight"`` gives, without solving the layout twice more.
        fig.set_dpi(_DPI)
        fig.draw_without_rendering()
        if fig.get_layout_engine() is not None:
            fig.set_layout_engine("none")  # keep the solved layout
        renderer = fig.canvas.get_renderer()
        crop = _place_mark(fig, renderer).padded(0.1)  # inches
    with atomic_open(path, "wb", fsync=False) as fh:
        fig.savefig(fh, format="png", dpi=_DPI, bbox_inches=crop, pad_inches=0.1)
    return path


def mark_random_weights(fig: Any) -> Any:
    """Label a figure "random weights" in red, above its top-right corner (outside every panel).

    Every picture of a run whose matcher used random weights (``allow_random_weights=true``,
    ``results.json``'s ``weights: random``) carries it, so none passes for a pretrained result.
    :func:`save_png` moves it just above what the figure shows, flush with its right edge.

    Returns:
        The label's :class:`matplotlib.text.Text` (its text: :data:`~objm.reports.plot_marks.RANDOM_WEIGHTS_LABEL`).
    """
    from matplotlib.transforms import offset_copy

    above = offset_copy(fig.transFigure, fig=fig, y=6, units="points")  # clear of a title at the very top
    text = fig.text(0.995, 1.0, RANDOM_WEIGHTS_LABEL, transform=above, ha="right", va="bottom", fontsize=9,
                    fontweight="bold", color="white", zorder=10,
                    bbox={"boxstyle": "round,pad=0.3", "facecolor": WRONG, "edgecolor": "none"})
    text.set_gid(_MARK_GID)
    return text


_MARK_GID = "objm-random-weights"


def _marks(fig: Any) -> list[Any]:
    """The figure's random-weights labels (:func:`mark_random_weights`)."""
    return [t for t in fig.texts if t.get_gid() == _MARK_GID]


def _place_mark(fig: Any, renderer: Any) -> Any:
    """Put the random-weights label just above the figure's content (a figure's own top edge may be
    far above it: the cropped PNG would keep the empty band between); ``fig`` is laid out already.

    Returns:
        The box (inches) of the content and the labels together: what ``get_tightbbox`` gives
        with the labels placed, without measuring the content again.
    """
    from matplotlib.transforms import Bbox, offset_copy

    marks = _marks(fig)
    for t in marks:
        t.set_visible(False)
    box = fig.get_tightbbox(renderer)  # inches
    width, height = fig.get_size_inches()
    for t in marks:
        t.set_visible(True)
        # In figure fractions: the cropped save shifts those with the rest (inches would not move).
        t.set_transform(offset_copy(fig.transFigure, fig=fig, y=6, units="points"))
        t.set_position((box.x1 / width, box.y1 / height))
    inches = fig.dpi_scale_trans.inverted()
    return Bbox.union([box, *(t.get_tightbbox(renderer).transformed(inches) for t in marks)])
