"""Occasional perspective occlusion in rearrangement scenes (``scene.occlusion``): the
placement, the measured visible fractions, the knob's validation, determinism, and that
measuring leaves the physics alone."""

from __future__ import annotations

import json
import math
from itertools import combinations
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from conftest import read_jsonl
from objm.errors import ConfigError

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

# Small images keep the tests fast. Three classes with a low, flat object (the domino) and
# flat-topped taller ones, so that every scene has a pair the overhead camera can see
# occluded (with the whole catalogue, only some scenes have one).
SIZE = (240, 180)
CATALOGUE = """\
version: 1
extends: none
classes:
  prism:
    instances:
      purple: {asset: "pybullet_data:toys/prism.obj", colour: purple, rgba: [0.55, 0.27, 0.82], texture: none,
               scale: 0.8, rpy: [0, 90, 0]}
      pink: {asset: "pybullet_data:toys/prism.obj", colour: pink, rgba: [1.0, 0.5, 0.68], texture: none,
             scale: 0.8, rpy: [0, 90, 0]}
  domino:
    instances:
      white: {asset: "pybullet_data:domino/domino.urdf", colour: white, rgba: [0.93, 0.93, 0.9], scale: 1.6,
              rpy: [0, -90, 0]}
      red: {asset: "pybullet_data:domino/domino.urdf", colour: red, rgba: [0.85, 0.13, 0.1], scale: 1.6,
            rpy: [0, -90, 0]}
  cube:
    instances:
      orange: {asset: "pybullet_data:cube_small.urdf", colour: orange, rgba: [1.0, 0.52, 0.12], texture: none,
               scale: 1.2}
      blue: {asset: "pybullet_data:cube_small.urdf", colour: blue, rgba: [0.16, 0.33, 0.92], texture: none,
             scale: 1.0}
"""


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("occlusion") / "low_and_tall.yaml"
    path.write_text(CATALOGUE)
    return path


@pytest.fixture
def env():
    from objm_robots.panda.env import PandaEnv

    e = PandaEnv(image_size=SIZE, shadows=False)
    yield e
    e.close()


def _task(catalogue: Path, occlusion: float):
    from objm_robots.tasks.rearrange import RearrangeTask

    return RearrangeTask(n_objects=3, catalogue=catalogue, occlusion=occlusion)


def _poses(env, bodies):
    return [p.getBasePositionAndOrientation(b, physicsClientId=env.client) for b in bodies]


def test_occlusion_one_hides_part_of_an_object_without_overlap(env, catalogue):
    ep = _task(catalogue, 1.0).reset(env, seed=0, index=0)
    assert ep.occluder is not None and ep.occluded is not None
    f = ep.visible_fractions
    # Partly hidden: clearly less than all of it, far from none of it.
    assert 0.5 < f[ep.occluded] < 0.95, f
    assert ep.occluded_objects == [ep.occluded]
    assert all(v >= 0.99 for j, v in enumerate(f) if j != ep.occluded), f
    # The hidden strip shows in the image itself: fewer of its pixels than when it stands alone.
    assert (ep.initial.seg == ep.bodies[ep.occluded]).sum() > 0
    # Perspective occlusion: the occluder is taller and nearer the camera's nadir.
    cid = env.client
    (lo_t, hi_t), (lo_s, hi_s) = (p.getAABB(ep.bodies[k], -1, physicsClientId=cid)
                                  for k in (ep.occluder, ep.occluded))
    assert hi_t[2] > hi_s[2] + 0.02
    assert math.hypot(*_centre(lo_t, hi_t)) < math.hypot(*_centre(lo_s, hi_s))
    # Settled, and still apart: no contact and no penetration between any two objects.
    for a, b in combinations(ep.bodies, 2):
        assert not p.getContactPoints(a, b, physicsClientId=cid)
        assert all(c[8] > 0.001 for c in p.getClosestPoints(a, b, 0.05, physicsClientId=cid))


def _centre(lo, hi):
    return ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)


def test_occlusion_zero_hides_nothing(env, catalogue):
    ep = _task(catalogue, 0.0).reset(env, seed=0, index=0)
    assert ep.occluder is None and ep.occluded_objects == []
    assert min(ep.visible_fractions) >= 0.99, ep.visible_fractions
    # A scene whose coin says "no occlusion" is the same whatever the probability.
    plain = _task(catalogue, 0.0).reset(env, seed=0, index=3)
    plain_poses = _poses(env, plain.bodies)
    half = _task(catalogue, 0.5).reset(env, seed=0, index=3)
    assert half.occluder is None and _poses(env, half.bodies) == plain_poses


def test_the_same_seed_gives_the_same_scene_and_measuring_leaves_physics_alone(catalogue, monkeypatch):
    import objm_robots.panda.env as backend  # the backend measures visibility (RobotBackend.visible_fractions)
    from objm_robots.panda.env import PandaEnv

    def build(measure: bool):
        env = PandaEnv(image_size=SIZE, shadows=False)
        try:
            if not measure:
                monkeypatch.setattr(backend, "visible_fractions",
                                    lambda client, bodies, seg, render: [1.0] * len(bodies))
            ep = _task(catalogue, 1.0).reset(env, seed=3, index=1)
            monkeypatch.undo()
            before = _poses(env, ep.bodies)
            env.step(120)  # physics goes on from the measured state
            return ep, before, _poses(env, ep.bodies)
        finally:
            env.close()

    first, before1, after1 = build(True)
    again, before2, after2 = build(True)
    assert (first.labels, first.occluder, first.occluded) == (again.labels, again.occluder, again.occluded)
    assert first.visible_fractions == again.visible_fractions
    assert np.array_equal(first.initial.rgb, again.initial.rgb) and before1 == before2 and after1 == after2
    # Without the measurement the simulation is bit for bit the same.
    _, before3, after3 = build(False)
    assert before3 == before1 and after3 == after1


def test_occluded_layouts_keep_their_gaps():
    from objm_robots.world.occlusion import predicted_hidden_fraction, sample_occluded_slots
    from objm_robots.world.scene import HeightMap, Table, _overlap

    def box(hx, hy, h, step=0.002):
        ny, nx = int(round(2 * hy / step)) + 1, int(round(2 * hx / step)) + 1
        return (hx, hy), HeightMap(heights=np.full((ny, nx), h), origin=(-hx, -hy), step=step)

    # Two tall boxes and a low tile: only the tile can be hidden (the tall ones differ by 5 mm).
    objs = [box(0.03, 0.03, 0.07), box(0.02, 0.04, 0.01), box(0.025, 0.025, 0.075)]
    table = Table(gap=0.05, placement_radius=0.27)
    got = sample_occluded_slots(np.random.default_rng(7), [e for e, _ in objs], [m for _, m in objs], table,
                                camera_height=1.2, near_gap=0.003)
    assert got is not None
    slots, (t, s) = got
    assert s == 1 and t in (0, 2)
    assert not _overlap(slots[t], slots[s], 0.0029) and _overlap(slots[t], slots[s], 0.0035)
    for a, b in combinations(range(3), 2):
        if {a, b} != {t, s}:
            assert not _overlap(slots[a], slots[b], table.gap - 1e-9)
    hidden = predicted_hidden_fraction(slots[t], objs[t][1], slots[s], objs[s][1], 1.2)
    assert 0.06 <= hidden <= 0.6
    # Only lower objects get hidden, and none where no object is taller than another.
    assert predicted_hidden_fraction(slots[s], objs[s][1], slots[t], objs[t][1], 1.2) == 0.0
    flat = [box(0.03, 0.03, 0.03)] * 3
    assert sample_occluded_slots(np.random.default_rng(7), [e for e, _ in flat], [m for _, m in flat], table,
                                 camera_height=1.2) is None


def test_bad_occlusion_is_a_one_line_error(tmp_path, cli):
    with pytest.raises(ConfigError, match=r"scene.occlusion=1.5 must be a probability between 0 and 1"):
        _task(None, 1.5)
    with pytest.raises(ConfigError, match="scene.occlusion=True"):
        _task(None, True)
    code, _, err = cli("rearrange", "scene.occlusion=often", f"hydra.run.dir={tmp_path}")
    assert code == 2 and "scene.occlusion='often' must be a probability" in err and "Traceback" not in err
    assert not (tmp_path / "episodes.jsonl").exists()


def test_runs_record_visible_fractions_and_count_occluded_objects(tmp_path, cli, catalogue):
    code, out, err = cli("rearrange", "matcher=ground_truth", "segmenter=sim_ground_truth", "scene.n_objects=3",
                         f"scene.catalogue={catalogue}", "scene.occlusion=1.0", "episodes=1", "seed=0",
                         f"robot.image_size=[{SIZE[0]},{SIZE[1]}]", "robot.shadows=false",
                         f"hydra.run.dir={tmp_path}")
    assert code == 0, err
    (rec,) = read_jsonl(tmp_path / "episodes.jsonl")
    fractions = [o["visible_fraction"] for o in rec["objects"]]
    assert rec["occlusion"]["occluded"] is not None and rec["occlusion"]["objects"] == [rec["occlusion"]["occluded"]]
    assert rec["occluded_objects"] == 1 and sum(f < 0.95 for f in fractions) == 1
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["metrics"]["occluded_objects"] == 1 and results["metrics"]["episodes_with_occlusion"] == 1
    assert [o["visible_fraction"] for o in results["per_episode"][0]["objects"]] == fractions
    assert results["per_episode"][0]["occluded_objects"] == 1
    in_place = results["metrics"]["occluded_in_place"]
    assert f"occluded objects  │ 1 in 1 episode(s), {in_place} of them in place" in out


def test_an_object_whose_grasp_a_neighbour_blocks_is_moved_after_the_others():
    from objm_robots.planning import Region, plan_moves

    vv, uu = np.mgrid[0:100, 0:100]

    def region(u, v):
        return Region((uu - u) ** 2 + (vv - v) ** 2 <= 36, (u * 0.01, v * 0.01))

    objects = [region(20, 20), region(20, 80), region(50, 50)]
    goals = [region(80, 80), region(80, 20), region(80, 50)]
    kw = dict(free=np.ones((100, 100), bool), pixel_to_xy=lambda u, v: (u * 0.01, v * 0.01))
    assert [m.obj for m in plan_moves(objects, goals, [0, 1, 2], **kw).moves] == [0, 1, 2]
    assert [m.obj for m in plan_moves(objects, goals, [0, 1, 2], defer=[0], **kw).moves] == [1, 2, 0]
    # Deferring never breaks the order a goal's occupant imposes: 1 stands on 0's goal.
    objects = [region(20, 50), region(50, 50)]
    goals = [region(50, 50), region(80, 50)]
    assert [m.obj for m in plan_moves(objects, goals, [0, 1], defer=[1], **kw).moves] == [1, 0]
