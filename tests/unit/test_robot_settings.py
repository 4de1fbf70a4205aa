"""The robot's config: grouped Panda settings equal to conf/robot, the ``scene`` group checked
against the task's signature, and a backend contract that tasks use without a simulator client."""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path

import pytest

from objm.errors import ConfigError
from objm.io.strict_yaml import load_yaml

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ROOT / "robots" / "objm_robots"


def _panda_yaml() -> dict:
    data = load_yaml(ROOT / "conf" / "robot" / "pybullet_panda.yaml")
    assert data.pop("_name_") == "pybullet_panda"
    return data


def test_robot_yaml_equals_the_constructor_defaults_and_the_settings_groups():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.settings import PandaSettings

    data = _panda_yaml()
    params = inspect.signature(PandaEnv).parameters
    flat = PandaSettings().flat()
    assert list(data) == list(params)  # one YAML line per keyword, in order
    assert set(flat) == set(params)  # every keyword belongs to exactly one group
    for key, value in data.items():
        if key == "device":  # ${device}: the run's device knob; the constructor's default is None
            assert value == "${device}" and params[key].default is None and flat[key] is None
            continue
        default = params[key].default
        plain = list(default) if isinstance(default, tuple) else default
        assert value == plain, key
        assert flat[key] == default, key


def test_each_yaml_line_names_its_settings_group():
    from objm_robots.panda import settings as S

    group_of = {f.name: g for g, k in S._GROUPS.items() for f in dataclasses.fields(k)}
    text = (ROOT / "conf" / "robot" / "pybullet_panda.yaml").read_text()
    for line in text.splitlines():
        m = re.match(r"^(\w+): .*\[(\w+)\]$", line)
        if line.startswith(("#", "_name_")):
            continue
        assert m and group_of[m.group(1)] == m.group(2), line


def test_flat_settings_fall_into_groups_and_round_trip():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.settings import PandaSettings

    s = PandaSettings.from_flat(image_size=[240, 180], shadows=False, safe_height=0.3, object_mass=0.2)
    assert s.camera.image_size == (240, 180) and s.camera.shadows is False
    assert s.motion.safe_height == 0.3 and s.physics.object_mass == 0.2
    assert s.gripper.gripper_force == 40.0 and s.grasp.grasp == "antipodal"
    assert PandaSettings.from_flat(**s.flat()) == s
    env = PandaEnv.from_settings(s)
    assert env.settings == s and env.image_size == (240, 180) and env.time_step == 1 / 240
    assert PandaEnv(image_size=(240, 180), shadows=False, safe_height=0.3, object_mass=0.2).settings == s


@pytest.mark.parametrize("kwargs, message", [
    ({"fov": 0}, r"robot.fov=0 must be a positive number"),
    ({"image_size": [10, 10]}, r"robot.image_size=\[10, 10\] must be \[width, height\]"),
    ({"reach": [0.8, 0.2]}, r"robot.reach=\[0.8, 0.2\] must be \[near, far\]"),
    ({"renderer": "opengl"}, r"robot.renderer='opengl' is not valid; use one of: tiny, egl"),
    ({"grasp": "ggcnn"}, r"robot.grasp=ggcnn needs the network's weights: robot.ggcnn_weights=PATH"),
    ({"base": [0, 0]}, r"robot.base=\[0, 0\] must be \[x, y, z\]"),
])
def test_bad_settings_are_one_line_errors_naming_the_robot_key(kwargs, message):
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.settings import PandaSettings

    with pytest.raises(ConfigError, match=message):
        PandaEnv(**kwargs)
    with pytest.raises(ConfigError, match=message):
        PandaSettings.from_flat(**kwargs)
    with pytest.raises(ConfigError, match=r"unknown robot setting\(s\) \['fovv'\]"):
        PandaSettings.from_flat(fovv=30.0)


# ---------------------------------------------------------------------------- the scene group
def test_scene_group_equals_the_task_signature():
    from objm_robots.runner import scene_keys
    from objm_robots.tasks.rearrange import TASK_KEYS, RearrangeTask

    data = load_yaml(ROOT / "conf" / "scene" / "tabletop.yaml")
    params = inspect.signature(RearrangeTask).parameters
    # The task group (conf/task/rearrange.yaml) holds the rest: tests/unit/test_rearrange_open_world.py.
    assert list(data) == scene_keys() == [k for k in params if k not in ("success_cm", *TASK_KEYS)]
    assert all(data[k] == params[k].default for k in data)
    rearrange = load_yaml(ROOT / "conf" / "rearrange.yaml")
    assert {"scene": "tabletop"} in rearrange["defaults"] and "scene" not in rearrange


@pytest.mark.parametrize("overrides, message", [
    (["+scene.n_object=3"], r"unknown scene setting 'n_object'; did you mean 'n_objects'\? Available: n_objects, "),
    (["scene.gap=abc"], r"scene 'tabletop': parameter gap expects float, got 'abc' \(default scene.gap=0.05\)"),
    (["scene.occlusion=often"], r"scene.occlusion='often' must be a probability between 0 and 1"),
    (["scene.setting=sideways"], r"scene.setting='sideways' is not valid"),
])
def test_scene_settings_are_checked_against_the_task(overrides, message):
    from objm.config.compose import compose
    from objm_robots.runner import build_task

    with pytest.raises(ConfigError, match=message):
        build_task(compose("rearrange", overrides))


def test_scene_overrides_reach_the_task():
    from objm.config.compose import compose
    from objm_robots.runner import build_task

    task = build_task(compose("rearrange", ["scene.n_objects=[2,5]", "scene.setting=cross_instance",
                                            "scene.gap=0.04", "success_cm=2.5"]))
    assert task.n_range == (2, 5) and task.setting == "cross_instance"
    assert task.table.gap == 0.04 and task.success_m == 0.025


# ---------------------------------------------------------------------------- the backend contract
def test_only_the_backend_and_the_world_touch_the_simulator():
    # Tasks, policy, episode and runner ask the backend (objm.protocols.RobotBackend): no pybullet
    # import, no client id, no reach into the Panda's parts.
    inside = {ROBOTS / "panda", ROBOTS / "world"}
    for path in sorted(ROBOTS.rglob("*.py")):
        if path.parent in inside:
            continue
        code = "\n".join(line.split("#")[0] for line in path.read_text().splitlines())
        assert not re.search(r"^\s*(import|from) pybullet", code, re.M), path
        assert not re.search(r"\benv\.(client|world|gripper|motion|arm|render|activate|grasp_failure)\b", code), path


def test_the_panda_satisfies_the_backend_contract_before_and_after_reset():
    from objm.protocols import RobotBackend
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=(64, 48), shadows=False)
    assert isinstance(env, RobotBackend) and env.table is None and env.camera is None
    task = RearrangeTask(n_objects=2)
    try:
        env.reset(task.catalogue, task.table)
        assert isinstance(env, RobotBackend) and env.table is task.table and env.failure is None
        assert env.video_fps == pytest.approx(2.5)  # a frame every 96 steps of 1/240 s
    finally:
        env.close()


# ---------------------------------------------------------------------------- speed settings (issue 17, goal 6)
@pytest.mark.parametrize("kwargs, message", [
    ({"solver_iterations": 0}, r"robot.solver_iterations=0 must be a positive integer \(objm's earlier default: "
                               r"robot.solver_iterations=100\)"),
    ({"solver_iterations": 2.5}, r"robot.solver_iterations=2.5 must be a positive integer"),
    ({"solver_residual_threshold": -1.0}, r"robot.solver_residual_threshold=-1.0 must be a number >= 0 \(objm's "
                                          r"earlier behaviour: robot.solver_residual_threshold=1e-7\)"),
    ({"solver_residual_threshold": "small"}, r"robot.solver_residual_threshold='small' must be a number >= 0"),
    ({"sleeping": "yes"}, r"robot.sleeping='yes' must be true or false"),
    ({"ik_half_turns": "one"}, r"robot.ik_half_turns='one' is not valid; use one of: nearer, both"),
    ({"ik_waypoint_restarts": 0}, r"robot.ik_waypoint_restarts=0 must be an integer from 1 to 12 \(12: objm's "
                                  r"earlier behaviour\)"),
    ({"ik_waypoint_restarts": 13}, r"robot.ik_waypoint_restarts=13 must be an integer from 1 to 12"),
    ({"ik_waypoint_restarts": True}, r"robot.ik_waypoint_restarts=True must be an integer from 1 to 12"),
])
def test_bad_speed_settings_are_one_line_errors_naming_the_robot_key(kwargs, message):
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.settings import PandaSettings

    with pytest.raises(ConfigError, match=message) as info:
        PandaSettings.from_flat(**kwargs)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match=message):
        PandaEnv(**kwargs)


def test_the_speed_settings_default_to_the_fast_ones_and_the_earlier_ones_stay_reachable():
    from objm_robots.panda.settings import EARLIER_SPEED_SETTINGS, PandaSettings

    now = PandaSettings()
    assert (now.physics.solver_iterations, now.physics.solver_residual_threshold, now.physics.sleeping) == \
        (100, 1e-4, True)
    assert (now.motion.ik_half_turns, now.motion.ik_waypoint_restarts) == ("nearer", 2)
    before = PandaSettings.from_flat(**EARLIER_SPEED_SETTINGS)
    assert (before.physics.solver_iterations, before.physics.solver_residual_threshold, before.physics.sleeping,
            before.motion.ik_half_turns, before.motion.ik_waypoint_restarts) == (100, 1e-7, False, "both", 12)
    # Each earlier value differs from today's default (else it would not belong in the list), and
    # nothing but these keys differs between the two.
    flat_now, flat_before = now.flat(), before.flat()
    assert {k for k in flat_now if flat_now[k] != flat_before[k]} == set(EARLIER_SPEED_SETTINGS)


def test_the_earlier_speed_settings_are_command_line_overrides():
    from objm.config.compose import compose

    from objm_robots.panda.settings import EARLIER_SPEED_SETTINGS, PandaSettings

    overrides = [f"robot.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in EARLIER_SPEED_SETTINGS.items()]
    robot = dict(compose("rearrange", overrides).robot)
    assert robot.pop("_name_") == "pybullet_panda"
    robot["device"] = None  # ${device}: the run's device knob
    settings = PandaSettings.from_flat(**robot)
    assert {k: settings.flat()[k] for k in EARLIER_SPEED_SETTINGS} == EARLIER_SPEED_SETTINGS
