"""The mask-based collision planner on synthetic masks (no simulator): order, cycles, reach."""

from __future__ import annotations

import numpy as np
import pytest

from objm_robots.planning import Region, find_buffer, free_space, plan_moves

H = W = 100
PX = 0.01  # metres per pixel of the synthetic planning image


def to_xy(u: float, v: float) -> tuple[float, float]:
    return (u * PX, v * PX)


def disc(u: int, v: int, r: int = 6) -> np.ndarray:
    vv, uu = np.mgrid[0:H, 0:W]
    return (uu - u) ** 2 + (vv - v) ** 2 <= r * r


def region(u: int, v: int, r: int = 6) -> Region:
    return Region(disc(u, v, r), to_xy(u, v))


FREE = np.ones((H, W), bool)


def plan(objects, goals, assignment, **kw):
    return plan_moves(objects, goals, assignment, free=kw.pop("free", FREE), pixel_to_xy=to_xy, **kw)


def test_free_goals_are_filled_in_goal_order():
    objects = [region(20, 20), region(20, 80)]
    goals = [region(80, 80), region(80, 20)]
    p = plan(objects, goals, [1, 0])  # goal 0 takes object 1, goal 1 takes object 0
    assert [(m.obj, m.goal) for m in p.moves] == [(1, 0), (0, 1)]
    assert p.moves[0].xy == pytest.approx(to_xy(80, 80))
    assert not p.skipped and not p.in_place


def test_occupied_goal_waits_for_its_occupant_to_leave():
    # Object 0's goal is where object 1 stands; object 1's goal is free.
    objects = [region(20, 50), region(50, 50)]
    goals = [region(50, 50), region(80, 50)]
    p = plan(objects, goals, [0, 1])
    assert [(m.obj, m.goal) for m in p.moves] == [(1, 1), (0, 0)]
    assert not any(m.to_buffer for m in p.moves)


def test_chain_of_occupied_goals_is_ordered_back_to_front():
    # 0 -> where 1 is, 1 -> where 2 is, 2 -> a free place: 2 first, then 1, then 0.
    objects = [region(15, 50), region(40, 50), region(65, 50)]
    goals = [region(40, 50), region(65, 50), region(90, 50)]
    p = plan(objects, goals, [0, 1, 2])
    assert [m.obj for m in p.moves] == [2, 1, 0]


def test_two_object_swap_breaks_the_cycle_through_a_buffer():
    a, b = region(30, 50), region(70, 50)
    p = plan([a, b], [region(70, 50), region(30, 50)], [0, 1])
    assert len(p.moves) == 3, p.moves
    first, second, third = p.moves
    assert first.to_buffer and first.obj in (0, 1)
    assert (second.obj, third.obj) == (1 - first.obj, first.obj)
    assert second.goal == 1 - first.obj and third.goal == first.obj
    # The buffer is clear of both objects and both goals.
    u, v = first.pixel
    assert not disc(30, 50, 12)[v, u] and not disc(70, 50, 12)[v, u]
    assert not p.skipped


def test_three_object_cycle_needs_one_buffer_move():
    spots = [(20, 50), (50, 20), (80, 50)]
    objects = [region(*s) for s in spots]
    goals = [region(*spots[(k + 1) % 3]) for k in range(3)]  # each to the next one's place
    p = plan(objects, goals, [0, 1, 2])
    assert sum(m.to_buffer for m in p.moves) == 1
    assert len(p.moves) == 4
    assert sorted(m.obj for m in p.moves if not m.to_buffer) == [0, 1, 2]


def test_unreachable_goal_is_skipped_and_reported():
    objects = [region(20, 20), region(20, 80)]
    goals = [region(90, 90), region(60, 20)]

    def reachable(xy):
        return xy[0] < 0.85  # the far corner is out of the arm's reach

    p = plan(objects, goals, [0, 1], reachable=reachable)
    assert [(m.obj, m.goal) for m in p.moves] == [(1, 1)]
    assert p.skipped == {0: "out of reach (goal)"}


def test_unreachable_object_is_skipped_and_blocks_the_goal_it_stands_on():
    # Object 1 cannot be picked (its centre is out of reach) and stands over object 0's goal.
    objects = [region(20, 50), region(88, 50, 10)]
    goals = [region(78, 50), region(50, 50)]
    p = plan(objects, goals, [0, 1], reachable=lambda xy: xy[0] < 0.85)
    assert p.moves == []
    assert p.skipped[1] == "out of reach (pick)"
    assert "cannot move" in p.skipped[0]


def test_object_already_on_its_goal_is_not_moved():
    objects = [region(30, 30), region(60, 60)]
    goals = [region(30, 30), region(80, 20)]
    p = plan(objects, goals, [0, 1])
    assert p.in_place == [0]
    assert [m.obj for m in p.moves] == [1]


def test_unmatched_object_on_a_goal_is_cleared_to_a_buffer():
    # Object 1 has no goal (assignment does not name it) but stands on goal 0.
    objects = [region(20, 50), region(60, 50)]
    goals = [region(60, 50)]
    p = plan(objects, goals, [0])
    assert [(m.obj, m.to_buffer) for m in p.moves] == [(1, True), (0, False)]


def test_fixed_object_is_reported_and_done_objects_stay():
    objects = [region(20, 20), region(50, 50), region(80, 80)]
    goals = [region(20, 80), region(80, 20), region(50, 80)]
    p = plan(objects, goals, [0, 1, 2], fixed=[0], done=[2])
    assert p.skipped == {0: "grasp failed too often"}
    assert [m.obj for m in p.moves] == [1]


def test_cycle_without_buffer_space_is_skipped():
    a, b = region(30, 50), region(70, 50)
    free = np.zeros((H, W), bool)  # nowhere to put anything down
    p = plan([a, b], [region(70, 50), region(30, 50)], [0, 1], free=free)
    assert p.moves == []
    assert set(p.skipped) == {0, 1}
    assert all("buffer" in why for why in p.skipped.values())


def test_free_space_and_buffer_keep_their_distance():
    occupied = [disc(50, 50, 20)]
    space = free_space(FREE, occupied, margin_px=5)
    assert not space[50, 50] and not space[50, 74] and space[50, 80]
    (u, v), xy = find_buffer(disc(10, 10, 5), FREE, occupied, pixel_to_xy=to_xy)
    assert (u - 50) ** 2 + (v - 50) ** 2 > 25 ** 2  # far from the occupied disc
    assert xy == pytest.approx(to_xy(u, v))
    # Too big to fit anywhere: no buffer.
    assert find_buffer(disc(50, 50, 45), FREE, occupied, pixel_to_xy=to_xy) is None
