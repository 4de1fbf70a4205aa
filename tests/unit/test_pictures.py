"""The pictures' own words and marks, by value: heat-map decimals and boxes, the random-weights
label, the deterioration panels' legends, goal marks projected by hand, rollout captions."""

from __future__ import annotations

import numpy as np
import pytest

from objm.reports.plot_marks import (BOX_KINDS, RANDOM_WEIGHTS_LABEL, SimilarityBox, similarity_boxes,
                                     similarity_cell_texts, similarity_decimals, similarity_scale)


def _problem(match_by: str = "label"):
    from objm.types import Crop, MatchingProblem

    def crop(colour, label, instance):
        img = np.zeros((20, 30, 3), np.uint8)
        img[:] = colour
        return Crop(image=img, mask=np.ones((20, 30), bool), label=label, instance=instance, key=instance)

    source = [crop((200, 200, 0), "yellow", "y1"), crop((0, 0, 200), "blue", "b1"), crop((120, 0, 120), "purple", "p1"),
              crop((0, 0, 150), "blue", "b2")]
    target = [crop((0, 0, 210), "blue", "b1"), crop((210, 210, 0), "yellow", "y1"), crop((0, 200, 200), "cyan", "c1")]
    return MatchingProblem(id="t:1", source=source, target=target, labels=["blue", "yellow", "purple", "cyan"],
                           match_by=match_by)


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.texts] + [t.get_text() for ax in fig.axes for t in ax.texts]


# --- heat-map numbers ---------------------------------------------------------------------------


@pytest.mark.parametrize("values, decimals", [
    ([0.1, 0.9, 0.2, 0.35], 2),               # the usual cosine range: two decimals
    ([0.001, 0.0035, 0.008, 0.0042], 4),      # CLIP-SemFeat's S: 0.001–0.008 printed "0.00"/"0.01" before
    ([0.5, 0.5, 0.5], 2),                     # nothing to tell apart
    ([0.2001, 0.2009, 0.2005], 5),            # a narrow range far from zero
    ([0.0, 0.5, 0.501], 3),                   # 0.5 and 0.501 differ: one more decimal than the range asks
    ([12.0, 40.0, np.nan, np.inf], 2),        # non-finite values are ignored
    ([], 2),
])
def test_decimals_follow_the_value_range(values, decimals):
    assert similarity_decimals(values) == decimals


def test_values_are_told_apart_within_each_row():
    rows = [[0.70, 0.7103, 0.9], [0.7101, 0.8, 0.95]]  # 0.7103 and 0.7101 are in different rows: not compared
    assert similarity_decimals(rows) == 2
    assert similarity_decimals([[0.70, 0.7103, 0.7101], [0.8, 0.9, 0.95]]) == 4  # now in one row


def test_distinct_values_print_differently():
    values = np.array([0.0011, 0.0012, 0.0050, 0.0079])
    texts, exponent = similarity_cell_texts(values.reshape(2, 2))
    assert exponent == -3 and texts == [["1.1", "1.2"], ["5.0", "7.9"]]
    assert len({t for row in texts for t in row}) == 4


def test_small_values_print_scaled_and_large_ones_as_they_are():
    assert similarity_scale([0.001, 0.008]) == (-3, 1)
    texts, exponent = similarity_cell_texts([[0.001, 0.0035], [0.008, 0.0042]])
    assert (texts, exponent) == ([["1.0", "3.5"], ["8.0", "4.2"]], -3)
    assert similarity_cell_texts([[0.1, 0.9], [np.nan, -0.25]]) == ([["0.10", "0.90"], ["nan", "-0.25"]], 0)


# --- heat-map boxes -----------------------------------------------------------------------------


def test_boxes_outline_the_chosen_and_the_true_matches():
    problem = _problem()  # cross-instance: both blue sources are true matches of the blue target
    boxes = similarity_boxes(problem, [2, 0, 1], [False, True, None])
    assert boxes == [SimilarityBox(0, 2, "wrong"), SimilarityBox(1, 0, "correct"), SimilarityBox(2, 1, "uncounted"),
                     SimilarityBox(0, 1, "truth"), SimilarityBox(0, 3, "truth"), SimilarityBox(1, 0, "truth")]
    same = similarity_boxes(_problem("instance"), [-1, 0, -1], [False, True, None])
    assert same == [SimilarityBox(1, 0, "correct"), SimilarityBox(0, 1, "truth"), SimilarityBox(1, 0, "truth")]


def test_the_scale_is_written_in_superscripts():
    from objm.reports.plot_marks import scale_label

    assert [scale_label(e) for e in (-3, -12, 0, 4)] == [" (×10⁻³)", " (×10⁻¹²)", "", " (×10⁴)"]


def test_heat_map_prints_scaled_values_and_names_its_boxes():
    from matplotlib.patches import Rectangle

    from objm.reports.plots import similarity_figure

    sim = np.array([[0.0011, 0.0072, 0.0030, 0.0051], [0.0064, 0.0012, 0.0044, 0.0023],
                    [0.0033, 0.0041, 0.0079, 0.0019]])
    fig = similarity_figure(sim, _problem(), [1, 0, 2], [True, True, None])
    (ax, colourbar) = fig.axes
    cells = [t.get_text() for t in ax.texts]
    assert cells == ["1.1", "7.2", "3.0", "5.1", "6.4", "1.2", "4.4", "2.3", "3.3", "4.1", "7.9", "1.9"]
    assert colourbar.get_ylabel() == "similarity (×10⁻³)"  # Unicode superscripts, no mathtext
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == [BOX_KINDS["correct"], BOX_KINDS["uncounted"], BOX_KINDS["truth"]]
    boxes = [p for p in ax.patches if isinstance(p, Rectangle)]
    truth = [p for p in boxes if p.get_edgecolor()[:3] == (1.0, 1.0, 1.0)]
    assert len(boxes) == 6 and len(truth) == 3  # chosen: 3; true: blue t0 → s1, s3; yellow t1 → s0
    corners = sorted((round(p.get_x(), 6), round(p.get_y(), 6), round(p.get_width(), 6)) for p in truth)
    assert corners == [(-0.35, 0.65, 0.7), (0.65, -0.35, 0.7), (2.65, -0.35, 0.7)]  # inside their cells
    assert RANDOM_WEIGHTS_LABEL not in _texts(fig)


# --- the random-weights label -------------------------------------------------------------------


def test_every_plot_of_a_random_weights_run_says_so():
    from objm.reports.plots import (CurveGroup, confusion_figure, deterioration_figure, match_figure,
                                    similarity_figure)

    problem, sim = _problem(), np.eye(3, 4)
    figures = {
        "match": lambda rw: match_figure(problem, [1, 0, -1], [True, True, None], random_weights=rw),
        "similarity": lambda rw: similarity_figure(sim, problem, [1, 0, -1], [True, True, None], random_weights=rw),
        "confusion": lambda rw: confusion_figure([[2, 1], [0, 3]], ["a", "b"], random_weights=rw),
        "deterioration": lambda rw: deterioration_figure([CurveGroup("sim", ["easy"], ours={"m": [50.0]},
                                                                     random_weights=["m"] if rw else [])]),
    }
    for name, build in figures.items():
        assert RANDOM_WEIGHTS_LABEL in _texts(build(True)), name
        assert RANDOM_WEIGHTS_LABEL not in _texts(build(False)), name


def test_deterioration_legend_names_random_rows_and_titles_name_the_paper_source():
    from objm.reports.plots import CurveGroup, deterioration_figure

    groups = [CurveGroup("apc", ["easy", "hard"], ours={"colour_hist": [90.0, 50.0], "alexnet_s": [40.0, 30.0]},
                         paper={"colour_hist": [89.4, 48.0]}, paper_source="Table I, APC Easy/Hard",
                         random_weights=["alexnet_s"]),
              CurveGroup("sim same_instance", ["easy"], ours={"colour_hist": [80.0]},
                         note="no paper line: Table III is the real robot, not these simulated difficulties")]
    fig = deterioration_figure(groups)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["colour_hist", "alexnet_s [random weights]", "objm (these runs)",
                      "the paper (source under each title)"]
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles[0] == "apc\ndashed: the paper's Table I, APC Easy/Hard"
    assert titles[1].startswith("sim same_instance\nno paper line: Table III is the real robot")
    assert len(fig.axes) == 2 and [t.get_text() for t in fig.axes[1].texts] == ["80.0"]  # a lone point's value
    assert [t.get_text() for t in fig.axes[1].get_xticklabels()] == ["easy"]


# --- the overview's goal marks ------------------------------------------------------------------


def test_goal_marks_are_projected_with_the_episode_camera():
    from objm_robots.pictures import GoalMark, goal_marks
    from objm_robots.world.camera import Camera

    # Straight down from 1 m, 90° field of view on 100×100 pixels: focal 50 px, principal point
    # (50, 49) (TinyRenderer's sampling); image right = world +x, image up = world +y.
    camera = Camera(width=100, height=100, fov_y=90.0, eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0),
                    up=(0.0, 1.0, 0.0), near=0.1, far=2.0)
    goals = [[0.1, 0.2, 0.0], [0.0, 0.0, 0.5]]   # on the table; half-way up (depth 0.5: twice the offset)
    finals = [[0.1, 0.25, 0.0], [0.1, 0.0, 0.5]]
    marks = goal_marks(camera, goals, finals, ["mug", "bowl"], [5.0, 10.0], [False, True])
    assert marks[0] == GoalMark("mug", (pytest.approx(55.0), pytest.approx(39.0)),
                                (pytest.approx(55.0), pytest.approx(36.5)), 5.0, False)
    assert marks[1].goal_uv == (pytest.approx(50.0), pytest.approx(49.0))
    assert marks[1].final_uv == (pytest.approx(60.0), pytest.approx(49.0))  # 0.1 m at 0.5 m depth: 10 px
    behind = goal_marks(camera, [[0, 0, 2.0]], [[0, 0, 0]], ["x"], [1.0], [True])
    assert behind == []  # above the camera: not in the image


def test_the_bin_is_projected_corner_by_corner_and_drawn_on_the_initial_and_final_panels(tmp_path):
    import matplotlib.patches

    from objm_robots.pictures import bin_outline, save_overview
    from objm_robots.world.camera import Camera

    camera = Camera(width=100, height=100, fov_y=90.0, eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0),
                    up=(0.0, 1.0, 0.0), near=0.1, far=2.0)  # focal 50 px, principal point (50, 49)
    outline = bin_outline(camera, (-0.2, 0.3), (0.2, 0.1), 0.0)
    # x from -0.3 to -0.1 m → u = 50 + 50·x: 35 .. 45; y from 0.25 to 0.35 m → v = 49 − 50·y: 36.5 .. 31.5
    assert outline == [(pytest.approx(35.0), pytest.approx(36.5)), (pytest.approx(45.0), pytest.approx(36.5)),
                       (pytest.approx(45.0), pytest.approx(31.5)), (pytest.approx(35.0), pytest.approx(31.5))]
    assert bin_outline(camera, (0.0, 0.0), (0.2, 0.2), 1.5) == []  # above the camera: not drawn

    drawn: list = []
    original = matplotlib.patches.Polygon.__init__

    def spy(self, xy, *args, **kwargs):
        drawn.append([tuple(p) for p in xy])
        original(self, xy, *args, **kwargs)

    img = np.zeros((100, 100, 3), np.uint8)
    matplotlib.patches.Polygon.__init__ = spy
    try:
        path = save_overview(tmp_path / "o.png", img, img, img, "t", bin_uv=outline)
        save_overview(tmp_path / "p.png", img, img, img, "t")
    finally:
        matplotlib.patches.Polygon.__init__ = original
    assert path.is_file() and len(drawn) == 2  # initial and final, not the goal; none without a bin
    np.testing.assert_allclose(np.array(drawn[0])[:4], [[35, 36.5], [45, 36.5], [45, 31.5], [35, 31.5]], atol=1e-6)


# --- the rollout's captions ---------------------------------------------------------------------


def test_rollout_captions_name_the_step_stage_and_moved_object():
    from objm_robots.pictures import rollout_captions

    events = [{"object": 1, "goal": 0, "steps": [100, 300]}, {"object": 0, "goal": None, "steps": [300, 500]}]
    captions = rollout_captions([96, 192, 288, 384, 576], ["settle", "approach", "lift", "carry", "home"], events,
                                ["banana", None], ["mug", "bowl"])
    assert captions == [["step 96 · settle"],
                        ["step 192 · approach", "moving: segment 1 -> goal of mug"],
                        ["step 288 · lift", "moving: segment 1 -> goal of mug"],
                        ["step 384 · carry", "moving: banana -> a buffer spot"],
                        ["step 576 · home"]]


def test_overlay_draws_the_caption_on_a_band_and_the_random_tag_in_the_corner():
    from objm_robots.pictures import overlay_caption

    frame = np.full((480, 640, 3), 200, np.uint8)
    plain = overlay_caption(frame, [])
    assert plain.shape == frame.shape and (plain == frame).all()
    out = overlay_caption(frame, ["step 96 · lift", "moving: mug -> goal of mug"])
    assert out.shape == (480, 640, 3) and out.dtype == np.uint8 and (frame == 200).all()  # a copy
    changed = np.argwhere((out != frame).any(axis=2))
    band = changed[:, 0].max() + 1
    assert 15 <= band <= 32  # one line fits 640 px: a thin band along the top
    assert (out[band:] == frame[band:]).all()
    assert (out[band - 1, 0] == 70).all()  # the band: the frame at 35 % brightness
    text = np.argwhere((out[:band] > 150).all(axis=2))  # white text on it
    assert len(text) > 300 and text[:, 1].max() > 250  # both lines on one, across 40 % of the frame
    tagged = overlay_caption(frame, [], random_weights=True)
    red = (tagged[:, :, 0] > 190) & (tagged[:, :, 1] < 70) & (tagged[:, :, 2] < 70)
    rows, cols = np.nonzero(red)
    assert red.sum() > 500 and rows.max() < 40 and cols.min() > 640 - 200  # top-right corner


@pytest.mark.parametrize("flat, message", [({"video_view": "side"}, "robot.video_view='side' is not valid"),
                                            ({"video_fov": 0}, "robot.video_fov=0 must be a positive number"),
                                            ({"video_fov": 180}, "robot.video_fov=180 must be under 180 degrees")])
def test_bad_video_settings_are_one_line_errors(flat, message):
    from objm.errors import ConfigError
    from objm_robots.panda.settings import PandaSettings

    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        PandaSettings.from_flat(**flat)
    camera = PandaSettings.from_flat(video_view="oblique").camera
    assert (camera.video_view, camera.video_size, camera.video_every, camera.video_fov) == ("oblique", (640, 480), 96,
                                                                                            28.0)

