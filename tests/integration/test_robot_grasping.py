"""Top-down antipodal grasps: the geometry on synthetic depth, and real grasps in PyBullet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from objm_robots.grasping import antipodal_grasp
from objm_robots.panda.gripper import MAX_WIDTH
from objm_robots.world import Camera


def _camera() -> Camera:
    return Camera(width=200, height=200, fov_y=40.0, eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0),
                  up=(0.0, 1.0, 0.0), near=0.1, far=2.0)


def _box_scene(boxes):
    """Depth and masks of boxes (cx, cy, length, width, height, yaw) on a table at z = 0, seen from above."""
    cam = _camera()
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    depth = np.full((cam.height, cam.width), 1.0)
    masks = []
    for cx, cy, length, width, height, yaw in boxes:
        top = cam.pixel_to_world(u, v, np.full(u.shape, 1.0 - height))
        dx, dy = top[..., 0] - cx, top[..., 1] - cy
        a = dx * math.cos(yaw) + dy * math.sin(yaw)
        b = -dx * math.sin(yaw) + dy * math.cos(yaw)
        inside = (np.abs(a) <= length / 2) & (np.abs(b) <= width / 2)
        depth[inside] = np.minimum(depth[inside], 1.0 - height)
        masks.append(inside)
    return cam, depth.astype(np.float32), masks


def _half_turn_equal(a: float, b: float, tol: float) -> bool:
    d = (a - b + math.pi / 2) % math.pi - math.pi / 2
    return abs(d) <= tol


@pytest.mark.parametrize("yaw", [0.0, 0.7, -1.2])
def test_grasp_closes_across_the_narrow_side_at_the_centre(yaw):
    cam, depth, (mask,) = _box_scene([(0.05, -0.03, 0.12, 0.04, 0.03, yaw)])
    g = antipodal_grasp(depth, mask, cam, table_z=0.0, max_width=MAX_WIDTH)
    assert g is not None and g.clear
    # The fingers close along the box's width (perpendicular to its length) ...
    assert _half_turn_equal(g.yaw, yaw + math.pi / 2, math.radians(4))
    assert _half_turn_equal(g.axis_yaw, yaw, math.radians(4))
    # ... opened a margin wider than it is across, centred on it, half-way down.
    assert g.width == pytest.approx(0.04, abs=0.006)
    assert g.opening == pytest.approx(g.width + 0.02, abs=1e-6)
    assert g.position[:2] == pytest.approx((0.05, -0.03), abs=0.004)
    assert g.height == pytest.approx(0.03, abs=0.002)
    assert 0.011 < g.position[2] < 0.03  # above the table by the finger tips, below the top
    assert g.elongation > 2


def test_object_wider_than_the_gripper_every_way_has_no_grasp():
    cam, depth, (mask,) = _box_scene([(0.0, 0.0, 0.1, 0.09, 0.04, 0.3)])
    assert antipodal_grasp(depth, mask, cam, table_z=0.0, max_width=MAX_WIDTH) is None


def test_square_object_wider_than_the_opening_margin_is_still_grasped():
    cam, depth, (mask,) = _box_scene([(0.0, 0.0, 0.07, 0.07, 0.04, 0.0)])
    g = antipodal_grasp(depth, mask, cam, table_z=0.0, max_width=MAX_WIDTH)
    assert g is not None and g.opening == pytest.approx(MAX_WIDTH)


def test_the_gripper_width_is_an_argument_of_the_planner():
    # The 7 cm square box: a 6 cm gripper cannot close on it (7 > 6 - 0.4); a 10 cm one opens
    # a 1 cm margin either side (7 + 2 = 9 cm) instead of its widest.
    cam, depth, (mask,) = _box_scene([(0.0, 0.0, 0.07, 0.07, 0.04, 0.0)])
    assert antipodal_grasp(depth, mask, cam, table_z=0.0, max_width=0.06) is None
    g = antipodal_grasp(depth, mask, cam, table_z=0.0, max_width=0.10)
    assert g is not None and g.opening == pytest.approx(g.width + 0.02) and g.width == pytest.approx(0.07, abs=0.006)
    with pytest.raises(TypeError, match="max_width"):
        antipodal_grasp(depth, mask, cam, table_z=0.0)  # no hidden default from a robot backend


def test_grasping_imports_no_robot_backend():
    """The planners take the width as an argument: no module of the package imports objm_robots.panda."""
    import ast
    from pathlib import Path

    import objm_robots.grasping as pkg

    folder = Path(pkg.__file__).parent
    assert {p.name for p in folder.glob("*.py")} == {"__init__.py", "antipodal.py", "base.py", "ggcnn.py"}
    for path in folder.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.startswith("objm_robots.panda") for n in names), (path.name, names)


def test_neighbour_in_the_finger_footprint_turns_the_grasp():
    # A tall neighbour right beside the long side: closing across the width would put a finger on it.
    cam, depth, masks = _box_scene([(0.0, 0.0, 0.07, 0.045, 0.03, 0.0), (0.0, 0.055, 0.1, 0.03, 0.08, 0.0)])
    g = antipodal_grasp(depth, masks[0], cam, table_z=0.0, max_width=MAX_WIDTH)
    assert g is not None and g.clear
    assert not _half_turn_equal(g.yaw, math.pi / 2, math.radians(10))


def test_table_height_is_measured_around_the_mask_when_not_given():
    cam, depth, (mask,) = _box_scene([(0.0, 0.0, 0.08, 0.04, 0.05, 0.2)])
    g = antipodal_grasp(depth, mask, cam, max_width=MAX_WIDTH)
    assert g is not None and g.height == pytest.approx(0.05, abs=0.003)


# --------------------------------------------------------------------------- in PyBullet
@pytest.fixture(scope="module")
def panda():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=(240, 180), shadows=False)
    task = RearrangeTask(n_objects=1)
    yield env, task
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("instance", ["cube/blue", "duck/yellow", "football/orange", "mug/red",
                                      "wooden_block/natural", "bunny/green"])
def test_pick_and_place_single_objects(panda, instance):
    """Grasp each object from the overhead depth image, carry it 25 cm and put it down there."""
    from objm_robots.panda.pose import body_centre, centre_offset
    from objm_robots.world import Slot
    from objm_robots.world.scene import SceneSpec, place

    env, task = panda
    world = env.reset(task.catalogue, task.table)
    fp = world.footprint(instance)
    spec = SceneSpec(objects=(place(instance, fp, Slot(0.12, 0.06, 0.5, fp.half_extents),
                                    task.catalogue.instance(instance).rpy, world.table),))
    body = world.arrange(spec)[instance]
    env.activate([body])
    env.settle(0.5)
    offset = centre_offset(env.client, body)
    start = body_centre(env.client, body, offset)[0]
    obs = env.observe()
    g = antipodal_grasp(obs.depth, obs.seg == body, obs.camera, table_z=0.0, max_width=MAX_WIDTH)
    assert g is not None
    assert env.pick(g.position, g.yaw, g.opening), "the grasp missed"
    assert body_centre(env.client, body, offset)[0][2] > start[2] + 0.15  # lifted with the hand
    target = np.array([-0.1, -0.1])
    grasp_offset = np.array(g.position[:2]) - start[:2]
    x, y = target + grasp_offset
    assert env.place((x, y, g.position[2] + 0.008), g.yaw, g.opening)
    env.home()
    env.settle(0.5)
    end = body_centre(env.client, body, offset)[0]
    assert np.linalg.norm(end[:2] - target) < 0.02
    assert abs(end[2] - start[2]) < 0.01  # standing on the table again, not thrown about


# --------------------------------------------------------------------------- GG-CNN (user weights)
def test_ggcnn_grasps_from_a_state_dict_on_the_objects_mask(tmp_path):
    import torch
    from objm_robots.grasping.ggcnn import build_ggcnn
    from objm_robots.panda.env import PandaEnv

    torch.manual_seed(0)
    path = tmp_path / "ggcnn_statedict.pt"
    torch.save(build_ggcnn().state_dict(), path)  # untrained weights: only the loading and the geometry are tested
    env = PandaEnv(grasp="ggcnn", ggcnn_weights=str(path), device="cpu")
    cam, depth, (mask,) = _box_scene([(0.05, -0.03, 0.12, 0.04, 0.03, 0.4)])
    g = env.plan_grasp(depth, mask, cam, 0.0)
    assert g is not None
    u, v = np.round(cam.project(np.array(g.position))[0]).astype(int)
    assert mask[v, u]  # the grasp centre is on the object
    assert 0 < g.opening <= MAX_WIDTH and g.height == pytest.approx(0.03, abs=0.003)
    # The planner itself takes the gripper's width: a narrower gripper caps the opening there.
    from objm_robots.grasping.ggcnn import GGCNNGrasper

    narrow = GGCNNGrasper(path, device="cpu", max_width=0.01)(depth, mask, cam, 0.0)
    assert narrow is not None and narrow.opening == pytest.approx(0.01) and narrow.position == g.position


def test_ggcnn_without_usable_weights_fails_in_one_line(tmp_path):
    import torch
    from objm.errors import ConfigError
    from objm_robots.panda.env import PandaEnv

    with pytest.raises(ConfigError, match="needs the network's weights") as err:
        PandaEnv(grasp="ggcnn")
    assert err.value.exit_code == 2
    with pytest.raises(ConfigError, match=r"no file at .*missing\.pt.*ggcnn_weights="):
        PandaEnv(grasp="ggcnn", ggcnn_weights=str(tmp_path / "missing.pt"))
    torch.save(torch.nn.Linear(2, 2), tmp_path / "pickled.pt")  # a pickled module, not a state dict
    with pytest.raises(ConfigError, match="not a readable state dict"):
        PandaEnv(grasp="ggcnn", ggcnn_weights=str(tmp_path / "pickled.pt"))
    torch.save({"fc.weight": torch.zeros(2, 2)}, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="not a GG-CNN state dict"):
        PandaEnv(grasp="ggcnn", ggcnn_weights=str(tmp_path / "other.pt"))
