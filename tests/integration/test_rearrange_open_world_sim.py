"""Open-world rearrangement in PyBullet: the paper's scenes unchanged by default, scenes with distractors
and missing goal objects, and short episodes that leave a distractor in place or clear it to the bin.

(``tests/unit/test_rearrange_open_world.py`` counts hand-built records; the suite wants unique file names.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import read_jsonl

pytestmark = pytest.mark.slow  # PyBullet scenes and episodes

FAST = ["robot.image_size=[240,180]", "robot.shadows=false"]

# Seed 0, measured before scene.distractors / scene.missing existed (millimetres): the default scenes
# (4 objects, one rearrangement per goal) and a Table III one (2-10 objects, 3 per goal) with an occluded pair.
BEFORE = {
    ("default", 0): {
        "labels": ["football", "bunny", "toy_brick", "cylinder"],
        "goal": [[0.183, -0.069, 0.027], [-0.005, -0.109, 0.037], [0.014, 0.158, 0.022], [-0.139, -0.008, 0.032]],
        "current": [[-0.004, -0.15, 0.027], [-0.085, 0.093, 0.037], [0.177, -0.006, 0.022],
                    [-0.206, -0.048, 0.032]], "occlusion": (None, None)},
    ("default", 2): {
        "labels": ["teddy_bear", "prism", "mug", "wooden_block"],
        "goal": [[-0.151, -0.022, 0.031], [0.15, 0.034, 0.034], [-0.041, 0.11, 0.036], [-0.043, -0.147, 0.012]],
        "current": [[-0.096, 0.189, 0.031], [-0.018, -0.117, 0.034], [0.133, -0.093, 0.036],
                    [-0.148, 0.032, 0.012]], "occlusion": (None, None)},
    ("table3", 0): {
        "labels": ["ring", "domino", "prism"],
        "goal": [[-0.092, -0.015, 0.01], [0.168, 0.04, 0.005], [-0.058, 0.13, 0.034]],
        "current": [[-0.059, 0.168, 0.01], [0.213, -0.115, 0.005], [0.168, -0.091, 0.034]], "occlusion": (2, 1)},
}


@pytest.fixture(scope="module")
def env():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.settings import EARLIER_SPEED_SETTINGS

    # The poses below were measured with the physics of the time (before issue 17's solver settings):
    # the test pins that the open-world knobs at 0 leave scenes unchanged, not the solver's rounding.
    e = PandaEnv(image_size=(240, 180), shadows=False, **EARLIER_SPEED_SETTINGS)
    yield e
    e.close()


def _task(kind: str, **kw):
    from objm_robots.tasks.rearrange import RearrangeTask

    if kind == "table3":
        kw.update(n_objects=[2, 10], rearrangements_per_goal=3)
    return RearrangeTask(**kw)


def _mm(points) -> list[list[float]]:
    return np.round(np.asarray(points, dtype=float), 3).tolist()


@pytest.mark.parametrize("kind, index", sorted(BEFORE))
def test_default_scenes_are_the_ones_from_before(env, kind, index):
    ep = _task(kind).reset(env, 0, index)
    want = BEFORE[(kind, index)]
    assert ep.labels == want["labels"] and ep.current_instances == ep.goal_instances
    assert _mm(ep.goal_centres) == want["goal"]
    assert _mm([env.object_pose(b)[0] for b in ep.bodies]) == want["current"]
    assert (ep.occluder, ep.occluded) == want["occlusion"] and ep.missing == [] and ep.distractors == []


def test_scene_with_distractors_and_a_missing_object(env):
    task = _task("default", distractors=2, missing=1)
    ep = task.reset(env, 0, 0)
    default = BEFORE[("default", 0)]
    # The goal scene is the default one; one of its objects is missing from the current scene.
    assert len(ep.labels) == 3 and len(ep.missing) == 1 and len(ep.distractors) == 2
    gone = default["labels"].index(ep.missing[0].label)
    assert ep.labels == [lab for j, lab in enumerate(default["labels"]) if j != gone]
    assert _mm(ep.goal_centres) == [g for j, g in enumerate(default["goal"]) if j != gone]
    assert _mm(ep.missing[0].goal_centre) == default["goal"][gone]
    # Distractors: two classes the goal does not hold, each standing where it was put.
    goal_classes = set(default["labels"])
    assert len({d.label for d in ep.distractors}) == 2 and not {d.label for d in ep.distractors} & goal_classes
    assert all(d.instance.startswith(d.label + "/") for d in ep.distractors)
    assert _mm([env.object_pose(d.body)[0] for d in ep.distractors]) == _mm([d.start for d in ep.distractors])
    # Truth indices: 0-2 achievable, 3 missing (goal image only), 4-5 distractors (current image only).
    assert set(np.unique(ep.goal_seg)) == {-1, 0, 1, 2, 3}
    assert set(np.unique(task.object_seg(ep.initial.seg))) == {-1, 0, 1, 2, 4, 5}
    assert ep.truth_labels == [*ep.labels, ep.missing[0].label, *(d.label for d in ep.distractors)]
    assert len(ep.visible_fractions) == 3 and len(ep.distractor_visible_fractions) == 2
    # Seeded: the same (seed, index) gives the same scene; another index another one.
    again = task.reset(env, 0, 0)
    assert [d.instance for d in again.distractors] == [d.instance for d in ep.distractors]
    assert _mm([d.start for d in again.distractors]) == _mm([d.start for d in ep.distractors])
    assert again.missing == ep.missing
    other = task.reset(env, 0, 1)
    assert other.labels != ep.labels


def _run(cli, out: Path, *overrides: str) -> dict:
    code, stdout, err = cli("rearrange", "scene.n_objects=2", "episodes=1", "seed=0", "pictures=false", *FAST,
                            *overrides, f"hydra.run.dir={out}")
    assert code == 0, err
    return {"out": stdout, **json.loads((out / "results.json").read_text())}


def test_a_distractor_is_left_in_place_by_the_ground_truth_matcher(cli, tmp_path):
    from objm_robots.runner import _verify_episode

    results = _run(cli, tmp_path, "scene.distractors=1")
    m = results["metrics"]
    assert (m["distractors"], m["distractors_left_in_place"], m["distractors_moved_wrongly"]) == (1, 1, 0)
    assert m["distractors_cleared"] is None and m["distractor_success"] == 1.0
    assert m["objects"] == 2 and m["correct"] == m["valid"] == 2 and m["pairs_predicted"] == 2
    assert results["distractors"] == 1 and results["missing"] == 0 and results["clear_distractors"] is False
    (record,) = read_jsonl(tmp_path / "episodes.jsonl")
    (d,) = record["distractors"]
    assert d["outcome"] == "left_in_place" and d["matched_to"] is None and d["displacement_cm"] <= 3.0
    assert not any(e["object"] in d["segments"] for e in record["events"])  # never touched
    assert _verify_episode(record) is None
    assert "1 of 1 left in place, 0 moved onto a goal (wrongly)" in results["out"]
    # Resuming re-derives the counts and reuses the episode.
    again = _run(cli, tmp_path, "scene.distractors=1")
    assert again["episodes_reused"] == 1 and again["metrics"] == m


def test_a_missing_goal_object_is_reported_and_not_attempted(cli, tmp_path):
    results = _run(cli, tmp_path, "scene.missing=1")
    m = results["metrics"]
    assert (m["missing"], m["missing_reported"], m["goals_wrongly_reported_missing"]) == (1, 1, 0)
    assert m["objects"] == 1 and m["object_success"] == 1.0 and m["no_match_rate"] == 1.0
    (record,) = read_jsonl(tmp_path / "episodes.jsonl")
    assert record["n_objects"] == 1 and record["missing"][0]["reported"] and record["moves"] == 1
    assert "1 of 1 reported missing (not attempted)" in results["out"]


def test_clear_distractors_puts_the_distractor_in_the_bin(cli, tmp_path):
    results = _run(cli, tmp_path, "scene.distractors=1", "task.clear_distractors=true")
    m = results["metrics"]
    assert (m["distractors"], m["distractors_cleared"], m["distractors_moved_wrongly"]) == (1, 1, 0)
    (record,) = read_jsonl(tmp_path / "episodes.jsonl")
    (d,) = record["distractors"]
    assert d["in_bin"] and d["outcome"] == "cleared" and record["bin_moves"] == 1 and record["buffer_moves"] == 0
    assert record["open_world"]["bin"] == {"centre": [-0.29, 0.27], "size": [0.18, 0.12]}
    assert "1 cleared to the bin" in results["out"]
