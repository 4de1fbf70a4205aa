"""How a picture is written (objm.reports.figures.save_png), checked against matplotlib's own
``savefig(bbox_inches="tight")``: the same crop, the random-weights label pasted above the
content, cell numbers drawn by Pillow where matplotlib draws them, and content past the
figure's edges kept (the savefig path)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import read_png
from objm.reports.figures import WRONG, mark_random_weights, new_figure, plain_text, save_png

RED = np.array([0xD7, 0x30, 0x27])  # WRONG: the label's box


def _ink(pixels: np.ndarray) -> tuple[int, int, int, int]:
    """Rows and columns (first, last) of the non-white pixels."""
    rows, cols = np.nonzero((pixels < 250).any(axis=-1))
    return rows.min(), rows.max(), cols.min(), cols.max()


def _panel(layout: str | None = "constrained", width: float = 4.0):
    fig = new_figure(width, 3.0, layout=layout)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(np.arange(12.0).reshape(3, 4), cmap="viridis", aspect="auto")
    ax.set_title("a title")
    ax.set_xlabel("source")
    return fig, ax


def _savefig_tight(fig, path) -> np.ndarray:
    fig.savefig(path, format="png", dpi=100, bbox_inches="tight", pad_inches=0.1)
    return read_png(path)


def test_a_picture_is_the_box_savefig_tight_keeps(tmp_path, one_rendering):
    fig, _ = _panel()
    ours = read_png(save_png(fig, tmp_path / "ours.png"))
    theirs = _savefig_tight(fig, tmp_path / "theirs.png")
    # The same box, to a pixel (each rounds the padded box's edges outwards or to nearest).
    assert abs(ours.shape[0] - theirs.shape[0]) <= 2 and abs(ours.shape[1] - theirs.shape[1]) <= 2
    # Padded by 0.1 inch (10 pixels) on every side, as savefig's pad_inches; the same content.
    r0, r1, c0, c1 = _ink(ours)
    assert 8 <= r0 <= 12 and 8 <= c0 <= 12
    assert 8 <= ours.shape[0] - 1 - r1 <= 12 and 8 <= ours.shape[1] - 1 - c1 <= 12
    h, w = min(ours.shape[0], theirs.shape[0]), min(ours.shape[1], theirs.shape[1])
    assert np.abs(ours[:h, :w] - theirs[:h, :w]).mean() < 12  # the same drawing, give or take a pixel's shift


def test_the_random_weights_label_sits_just_above_the_content_flush_right(tmp_path, one_rendering):
    fig, _ = _panel(layout=None, width=5.0)  # a constrained layout may move a pixel when drawn again
    fig.subplots_adjust(bottom=0.22, top=0.85)  # room for the axis label within the figure
    plain = read_png(save_png(fig, tmp_path / "plain.png"))
    mark_random_weights(fig)
    marked = read_png(save_png(fig, tmp_path / "marked.png"))
    # The same picture, the label's band added on top: the content is not drawn again or moved sideways.
    assert marked.shape[1] == plain.shape[1]
    band = marked.shape[0] - plain.shape[0]
    assert 20 <= band <= 40  # a 9-point label and a 3-point gap, at 100 dpi
    assert np.array_equal(marked[band + 10:], plain[10:])  # below the top padding: the content, the same pixels
    red_rows, red_cols = np.nonzero(np.abs(marked - RED).max(axis=-1) <= 30)
    assert len(red_rows) > 500  # a box, not a stray pixel
    content_top, _, _, content_right = _ink(plain)
    assert red_rows.min() >= 9 and red_rows.max() < band + content_top - 2  # padded; clear of the content
    assert abs(red_cols.max() - content_right) <= 1  # flush with the content's right edge
    assert WRONG == "#d73027"


def _frame(fig) -> None:
    """A frame just inside the figure's edges: the same crop for pictures whose texts differ by a pixel."""
    from matplotlib.patches import Rectangle

    fig.add_artist(Rectangle((0.02, 0.02), 0.96, 0.96, transform=fig.transFigure, fill=False, edgecolor="black", lw=2))


@pytest.fixture
def one_rendering(monkeypatch):
    """These pictures must take the one-rendering path (not matplotlib's savefig)."""
    from objm.reports import figures

    def savefig(fig, fh):
        raise AssertionError("written by savefig: the one-rendering path was not taken")

    monkeypatch.setattr(figures, "_savefig_cropped", savefig)


def test_cell_numbers_are_drawn_where_and_as_matplotlib_draws_them(tmp_path, one_rendering):
    def picture(pillow: bool) -> np.ndarray:
        fig = new_figure(3.0, 3.0)
        ax = fig.add_subplot(1, 1, 1)
        ax.set_xlim(-0.5, 1.5)
        ax.set_ylim(-0.5, 1.5)
        ax.axis("off")
        for x, y, text in ((0, 0, "0.2123"), (1, 1, "0.98")):
            if pillow:
                plain_text(ax, x, y, text, fontsize=7, color="black")
            else:
                ax.text(x, y, text, ha="center", va="center", fontsize=7, color="black", in_layout=False)
        _frame(fig)
        return read_png(save_png(fig, tmp_path / f"{pillow}.png"))

    ours, theirs = picture(True), picture(False)
    assert ours.shape == theirs.shape
    inner = (slice(16, -16), slice(16, -16))  # inside the frame
    a, b = ours[inner].mean(axis=-1) < 128, theirs[inner].mean(axis=-1) < 128
    for half in (slice(0, a.shape[1] // 2), slice(a.shape[1] // 2, None)):  # each number
        ra, ca = np.nonzero(a[:, half])
        rb, cb = np.nonzero(b[:, half])
        assert abs(ra.mean() - rb.mean()) <= 1.0 and abs(ca.mean() - cb.mean()) <= 1.0  # the same place
        assert 0.7 <= len(ra) / len(rb) <= 1.4  # the same size and weight
        assert abs((ca.max() - ca.min()) - (cb.max() - cb.min())) <= 2


def test_a_figure_reaching_past_its_edges_is_written_whole(tmp_path):
    fig = new_figure(2.0, 2.0)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], label="a legend entry wider than the figure")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))  # right of the axes, past the figure
    pixels = read_png(save_png(fig, tmp_path / "wide.png"))
    assert pixels.shape[1] > 260  # the 200-pixel figure, widened to the legend
    theirs = _savefig_tight(fig, tmp_path / "theirs.png")
    assert abs(pixels.shape[1] - theirs.shape[1]) <= 2 and abs(pixels.shape[0] - theirs.shape[0]) <= 2


def test_a_marked_figure_reaching_past_its_edges_keeps_its_label(tmp_path):
    fig = new_figure(2.0, 2.0)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], label="a legend entry wider than the figure")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    mark_random_weights(fig)
    pixels = read_png(save_png(fig, tmp_path / "wide.png"))
    red = np.nonzero((np.abs(pixels - RED).max(axis=-1) <= 30))
    assert len(red[0]) > 500 and red[0].max() < pixels.shape[0] // 3  # at the top


def test_plain_texts_align_as_matplotlib_aligns_them(tmp_path, one_rendering):
    cases = [(ha, va) for ha in ("left", "center", "right") for va in ("top", "center", "bottom", "baseline")]

    def picture(pillow: bool) -> np.ndarray:
        fig = new_figure(6.0, 4.0)
        ax = fig.add_axes((0.05, 0.05, 0.9, 0.9))
        ax.set_xlim(-0.5, 2.5)
        ax.set_ylim(-0.5, 3.5)
        ax.axis("off")
        for k, (ha, va) in enumerate(cases):
            x, y = k % 3, k // 3
            ax.plot([x - 0.2, x + 0.2], [y, y], color="red", lw=0.5)  # the same frame in both pictures
            if pillow:
                plain_text(ax, x, y, "Tgp 0.35", fontsize=9, color="blue", ha=ha, va=va)
            else:
                ax.text(x, y, "Tgp 0.35", fontsize=9, color="blue", ha=ha, va=va, in_layout=False)
        _frame(fig)
        return read_png(save_png(fig, tmp_path / f"{pillow}.png"))

    ours, theirs = picture(True), picture(False)
    assert ours.shape == theirs.shape
    blue = np.array([0, 0, 255])
    for picture_, name in ((ours, "pillow"), (theirs, "matplotlib")):
        assert (np.abs(picture_ - blue).max(axis=-1) < 100).sum() > 1000, name
    a = (np.abs(ours - blue).max(axis=-1) < 160)
    b = (np.abs(theirs - blue).max(axis=-1) < 160)
    h, w = a.shape
    for k in range(len(cases)):  # each text's ink box, Pillow's against matplotlib's, within a pixel
        rows = slice(h - int((k // 3 + 1) * h / 4), h - int((k // 3) * h / 4))
        cols = slice(int((k % 3) * w / 3), int((k % 3 + 1) * w / 3))
        ra, ca = np.nonzero(a[rows, cols])
        rb, cb = np.nonzero(b[rows, cols])
        for ours_, theirs_ in ((ra.min(), rb.min()), (ra.max(), rb.max()), (ca.min(), cb.min()), (ca.max(), cb.max())):
            assert abs(int(ours_) - int(theirs_)) <= 1, cases[k]


def test_a_text_that_is_not_plain_any_more_is_drawn_by_matplotlib(tmp_path):
    from objm.reports.figures import _plain_texts

    fig = new_figure(3.0, 2.0)
    ax = fig.add_subplot(1, 1, 1)
    texts = [plain_text(ax, 0.5, 0.5, s, fontsize=8, color="black") for s in ("0.25", "$x^2$", "two\nlines", "0.5")]
    texts[3].set_rotation(30)
    assert _plain_texts(fig) == [texts[0]]


def test_plain_text_takes_only_the_alignments_it_reproduces():
    fig = new_figure(2.0, 2.0)
    ax = fig.add_subplot(1, 1, 1)
    with pytest.raises(ValueError, match="va="):
        plain_text(ax, 0, 0, "x", fontsize=8, color="black", va="center_baseline")
