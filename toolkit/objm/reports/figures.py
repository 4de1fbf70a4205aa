"""What every objm picture shares: matplotlib figures on an Agg canvas (no pyplot), atomic PNG
writes, the outcome colours, and the red "random weights" label.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
pyplot: no global backend is chosen or changed, nothing opens a window, and parallel jobs
share no state. matplotlib is imported only inside these functions.

A PNG is written from one rendering of the figure (:func:`save_png`): matplotlib draws it
once, plain short texts (:func:`plain_text`: a heat map's numbers, a crop's label) are drawn
on those pixels by Pillow from matplotlib's own font file, and the picture is cut to what it
shows. matplotlib 3.11 lays out and renders each text in about a millisecond (its text
shaping), so a heat map's 64 numbers were a third of its picture; ``savefig`` with
``bbox_inches="tight"`` draws a figure three times.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from objm.reports.plot_marks import RANDOM_WEIGHTS_LABEL

__all__ = ["CORRECT", "WRONG", "UNCOUNTED", "new_figure", "save_png", "plain_text", "mark_random_weights"]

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
    """Write ``fig`` as a PNG atomically (a reader never sees half a file), cropped to what it shows.

    The figure is rendered once; its :func:`plain_text` texts are drawn on the pixels by
    Pillow; the picture is cut to the box of what it shows, padded 0.1 inch (as
    ``savefig(bbox_inches="tight", pad_inches=0.1)``), and the random-weights label
    (:func:`mark_random_weights`) is pasted just above it, flush with its right edge. A
    figure whose content reaches its canvas's edges (a legend past the figure, say), which
    one rendering of the canvas cannot show whole, is written by matplotlib's
    ``savefig(bbox_inches="tight")`` instead, every text drawn by matplotlib.
    """
    from objm.io.atomic import atomic_open

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(_DPI)
    image = _render_cropped(fig)
    with atomic_open(path, "wb", fsync=False) as fh:
        if image is None:
            _savefig_cropped(fig, fh)
        else:
            image.save(fh, format="png", dpi=(_DPI, _DPI), compress_level=_PNG_COMPRESSION)
    return path


def plain_text(ax: Any, x: float, y: float, text: str, *, fontsize: float, color: Any, ha: str = "center",
               va: str = "center", in_layout: bool = False) -> Any:
    """A short one-line text at ``(x, y)`` (data coordinates) that :func:`save_png` draws with Pillow.

    For texts by the dozen (a heat map's cell numbers, the crops' labels of a match picture):
    Pillow draws one in a few dozen microseconds from matplotlib's own font file at the same
    size, aligned by matplotlib's rule (``ha``: the ink's left, centre or right at ``x``;
    ``va``: the line's box — the ascent and descent of the text and of "lp" — its top,
    centre, bottom or baseline at ``y``), where matplotlib takes about a millisecond. It is an
    ordinary :class:`matplotlib.text.Text` of the figure all the same (a figure saved in
    another way, or read back, has it). A layout engine does not see it: put it inside an
    axes, or in a figure without one.

    Returns:
        The :class:`matplotlib.text.Text`.
    """
    if ha not in _HA or va not in _VA:
        raise ValueError(f"plain_text aligns ha in {sorted(_HA)} and va in {sorted(_VA)}, not ha={ha!r}, va={va!r}")
    artist = ax.text(x, y, text, ha=ha, va=va, fontsize=fontsize, color=color, in_layout=in_layout)
    artist.set_gid(_PLAIN_GID)
    return artist


_HA, _VA = ("left", "center", "right"), ("top", "center", "bottom", "baseline")
_PLAIN_GID = "objm-plain-text"
_PAD_INCHES = 0.1  # around the content, as savefig's pad_inches
_MARK_GAP_POINTS = 3.0  # between the content's top and the random-weights label
# zlib level of the PNGs: 1 writes a picture in a fraction of the default's (6) time, for a
# slightly larger file (flat-coloured plots compress well at any level).
_PNG_COMPRESSION = 1


def _render_cropped(fig: Any) -> Any:
    """``fig``'s picture as a PIL image from one rendering (see :func:`save_png`); None when its
    content reaches the canvas's edges (the figure is as it was then)."""
    from PIL import Image, ImageChops, ImageDraw

    marks, texts = _marks(fig), _plain_texts(fig)
    for t in (*marks, *texts):
        t.set_visible(False)
    try:
        rendering = _rendering(fig)  # solves the layout (a layout engine's, if any) and renders, once
        width, height = rendering.size
        opaque = fig.patch.get_visible() and fig.get_facecolor()[3] >= 1  # then so is every pixel
        paper = _rgb255(fig.get_facecolor()) if opaque else (255, 255, 255)
        if opaque:
            image = rendering.convert("RGB")
        else:  # a transparent figure's picture on white
            image = Image.alpha_composite(Image.new("RGBA", (width, height), (255, 255, 255, 255)),
                                          rendering).convert("RGB")
        if texts:
            draw = ImageDraw.Draw(image)
            for t in texts:
                _draw_plain_text(draw, t, height, fig.dpi)
        content = ImageChops.difference(image, Image.new("RGB", (width, height), paper)).getbbox()
        if content is None:
            return image
        left, top, right, bottom = content  # right and bottom exclusive
        if left == 0 or top == 0 or right == width or bottom == height:
            return None  # the content may go on past the canvas: savefig measures it
        pad = int(round(_PAD_INCHES * fig.dpi))
        gap = int(round(_MARK_GAP_POINTS * fig.dpi / 72.0))
        # Each label's place: its bottom ``gap`` above the content, its right edge flush with the content's.
        labels = [(label, right - label.width, top - gap - label.height)
                  for label in (_mark_image(t.get_text(), fig.dpi) for t in marks)]
        x0 = min([left, *(x for _, x, _ in labels)]) - pad
        y0 = min([top, *(y for _, _, y in labels)]) - pad
        out = Image.new("RGB", (right + pad - x0, bottom + pad - y0), paper)
        out.paste(image.crop((left, top, right, bottom)), (left - x0, top - y0))
        for label, x, y in labels:
            out.paste(label, (x - x0, y - y0), label)  # its alpha as the mask: blended over the paper
        return out
    finally:
        for t in (*marks, *texts):
            t.set_visible(True)


def _rendering(fig: Any) -> Any:
    """Draw ``fig`` on its Agg canvas; its pixels as an RGBA PIL image (a view of the canvas's buffer)."""
    from PIL import Image

    fig.canvas.draw()
    return Image.frombuffer("RGBA", fig.canvas.get_width_height(physical=True), fig.canvas.buffer_rgba(),
                            "raw", "RGBA", 0, 1)


def _rgb255(colour: Any) -> tuple[int, int, int]:
    from matplotlib.colors import to_rgba

    r, g, b, _ = to_rgba(colour)
    return round(r * 255), round(g * 255), round(b * 255)


def _plain_texts(fig: Any) -> list[Any]:
    """The figure's visible texts of :func:`plain_text`, still plain (one line, no maths, no rotation,
    no box, no effects, opaque)."""
    return [t for ax in fig.axes for t in ax.texts
            if t.get_gid() == _PLAIN_GID and t.get_visible() and t.get_rotation() == 0
            and t.get_ha() in _HA and t.get_va() in _VA and "\n" not in t.get_text()
            and not (t.get_parse_math() and "$" in t.get_text()) and t.get_bbox_patch() is None
            and not t.get_path_effects() and t.get_alpha() in (None, 1)]


def _draw_plain_text(draw: Any, text: Any, height: int, dpi: float) -> None:
    """Draw a :func:`plain_text` with Pillow where matplotlib's Agg canvas puts its ink: the ink's
    box aligned horizontally, the line's box (ascent and descent at least the font's) vertically."""
    font, min_ascent, min_descent = _pillow_font(text.get_fontproperties(), dpi)
    s = text.get_text()
    x, y = text.get_transform().transform(text.get_unitless_position())
    y = height - y  # rows count down
    left, top, right, bottom = font.getbbox(s, anchor="ls")  # the ink, from the baseline's left end
    ascent, descent = max(-top, min_ascent), max(bottom, min_descent)  # matplotlib's line box
    ha, va = text.get_ha(), text.get_va()
    start = x - left if ha == "left" else x - right if ha == "right" else x - (left + right) / 2
    baseline = (y + ascent if va == "top" else y - descent if va == "bottom"
                else y + (ascent - descent) / 2 if va == "center" else y)
    draw.text((start, baseline), s, fill=_rgb255(text.get_color()), font=font, anchor="ls")


_FONTS: dict[tuple[str, float], Any] = {}


def _pillow_font(prop: Any, dpi: float) -> tuple[Any, float, float]:
    """Pillow's font for a matplotlib font property at ``dpi`` (matplotlib's font file, its size in
    pixels), and the least ascent and descent of a line in pixels, as matplotlib's
    ``Text._get_layout`` takes them: the font's OS/2 (else hhea) ascender and descender, else
    the ink of "lp"."""
    from matplotlib import font_manager
    from PIL import ImageFont

    path, size = font_manager.findfont(prop), prop.get_size_in_points() * dpi / 72.0
    if (path, size) not in _FONTS:
        font = ImageFont.truetype(path, size=size)
        metrics = font_manager.get_font(path)
        scale = size / metrics.get_sfnt_table("head")["unitsPerEm"]
        for table_name, ascender, descender in (("OS/2", "sTypoAscender", "sTypoDescender"),
                                                ("hhea", "ascent", "descent")):
            table = metrics.get_sfnt_table(table_name)
            if table is not None:
                least = (table[ascender] * scale, -table[descender] * scale)
                break
        else:
            _, top, _, bottom = font.getbbox("lp", anchor="ls")
            least = (-top, bottom)
        _FONTS[path, size] = (font, *least)
    return _FONTS[path, size]


_MARKS: dict[tuple[str, float], Any] = {}


def _mark_image(text: str, dpi: float) -> Any:
    """The random-weights label ``text`` drawn alone, an RGBA PIL image cut to its box (cached:
    every picture of a run carries the same label)."""
    key = (text, float(dpi))
    if key not in _MARKS:
        label = new_figure(8.0, 1.0)
        label.set_dpi(dpi)
        label.patch.set_alpha(0.0)
        label.text(0.5, 0.5, text, ha="center", va="center", **_MARK_STYLE)
        image = _rendering(label)
        _MARKS[key] = image.crop(image.getchannel("A").getbbox()).copy()
    return _MARKS[key]


def _savefig_cropped(fig: Any, fh: Any) -> None:
    """Write ``fig`` with matplotlib's ``savefig(bbox_inches=...)``: for content past the figure's edges."""
    crop: Any = "tight"
    if _marks(fig):
        # The label sits just above the content, so the content is measured first (the layout
        # is solved already and kept), the crop measured with the label placed.
        if fig.get_layout_engine() is not None:
            fig.set_layout_engine("none")  # keep the solved layout
        renderer = fig.canvas.get_renderer()
        crop = _place_mark(fig, renderer).padded(_PAD_INCHES)  # inches
    fig.savefig(fh, format="png", dpi=_DPI, bbox_inches=crop, pad_inches=_PAD_INCHES)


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
    text = fig.text(0.995, 1.0, RANDOM_WEIGHTS_LABEL, transform=above, ha="right", va="bottom", zorder=10,
                    **_MARK_STYLE)
    text.set_gid(_MARK_GID)
    return text


_MARK_GID = "objm-random-weights"
_MARK_STYLE = {"fontsize": 9, "fontweight": "bold", "color": "white",
               "bbox": {"boxstyle": "round,pad=0.3", "facecolor": WRONG, "edgecolor": "none"}}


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
