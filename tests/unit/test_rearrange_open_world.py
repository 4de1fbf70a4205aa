"""Open-world rearrangement without a simulator: counting distractors and missing goal objects on
hand-built episode records, re-deriving them on resume, drawing the scenes' extra and missing
objects, the bin spots, and the scene/task settings."""

from __future__ import annotations

import copy
import inspect
from pathlib import Path

import numpy as np
import pytest

from objm.errors import ConfigError
from objm.io.strict_yaml import load_yaml
from objm_robots.tasks.open_world import (Bin, check_open_counts, draw_open_world, mark_bin_moves, open_count,
                                          plan_clearing)
from objm_robots.tasks.open_world_metrics import open_world_fields, summarise_open_world, verify_open_world
from objm_robots.world import Camera, Table

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------ hand-built episode records
def _record(n_objects, in_place, matching, events, distractors, missing, *, clear=False, tolerance_cm=3.0):
    """A record as episode_record writes it (the parts the open-world counts read)."""
    fields = open_world_fields(distractors, missing, matching, events, n_objects, tolerance_cm=tolerance_cm,
                               clear=clear, bin_={"centre": [-0.29, 0.27], "size": [0.18, 0.12]})
    objects = [{"label": f"obj{j}", "error_cm": 1.0 if j < in_place else 9.0, "success": j < in_place,
                "failure": None if j < in_place else "placed off its goal"} for j in range(n_objects)]
    success = all(o["success"] for o in objects) and all(d["success"] for d in fields["distractors"])
    return {"episode": 0, "n_objects": n_objects, "objects": objects, "objects_in_place": in_place,
            "matching": {"correct": 0, "valid": 0, **matching}, "events": events, **fields, "success": success}


def _distractor(index, displacement_cm, in_bin=None):
    return {"label": f"d{index}", "instance": f"d{index}/a", "index": index, "displacement_cm": displacement_cm,
            "in_bin": in_bin, "visible_fraction": 1.0}


# A: 3 achievable objects (truth 0-2), one missing (3), two distractors (4, 5). Goal 2 is left unmatched
# (its object wrongly reported missing); the missing object's goal takes source 3 (distractor 4), which
# the robot then carries onto it; source 4 (distractor 5) goes to a buffer spot.
A = _record(3, 2, {"assignment": [0, 1, -1, 3], "target_truth": [0, 1, 2, 3], "source_truth": [0, 1, 2, 4, 5]},
            [{"object": 0, "goal": 0, "held": True}, {"object": 3, "goal": 3, "held": True},
             {"object": 4, "goal": None, "held": True}],
            [_distractor(4, 20.5), _distractor(5, 12.0)], [{"label": "m3", "goal_instance": "m3/a", "index": 3}])
# B: clearing; 2 achievable objects matched crosswise right, distractor 2 put in the bin.
B = _record(2, 2, {"assignment": [1, 0], "target_truth": [0, 1], "source_truth": [1, 0, 2]},
            [{"object": 2, "goal": None, "bin": True, "held": True}], [_distractor(2, 40.0, in_bin=True)], [],
            clear=True)
# C: one missing object (truth 2) whose goal the matcher leaves unmatched: reported; a distractor-free scene.
C = _record(2, 2, {"assignment": [0, 1, -1], "target_truth": [0, 1, 2], "source_truth": [0, 1]}, [], [],
            [{"label": "m2", "goal_instance": "m2/a", "index": 2}])


def test_distractor_outcomes_are_derived_from_the_matching_and_the_moves():
    wrongly, aside = A["distractors"]
    assert (wrongly["segments"], wrongly["matched_to"], wrongly["moved_to_goal"]) == ([3], 3, True)
    assert (wrongly["outcome"], wrongly["success"]) == ("moved_to_goal", False)
    assert (aside["segments"], aside["matched_to"], aside["moved_to_goal"]) == ([4], None, False)
    assert (aside["outcome"], aside["success"]) == ("moved_aside", True)  # cleared a goal: not wrong
    (cleared,) = B["distractors"]
    assert (cleared["outcome"], cleared["success"]) == ("cleared", True)
    still = _record(1, 1, {"assignment": [0], "target_truth": [0], "source_truth": [0, 1]}, [],
                    [_distractor(1, 3.0)], [])["distractors"][0]
    assert still["outcome"] == "left_in_place" and still["success"]  # 3.0 cm: within the 3 cm tolerance
    not_cleared = _record(1, 1, {"assignment": [0], "target_truth": [0], "source_truth": [0, 1]}, [],
                          [_distractor(1, 0.0, in_bin=False)], [], clear=True)["distractors"][0]
    assert not_cleared["outcome"] == "left_in_place" and not not_cleared["success"]  # clearing asks for the bin


def test_missing_objects_are_reported_when_their_goal_is_left_unmatched():
    assert A["missing"][0] == {"label": "m3", "goal_instance": "m3/a", "index": 3, "goal_segments": [3],
                               "matched_to": 3, "reported": False}
    assert C["missing"][0]["reported"] and C["missing"][0]["matched_to"] is None
    unseen = _record(1, 1, {"assignment": [0], "target_truth": [0], "source_truth": [0]}, [], [],
                     [{"label": "m1", "goal_instance": "m1/a", "index": 1}])["missing"][0]
    assert unseen["goal_segments"] == [] and not unseen["reported"]  # not segmented: nothing to report


def test_episode_counts_and_success():
    assert A["open_world"] == {"achievable": 3, "distractors": 2, "left_in_place": 0, "moved_to_goal": 1,
                               "moved_aside": 1, "cleared": None, "missing": 1, "missing_reported": 0,
                               "goals_wrongly_reported_missing": 1, "clear_distractors": False,
                               "tolerance_cm": 3.0, "bin": None}
    assert B["open_world"]["cleared"] == 1 and B["open_world"]["bin"] == {"centre": [-0.29, 0.27],
                                                                         "size": [0.18, 0.12]}
    assert not A["success"] and B["success"] and C["success"]


def test_summary_sums_the_rederived_counts():
    m = summarise_open_world([A, B, C])
    assert {k: m[k] for k in ("distractors", "distractors_left_in_place", "distractors_moved_wrongly",
                              "distractors_moved_aside", "distractors_cleared", "missing", "missing_reported",
                              "goals_wrongly_reported_missing")} == \
        {"distractors": 3, "distractors_left_in_place": 0, "distractors_moved_wrongly": 1,
         "distractors_moved_aside": 1, "distractors_cleared": 1, "missing": 2, "missing_reported": 1,
         "goals_wrongly_reported_missing": 1}
    assert m["distractor_success"] == pytest.approx(2 / 3) and m["missing_report_rate"] == 0.5
    # The matching, from truth indices: targets 4+2+3, partnered 3+2+2, pairs 3+2+2, correct 2+2+2,
    # correctly left unmatched 0+0+1 (of 2 unpartnered: A's and C's missing goals).
    assert (m["targets"], m["partnered"], m["pairs_predicted"], m["pairs_correct"], m["left_unmatched"]) == \
        (9, 7, 7, 6, 1)
    assert m["precision"] == pytest.approx(6 / 7) and m["recall"] == pytest.approx(6 / 7)
    assert m["f1"] == pytest.approx(12 / 14) and m["no_match_rate"] == 0.5
    assert m["open_accuracy"] == pytest.approx(7 / 9)
    # Stated counts are never summed: a line that claims more is not believed.
    lying = copy.deepcopy(A)
    lying["open_world"]["left_in_place"] = 2
    assert summarise_open_world([lying, B, C])["distractors_left_in_place"] == 0


def test_balanced_records_have_nothing_open_world():
    plain = _record(2, 2, {"assignment": [0, 1], "target_truth": [0, 1], "source_truth": [0, 1]}, [], [], [])
    m = summarise_open_world([plain])
    assert (m["distractors"], m["missing"], m["distractors_cleared"], m["distractor_success"]) == (0, 0, None, None)
    assert m["no_match_rate"] is None and m["f1"] == 1.0
    old = {k: v for k, v in plain.items() if k not in ("distractors", "missing", "open_world")}
    assert verify_open_world(old) is None  # a line from before open-world scenes has nothing to check
    assert summarise_open_world([old])["distractors"] == 0


@pytest.mark.parametrize("edit, reason", [
    (lambda r: r["distractors"][0].update(moved_to_goal=False), "do not re-derive"),
    (lambda r: r["distractors"][1].update(outcome="left_in_place"), "do not re-derive"),
    (lambda r: r["missing"][0].update(reported=True), "do not re-derive"),
    (lambda r: r["events"].pop(1), "do not re-derive"),  # the wrong move taken out of the record
    (lambda r: r["open_world"].update(moved_to_goal=0), "open-world counts do not add up"),
    (lambda r: r["open_world"].update(tolerance_cm=30.0), "do not re-derive"),
    (lambda r: r.update(success=True), "episode success does not add up"),
    (lambda r: r["matching"].update(pairs_correct=3), "matching open-world counts do not add up"),
    (lambda r: r["distractors"][0].pop("displacement_cm"), "malformed open-world fields"),
    (lambda r: r.pop("open_world"), "open-world fields without their counts"),
])
def test_resume_rederives_every_open_world_field(edit, reason):
    from objm_robots.runner import _verify_episode

    record = copy.deepcopy(A)
    record["matching"].update({"partnered": 3, "pairs_predicted": 3, "pairs_correct": 2, "left_unmatched": 0})
    assert verify_open_world(record) is None and _verify_episode(record) is None
    edit(record)
    why = _verify_episode(record)
    assert why is not None and reason in why


# ------------------------------------------------------------------ drawing the scenes' objects
@pytest.fixture(scope="module")
def classes():
    from objm_robots.tasks.rearrange import GRASPABLE_CATALOGUE
    from objm_robots.world import load_catalogue

    return load_catalogue(GRASPABLE_CATALOGUE).classes


def test_draws_distractors_of_absent_classes_and_missing_goal_objects(classes):
    chosen = ["duck", "mug", "cube", "ring"]
    for seed in range(20):
        gone, extra = draw_open_world(np.random.default_rng(seed), classes, chosen, (2, 2), (1, 1))
        assert len(gone) == 1 and 0 <= gone[0] < 4
        labels = [i.split("/")[0] for i in extra]
        assert len(extra) == 2 and len(set(labels)) == 2 and not set(labels) & set(chosen)
        assert all(any(i == inst.id for c in classes for inst in c.instances) for i in extra)
    # Seeded: the generator's state alone decides them.
    assert draw_open_world(np.random.default_rng(7), classes, chosen, (0, 3), (0, 3)) == \
        draw_open_world(np.random.default_rng(7), classes, chosen, (0, 3), (0, 3))
    # [low, high]: every count in the range turns up.
    counts = {tuple(map(len, draw_open_world(np.random.default_rng(s), classes, chosen, (0, 2), (1, 3))))
              for s in range(60)}
    assert {m for m, _ in counts} == {1, 2, 3} and {d for _, d in counts} == {0, 1, 2}


@pytest.mark.parametrize("value, expected", [(0, (0, 0)), (2, (2, 2)), ([0, 2], (0, 2)), ((1, 1), (1, 1))])
def test_counts_parse(value, expected):
    assert open_count("distractors", value) == expected


@pytest.mark.parametrize("value", [-1, True, 1.5, "2", [2, 1], [0, 1, 2]])
def test_bad_counts_are_one_line_errors(value):
    with pytest.raises(ConfigError, match=r"^scene\.missing=.* must be an integer >= 0 or \[low, high\]"):
        open_count("missing", value)


def test_counts_no_scene_can_have_are_refused():
    check_open_counts((8, 8), (3, 3), (4, 4), 12)  # 4 + 8 classes; one goal object left
    with pytest.raises(ConfigError, match=r"scene.distractors=9 with up to 4 goal objects needs 13 object classes; "
                                          r"the catalogue has 12 — use at most scene.distractors=8"):
        check_open_counts((0, 9), (0, 0), (4, 4), 12)
    with pytest.raises(ConfigError, match=r"scene.missing=2 must leave at least one goal object .* as few as 2 "
                                          r"object\(s\)\) — use at most scene.missing=1"):
        check_open_counts((0, 0), (2, 2), (2, 10), 12)


# ------------------------------------------------------------------ the bin
def test_bin_is_checked_against_the_table():
    table = Table(size=(0.9, 0.7))
    b = Bin.from_config([-0.29, 0.27], [0.18, 0.12], table)
    assert b.contains(-0.29, 0.27) and b.contains(-0.2, 0.33) and not b.contains(-0.19, 0.27)
    assert list(b.contains(np.array([-0.3, 0.0]), np.array([0.3, 0.0]))) == [True, False]
    with pytest.raises(ConfigError, match=r"reaches off the table top \(x within ±0.45 m, y within ±0.35 m\)"):
        Bin.from_config([-0.29, 0.3], [0.18, 0.12], table)
    with pytest.raises(ConfigError, match=r"task.bin_size=\[0.1\] must be \[x, y\] in metres — e.g. "
                                          r"task.bin_size=\[0.18,0.12\]"):
        Bin.from_config([0, 0], [0.1], table)
    with pytest.raises(ConfigError, match=r"task.bin_size=\[0.1, 0.0\] must be two sizes > 0"):
        Bin.from_config([0, 0], [0.1, 0.0], table)


def _overhead(width=240, height=180):
    return Camera(width=width, height=height, fov_y=35.0, eye=(0.0, 0.0, 1.2), target=(0.0, 0.0, 0.0),
                  up=(0.0, 1.0, 0.0), near=0.1, far=2.2)


def _disc(cam, x, y, r_px):
    (u, v), _ = cam.project(np.array([x, y, 0.0]))
    vv, uu = np.mgrid[0:cam.height, 0:cam.width]
    return (uu - u) ** 2 + (vv - v) ** 2 <= r_px ** 2


def test_unmatched_segments_get_separate_spots_in_the_bin():
    from objm_robots.policy import table_pixel_to_xy

    cam, table = _overhead(), Table(size=(0.9, 0.7))
    b = Bin((-0.29, 0.27), (0.18, 0.12))
    masks = [_disc(cam, 0.0, 0.0, 8), _disc(cam, 0.1, 0.0, 10), _disc(cam, -0.1, -0.1, 10), _disc(cam, 0.1, 0.1, 60)]
    goals = [_disc(cam, -0.1, 0.1, 8)]
    everywhere = lambda x, y: np.ones(np.shape(x), bool)  # noqa: E731
    out = plan_clearing(b, cam, table, everywhere, masks, goals, [0])  # source 0 matched: left alone
    assert out.sources == [1, 2] and out.no_room == [3]  # the 60-pixel disc fits nowhere in the bin
    assert all(b.contains(*loc.xy) for loc in out.located)
    first, second = out.masks
    assert not (first & second).any() and not (first & masks[0]).any() and not (second & goals[0]).any()
    # Each goal mask is the segment moved (not turned) to its spot, the spot deepest in the bin first.
    assert first.sum() == masks[1].sum() and second.sum() == masks[2].sum()
    to_xy = table_pixel_to_xy(cam, 0.0)
    v, u = np.nonzero(first)
    assert to_xy(u.mean(), v.mean()) == pytest.approx(out.located[0].xy, abs=0.005)
    # The deepest spots of an 18 x 12 cm bin: 6 cm from its long sides, 3 cm either side of its centre.
    x, y = out.located[0].xy
    assert abs(y - 0.27) <= 0.005 and abs(x + 0.29) <= 0.031
    # Out of reach: no spot at all.
    nowhere = lambda x, y: np.zeros(np.shape(x), bool)  # noqa: E731
    assert plan_clearing(b, cam, table, nowhere, masks, goals, [0]).no_room == [1, 2, 3]


def test_bin_moves_are_marked_in_the_events():
    events = [{"object": 0, "goal": 1}, {"object": 2, "goal": None}, {"object": 3, "goal": 2}]
    mark_bin_moves(events, 2)
    assert events == [{"object": 0, "goal": 1}, {"object": 2, "goal": None},
                      {"object": 3, "goal": None, "bin": True}]


# ------------------------------------------------------------------ the scene and task groups
def test_task_group_equals_the_tasks_clearing_keywords():
    from objm_robots.tasks.rearrange import TASK_KEYS, RearrangeTask

    data = load_yaml(ROOT / "conf" / "task" / "rearrange.yaml")
    params = inspect.signature(RearrangeTask).parameters
    assert tuple(data) == TASK_KEYS == ("clear_distractors", "bin_centre", "bin_size")
    assert all(data[k] == (list(d) if isinstance(d := params[k].default, tuple) else d) for k in data)
    scene = load_yaml(ROOT / "conf" / "scene" / "tabletop.yaml")
    assert (scene["distractors"], scene["missing"]) == (0, 0) == (params["distractors"].default,
                                                                   params["missing"].default)
    assert {"task": "rearrange"} in load_yaml(ROOT / "conf" / "rearrange.yaml")["defaults"]


def test_open_world_overrides_reach_the_task():
    from objm.config.compose import compose
    from objm_robots.runner import build_task

    task = build_task(compose("rearrange", ["scene.distractors=[0,2]", "scene.missing=1",
                                            "task.clear_distractors=true", "task.bin_centre=[-0.3,-0.27]"]))
    assert (task.distractors, task.missing, task.clear_distractors) == ((0, 2), (1, 1), True)
    assert task.bin == Bin((-0.3, -0.27), (0.18, 0.12)) and task.open_world
    plain = build_task(compose("rearrange", []))
    assert (plain.distractors, plain.missing, plain.clear_distractors, plain.open_world) == ((0, 0), (0, 0), False,
                                                                                             False)


@pytest.mark.parametrize("overrides, message", [
    (["+task.clear_distractor=true"], r"unknown task setting 'clear_distractor'; did you mean 'clear_distractors'\?"),
    (["task.clear_distractors=maybe"], r"task.clear_distractors='maybe' must be true or false"),
    (["scene.missing=4"], r"scene.missing=4 must leave at least one goal object"),
    (["scene.distractors=abc"], r"scene.distractors='abc' must be an integer >= 0"),
])
def test_bad_open_world_settings_are_one_line_errors(overrides, message):
    from objm.config.compose import compose
    from objm_robots.runner import build_task

    with pytest.raises(ConfigError, match=message):
        build_task(compose("rearrange", overrides))


def test_summary_rows_say_each_open_world_figure():
    from objm_robots.cli import _open_world_rows

    m = {"distractors": 3, "distractors_left_in_place": 1, "distractors_moved_wrongly": 1,
         "distractors_moved_aside": 0, "distractors_cleared": 1, "missing": 2, "missing_reported": 1,
         "goals_wrongly_reported_missing": 1, **summarise_open_world([A, B, C])}
    m.update({"distractors_left_in_place": 1, "distractors_moved_aside": 0})
    rows = dict(_open_world_rows(m))
    assert rows["distractors"] == "1 of 3 left in place, 1 moved onto a goal (wrongly), 0 moved aside, " \
                                  "1 cleared to the bin"
    assert rows["missing goal objects"] == "1 of 2 reported missing (not attempted); 1 achievable goal(s) " \
                                           "wrongly reported missing"
    assert rows["matching (open world)"] == "no-match 50.0% (1/2), precision 85.7%, recall 85.7%, F1 85.7%"
    assert _open_world_rows({"distractors": 0, "missing": 0}) == []


def test_titles_and_failures_say_what_became_of_the_distractors_and_missing_objects():
    from objm_robots.tasks.open_world_metrics import open_world_failures, open_world_note

    assert open_world_note(A) == ", distractors: 1 moved to goal, 1 moved aside; missing: 0/1 reported"
    assert open_world_note(B) == ", distractors: 1 cleared"
    assert open_world_note(C) == ", missing: 1/1 reported"
    assert open_world_note({"episode": 0}) == ""
    # "What failed": the distractor carried onto the missing object's goal, and that goal itself.
    assert open_world_failures([A, B, C]) == ["distractor moved onto a goal (matched to it)",
                                              "missing goal object not reported (matched to a current object)"]
