"""Issue 17, goal 6: the faster robot settings keep what they claim to keep.

- ``robot.ik_half_turns=nearer`` gives the joint targets of ``both`` (objm's earlier search) on
  real hand lines, with half the solves;
- ``robot.ik_waypoint_restarts`` below 12 reaches every waypoint (the hand follows the same line)
  and ends each line on nearly the earlier joints;
- ``robot.sleeping=true``: a resting object falls asleep, and ``settle_objects`` wakes a body
  re-posed while asleep (one left asleep would hang where it was put).

PyBullet's kinematic twin and a one-object scene: a few seconds each (marked slow). The settings'
validation is in ``test_robot_settings.py``. No timing is asserted (speed is measured by
``benchmarks/rearrange_speed.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow

# Hand lines as the primitives draw them: (start, goal, yaw0, yaw1, waypoints).
LINES = [
    ((0.10, 0.05, 0.25), (0.10, 0.05, 0.03), 0.4, 0.4, 11),  # descend onto an object
    ((0.10, 0.05, 0.03), (0.10, 0.05, 0.25), 0.4, 0.4, 11),  # lift
    ((0.10, 0.05, 0.25), (-0.12, -0.18, 0.25), 0.4, -0.9, 16),  # carry, turning the hand
    ((0.25, -0.20, 0.25), (0.02, 0.22, 0.25), 2.9, 1.8, 24),  # a long transit across the table
]


@pytest.fixture(scope="module")
def arm():
    from objm_robots.panda.robot import HOME, PandaArm
    from objm_robots.world.quiet_pybullet import pybullet as p

    cid = p.connect(p.DIRECT)
    panda = PandaArm(cid, (-0.52, 0.0, 0.0))
    yield panda, np.array(HOME)
    panda.close()
    p.disconnect(physicsClientId=cid)


def _line(arm, line, seed, **kwargs):
    from objm_robots.panda.motion import line_waypoints

    start, goal, yaw0, yaw1, n = line
    return line_waypoints(arm, np.array(start), np.array(goal), yaw0, yaw1, n, seed, **kwargs)


@pytest.fixture(scope="module")
def earlier(arm):
    """Per line: its seed (HOME for the first, then where the line before ended, as the arm would
    be) and its waypoints solved as objm did before (both half turns, 12 restarts each)."""
    panda, seed = arm
    out = []
    for line in LINES:
        qs, missed = _line(panda, line, seed, half_turns="both", restarts=12)
        assert missed is None
        out.append((line, seed, qs))
        seed = qs[-1]
    return out


def test_the_nearer_half_turn_gives_the_earlier_joint_targets(arm, earlier):
    panda, _ = arm
    for line, seed, old in earlier:
        new, missed = _line(panda, line, seed, half_turns="nearer", restarts=12)
        assert missed is None and len(new) == len(old) == line[4] + 1
        np.testing.assert_array_equal(np.array(new), np.array(old))


def test_the_nearer_half_turn_solves_one_half_turn_where_it_reaches(arm, monkeypatch):
    from objm_robots.panda.robot import PandaArm

    panda, home = arm
    calls = []
    solve = PandaArm._solve
    monkeypatch.setattr(PandaArm, "_solve", lambda self, *a: calls.append(a[1]) or solve(self, *a))
    line = LINES[0]
    _line(panda, line, home, half_turns="both")
    both = len(calls)
    calls.clear()
    _line(panda, line, home, half_turns="nearer")
    assert (both, len(calls)) == (2 * line[4], line[4])


def test_fewer_restarts_follow_the_same_hand_line_and_end_near_the_earlier_joints(arm, earlier):
    from objm_robots.panda.robot import GRASP_LINK, top_down
    from objm_robots.world.quiet_pybullet import pybullet as p

    panda, _ = arm
    for line, seed, old in earlier:
        new, missed = _line(panda, line, seed, half_turns="nearer", restarts=2)
        assert missed is None and len(new) == len(old)
        start, goal, yaw0, yaw1, n = line
        for i, q in enumerate(new[1:], start=1):
            # Forward kinematics on the twin: the grasp point is on the line and the hand points
            # down at the waypoint's yaw (either half turn), within IKResult.ok's tolerances.
            for j, a in enumerate(q):
                p.resetJointState(panda._ik_body, j, float(a), physicsClientId=panda._ik_client)
            state = p.getLinkState(panda._ik_body, GRASP_LINK, computeForwardKinematics=True,
                                   physicsClientId=panda._ik_client)
            target = np.array(start) + (np.array(goal) - np.array(start)) * i / n
            assert np.linalg.norm(np.array(state[4]) - target) < 3e-3, (line, i)
            yaw = yaw0 + (yaw1 - yaw0) * i / n
            miss = min(1 - abs(float(np.dot(state[5], top_down(y)))) for y in (yaw, yaw + np.pi))
            assert miss < 2e-3, (line, i)
        # Only the elbow (the null space) differs: at most 0.21 rad at the ends of the 42 lines of
        # a 6-object episode, 0.34 rad after this test's long transit across the table.
        assert np.abs(new[-1] - old[-1]).max() < 0.4, line


@pytest.fixture()
def one_object():
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask
    from objm_robots.world.scene import Slot

    def make(**kwargs):
        env = PandaEnv(image_size=(64, 48), shadows=False, **kwargs)
        task = RearrangeTask(n_objects=2)
        world = env.reset(task.catalogue, task.table)
        iid = "cube/blue"
        slot = Slot(0.1, 0.0, 0.0, world.footprint(iid).half_extents)
        body = world.arrange(world.scene([iid], [slot]))[iid]
        env.settle_objects([body], 0.5)
        made.append(env)
        return env, body

    made: list = []
    yield make
    for env in made:
        env.close()


def _lift_and_step(env, body, seconds):
    """Teleport the body 5 cm up (as a scene re-posing it does), step; its height above where it rested."""
    from objm_robots.world.quiet_pybullet import pybullet as p

    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=env.client)
    p.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] + 0.05], orn, physicsClientId=env.client)
    env.step(int(round(seconds / env.time_step)))
    return _height(env, body) - pos[2], pos[2]


def _height(env, body):
    from objm_robots.world.quiet_pybullet import pybullet as p

    return p.getBasePositionAndOrientation(body, physicsClientId=env.client)[0][2]


def test_a_resting_object_falls_asleep_and_settle_objects_wakes_it(one_object):
    from objm_robots.panda.settings import SLEEP_AFTER_S

    env, body = one_object(sleeping=True)
    env.step(int(round((SLEEP_AFTER_S + 1.0) / env.time_step)))  # still for longer than the timeout
    # Asleep: re-posed in the air, it hangs there while physics runs ...
    above, rest_z = _lift_and_step(env, body, 0.5)
    assert above == pytest.approx(0.05, abs=1e-6)
    # ... until settle_objects (what a scene's next arrangement calls) wakes it, and it falls back.
    env.settle_objects([body], 0.5)
    assert abs(_height(env, body) - rest_z) < 2e-3


def test_without_sleeping_a_resting_object_never_sleeps(one_object):
    from objm_robots.panda.settings import SLEEP_AFTER_S

    env, body = one_object(sleeping=False)
    env.step(int(round((SLEEP_AFTER_S + 1.0) / env.time_step)))
    above, _ = _lift_and_step(env, body, 0.5)
    assert abs(above) < 2e-3  # it fell straight back onto the table
