"""Fault injection for the simulated robot: a GG-CNN checkpoint full of NaN, non-finite arm
targets and moves longer than the time limit are failed grasps and failed moves (the arm
stays where it was, the episode goes on and records them), never a hang in the IK solver."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from conftest import read_jsonl
from objm.errors import ConfigError
from objm_robots.grasping import Grasp
from objm_robots.world import Camera


def _box_scene():
    """Depth and mask of a 12×4×3 cm box at (0.05, -0.03) on a table at z = 0, seen from 1 m above."""
    cam = Camera(width=200, height=200, fov_y=40.0, eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0),
                 up=(0.0, 1.0, 0.0), near=0.1, far=2.0)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    top = cam.pixel_to_world(u, v, np.full(u.shape, 0.97))
    inside = (np.abs(top[..., 0] - 0.05) <= 0.06) & (np.abs(top[..., 1] + 0.03) <= 0.02)
    depth = np.where(inside, 0.97, 1.0).astype(np.float32)
    return cam, depth, inside


def _nan_weights(path):
    from safetensors.torch import save_file

    from objm_robots.grasping.ggcnn import build_ggcnn

    save_file({k: torch.full_like(v, float("nan")) for k, v in build_ggcnn().state_dict().items()}, str(path))
    return path


def test_grasp_with_a_nan_is_not_finite():
    g = Grasp(position=(0.0, 0.0, 0.02), yaw=0.3, opening=0.05, width=0.03, height=0.04, elongation=1.0,
              axis_yaw=0.0)
    assert g.finite()
    assert not Grasp(**{**g.__dict__, "yaw": math.nan}).finite()
    assert not Grasp(**{**g.__dict__, "position": (0.0, math.inf, 0.02)}).finite()


def test_nan_ggcnn_weights_give_no_grasp_and_say_why(tmp_path):
    from objm_robots.panda.env import PandaEnv

    env = PandaEnv(grasp="ggcnn", ggcnn_weights=str(_nan_weights(tmp_path / "nan.safetensors")), device="cpu")
    cam, depth, mask = _box_scene()
    q, angle, width = env._grasper.predict(np.zeros((300, 300), np.float32))
    assert np.isnan(q).all() and np.isnan(angle).all() and np.isnan(width).all()
    assert env.plan_grasp(depth, mask, cam, 0.0) is None
    assert env.grasp_failure == ("GG-CNN's output is not finite on the object (NaN or infinite quality, angle "
                                 "or width)")
    # The same scene with the antipodal method grasps (the failure is the network's).
    antipodal = PandaEnv()
    assert antipodal.plan_grasp(depth, mask, cam, 0.0) is not None and antipodal.grasp_failure is None


@pytest.fixture(scope="module")
def panda():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=(64, 48), shadows=False, move_time_limit=6.0)
    task = RearrangeTask(n_objects=1)
    env.reset(task.catalogue, task.table)
    yield env
    env.close()


@pytest.mark.parametrize("position, yaw", [((math.nan, 0.0, 0.1), 0.0), ((0.1, 0.0, 0.1), math.nan),
                                           ((0.1, math.inf, 0.1), 0.0)])
def test_ik_refuses_non_finite_targets_without_calling_the_solver(panda, position, yaw):
    seed = panda.arm.joints()
    res = panda.arm.ik(position, yaw)
    assert not res.ok() and res.position_error == math.inf and res.orientation_error == math.inf
    assert np.array_equal(res.q, seed)
    assert panda.arm.ik((0.1, 0.0, 0.1), 0.3).ok()  # the twin is unharmed


def test_non_finite_move_target_is_a_failed_move_and_the_arm_stays(panda):
    q0, steps = panda.arm.joints(), panda.steps
    assert panda.motion.line((0.1, 0.0, math.nan), 0.0, 0.5) is False
    assert panda.motion.failure.startswith("non-finite move target")
    assert panda.motion.line((0.1, 0.0, 0.2), math.nan, 0.5) is False
    assert panda.motion.joints([math.nan] * 7) is False
    assert panda.motion.failure.startswith("non-finite joint target")
    assert panda.pick((math.nan, 0.0, 0.02), 0.0, 0.05) is False
    assert panda.motion.failure.startswith("non-finite move target")
    assert panda.steps == steps and np.allclose(panda.arm.joints(), q0, atol=1e-9)


def test_a_move_longer_than_the_time_limit_is_refused(panda):
    q0, steps = panda.arm.joints(), panda.steps
    # 0.5 m at 0.05 m/s peak: 0.5 / 0.05 × 1.5 = 15 s of motion > the 6 s limit.
    start = panda.arm.grasp_pose()[0]
    assert panda.motion.line(start + np.array([0.0, 0.5, 0.0]), 0.0, 0.05) is False
    assert panda.motion.failure == "the move would take 15.0 s (robot.move_time_limit=6)"
    assert panda.steps == steps and np.allclose(panda.arm.joints(), q0, atol=1e-9)
    # A joint move of 3 rad at 0.5 rad/s: 3 / 0.5 × 1.5 = 9 s.
    assert panda.motion.joints(q0 + np.array([3.0, 0, 0, 0, 0, 0, 0]), speed=0.5) is False
    assert panda.motion.failure == "the move would take 9.0 s (robot.move_time_limit=6)"
    assert panda.steps == steps


@pytest.mark.parametrize("value", [0, -1.0, "abc", math.inf])
def test_bad_move_time_limit_is_a_config_error(value):
    from objm_robots.panda.env import PandaEnv

    with pytest.raises(ConfigError, match=r"robot\.move_time_limit="):
        PandaEnv(move_time_limit=value)


@pytest.mark.slow
def test_episode_with_nan_ggcnn_weights_finishes_and_records_failed_grasps(cli, tmp_path):
    weights = _nan_weights(tmp_path / "nan.safetensors")
    run = tmp_path / "run"
    code, out, err = cli("rearrange", "robot.grasp=ggcnn", f"robot.ggcnn_weights={weights}", "episodes=1",
                         "scene.n_objects=2", "matcher=ground_truth", "segmenter=sim_ground_truth", "seed=0",
                         "robot.image_size=[240,180]", "robot.shadows=false", "grasp_retries=1",
                         f"hydra.run.dir={run}")
    assert code == 0, err
    results = json.loads((run / "results.json").read_text())
    # Every move's grasp failed (no finite candidate), none was executed: 2 objects × (1 + 1 retry).
    assert results["moves"] == results["grasp_failures"] == 4
    assert results["grasp_attempts"] == 4 and results["metrics"]["objects_in_place"] == 0
    assert results["failures"] == {"grasp failed too often": 2}
    (record,) = read_jsonl(run / "episodes.jsonl")
    assert [o["failure"] for o in record["objects"]] == ["grasp failed too often"] * 2
    assert [e["error"] for e in record["events"]] == \
        ["GG-CNN's output is not finite on the object (NaN or infinite quality, angle or width)"] * 4
    assert not any(e["held"] for e in record["events"])


# --------------------------------------------------------------------------- perception: crops put back by box
class _CropOnly:
    """A third-party segmenter with only the contract's ``segment`` (no ``masks``): crops with boxes."""

    def __init__(self, objects, boxed=True):
        self.objects, self.boxed = objects, boxed

    def segment(self, rgb, depth=None, camera=None):
        import dataclasses

        from objm.method.cropping import crop_from_mask

        crops = [crop_from_mask(rgb, m, key=f"third:{k}", padding=0.2, square=k == 1)
                 for k, m in enumerate(self.objects)]
        return crops if self.boxed else [dataclasses.replace(c, box=None) for c in crops]


def _twins():
    """Two identical red 4×3 blocks on grey, far apart (a template match finds the first for both)."""
    rgb = np.full((24, 32, 3), 90, np.uint8)
    objects = []
    for y, x in ((3, 4), (15, 22)):
        m = np.zeros((24, 32), bool)
        m[y:y + 4, x:x + 3] = True
        rgb[m] = (200, 30, 30)
        objects.append(m)
    return rgb, objects


def test_a_crop_only_segmenters_masks_come_from_the_crop_boxes():
    from objm.protocols import MaskSegmenter
    from objm_robots.perception import segment_masks

    rgb, objects = _twins()
    seg = _CropOnly(objects)
    assert not isinstance(seg, MaskSegmenter)
    out = segment_masks(seg, rgb, np.ones((24, 32)), None, seg=np.zeros((24, 32), int))
    assert [m.tolist() for m in out] == [m.tolist() for m in objects]


def test_a_crop_without_a_box_from_a_crop_only_segmenter_is_a_clear_error():
    from objm.errors import DataError
    from objm_robots.perception import segment_masks

    rgb, objects = _twins()
    with pytest.raises(DataError, match=r"segmenter _CropOnly returned crop 'third:0' without a box.*set Crop\.box"):
        segment_masks(_CropOnly(objects, boxed=False), rgb, np.ones((24, 32)), None)


def test_the_seg_buffer_goes_only_to_masks_that_take_it():
    from objm_robots.perception import segment_masks

    rgb, objects = _twins()
    got = []

    class WithSeg:
        def masks(self, rgb, depth=None, camera=None, *, seg=None):
            got.append(seg)
            return objects

    class WithoutSeg:
        def masks(self, rgb, depth=None, camera=None):
            return [m.astype(np.uint8) for m in objects]

    buffer = np.zeros((24, 32), int)
    assert len(segment_masks(WithSeg(), rgb, None, None, seg=buffer)) == 2 and got[0] is buffer
    out = segment_masks(WithoutSeg(), rgb, None, None, seg=buffer)
    assert all(m.dtype == bool for m in out) and [m.tolist() for m in out] == [m.tolist() for m in objects]


# --------------------------------------------------------------------------- episode: a failing matcher
@pytest.mark.slow
def test_an_episode_whose_matcher_fails_records_the_error_and_goes_on():
    """A matcher returning S of the wrong shape: ``matching.error`` names it, nothing is matched (no
    moves), every object is "matched to no goal", and the episode still finishes and is measured."""
    from objm_plugins.assigners import HungarianAssigner
    from objm_plugins.segmenters.sim_ground_truth import SimGroundTruthSegmenter
    from objm_robots.episode import run_episode
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    class WrongShape:
        prepared = []

        def prepare(self, crops):
            WrongShape.prepared.append(len(crops))

        def similarity(self, source, target, labels):
            return np.zeros((len(source), len(target) + 1))

    env = PandaEnv(image_size=(240, 180), shadows=False)
    try:
        record, art = run_episode(env, RearrangeTask(n_objects=2), SimGroundTruthSegmenter(), WrongShape(),
                                  HungarianAssigner(), seed=0, index=0, matcher_name="wrong_shape")
    finally:
        env.close()
    assert WrongShape.prepared == [4]  # [*source, *target], 2 + 2 crops
    m = record["matching"]
    assert m["error"] == ("matcher 'wrong_shape' returned a similarity of shape (2, 3) for problem 'rearrange:0/0'; "
                          "expected (2, 2) (targets × sources)")
    assert m["assignment"] == [-1, -1] and (m["correct"], m["valid"]) == (0, 2) and m["accuracy"] == 0.0
    assert record["moves"] == 0 and record["segments"]["goal"] == record["segments"]["current"] == 2
    assert [o["failure"] for o in record["objects"] if not o["success"]] == \
        ["matched to no goal"] * (2 - record["objects_in_place"])
    assert art.assignment == [-1, -1] and art.correct == [False, False]
