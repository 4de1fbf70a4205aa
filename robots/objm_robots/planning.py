"""The mask-based collision planner: which object to move where, in which order.

Pure functions on masks and positions (no simulator): every region is a mask in the
overhead image plus its world position. An object may be put on its goal only when no
*other* object stands in the goal's (slightly grown) region; otherwise that object
moves first. When every remaining move waits on another (a cycle, e.g. two objects
that swap places), one object of the cycle goes to a free *buffer* region first,
and later from there to its goal. An object that is out of the arm's reach, or whose
grasp failed too often, is skipped and reported, and so are the moves it blocks.

:func:`plan_moves` returns the whole sequence for the current state; a closed-loop
executor runs its first move, perceives again and plans anew.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import cv2
import numpy as np

__all__ = ["Region", "Move", "Plan", "plan_moves", "free_space", "find_buffer"]

XY = tuple[float, float]


@dataclass(frozen=True)
class Region:
    """Where an object is (or must go): a mask in the planning image and a world position.

    Attributes:
        mask: H×W bool.
        xy: world (x, y) of its centre (metres).
    """

    mask: np.ndarray
    xy: XY


@dataclass(frozen=True)
class Move:
    """One pick-and-place.

    Attributes:
        obj: index of the object moved (into ``objects``).
        goal: index of the goal it is put on, or ``None`` for a buffer.
        xy: world (x, y) the object's centre is put at.
        pixel: (u, v) of that place in the planning image.
    """

    obj: int
    goal: int | None
    xy: XY
    pixel: tuple[int, int]

    @property
    def to_buffer(self) -> bool:
        """True for a move to a buffer region (breaking a cycle or clearing a goal)."""
        return self.goal is None


@dataclass
class Plan:
    """The moves, in order, and what cannot be done.

    Attributes:
        moves: pick-and-place moves in execution order.
        skipped: object index → why it is not put on its goal (unreachable, blocked, …).
        in_place: objects already on their goals (nothing to do).
    """

    moves: list[Move] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)
    in_place: list[int] = field(default_factory=list)


def plan_moves(
    objects: Sequence[Region],
    goals: Sequence[Region],
    assignment: Sequence[int],
    *,
    free: np.ndarray,
    pixel_to_xy: Callable[[float, float], XY],
    reachable: Callable[[XY], bool] | None = None,
    fixed: Sequence[int] = (),
    done: Sequence[int] = (),
    defer: Sequence[int] = (),
    in_place_m: float = 0.01,
    grow_px: int = 2,
    overlap_px: int = 3,
    max_moves: int | None = None,
) -> Plan:
    """Order the pick-and-place moves that put each matched object on its goal.

    Args:
        objects: current objects (index = source index).
        goals: goal regions (index = target index).
        assignment: per goal, the object index assigned to it, or -1.
        free: H×W bool, where objects may be put (the reachable table top).
        pixel_to_xy: planning-image pixel (u, v) → world (x, y) on the table.
        reachable: world (x, y) → whether the arm can pick or place there; None = everywhere.
        fixed: objects that cannot be moved (grasps failed too often).
        done: objects already put on their goals (not moved again).
        defer: objects moved after the others wherever the order allows (e.g. a grasp
            that a close neighbour blocks until that neighbour has gone).
        in_place_m: an object this close to its goal is already in place.
        grow_px: goal regions are grown by this many pixels before testing overlap.
        overlap_px: fewer overlapping pixels than this do not count as occupying.
        max_moves: stop after this many moves (default: 3 per object).

    Returns:
        The :class:`Plan`.
    """
    n = len(objects)
    target_of = {int(o): k for k, o in enumerate(assignment) if int(o) >= 0}
    occupancy = {i: objects[i].mask.astype(bool) for i in range(n)}
    grown = [_grow(g.mask, grow_px) for g in goals]
    plan = Plan()
    fixed_set = set(int(i) for i in fixed)
    settled = set(int(i) for i in done)
    later = set(int(i) for i in defer)
    pending: dict[int, int] = {}
    for obj, k in sorted(target_of.items()):
        if obj in settled:
            continue
        if math.dist(objects[obj].xy, goals[k].xy) <= in_place_m:
            plan.in_place.append(obj)
            settled.add(obj)
        elif obj in fixed_set:
            plan.skipped[obj] = "grasp failed too often"
        elif reachable is not None and not reachable(objects[obj].xy):
            plan.skipped[obj] = "out of reach (pick)"
            fixed_set.add(obj)
        elif reachable is not None and not reachable(goals[k].xy):
            plan.skipped[obj] = "out of reach (goal)"
        else:
            pending[obj] = k
    immovable = fixed_set | {o for o in plan.skipped if o not in pending}
    in_buffer: set[int] = set()
    limit = 3 * max(1, n) if max_moves is None else int(max_moves)

    def blockers(obj: int) -> list[int]:
        region = grown[pending[obj]]
        return [o for o, occ in occupancy.items() if o != obj and int((occ & region).sum()) >= overlap_px]

    while pending and len(plan.moves) < limit:
        ready = [o for o in sorted(pending, key=lambda o: (o in later, pending[o])) if not blockers(o)]
        if ready:
            obj = ready[0]
            k = pending.pop(obj)
            plan.moves.append(Move(obj, k, goals[k].xy, _mask_pixel(goals[k].mask)))
            occupancy[obj] = goals[k].mask.astype(bool)
            settled.add(obj)
            continue
        # Everything waits. Skip moves blocked by something that cannot move ...
        stuck = [o for o in pending if any(b in immovable or b in settled for b in blockers(o))]
        if stuck:
            for o in stuck:
                why = sorted(set(b for b in blockers(o) if b in immovable or b in settled))
                plan.skipped[o] = f"goal occupied by object(s) {why} that cannot move"
                pending.pop(o)
            continue
        # ... otherwise clear a goal by moving one of its occupants to a buffer: an
        # unmatched object first, else (a cycle) the pending object blocking the most.
        counts: dict[int, int] = {}
        for o in pending:
            for b in blockers(o):
                counts[b] = counts.get(b, 0) + 1
        candidates = [b for b in counts if b not in in_buffer]
        if not candidates:
            for o in list(pending):
                plan.skipped[o] = "cycle could not be broken (buffers exhausted)"
                pending.pop(o)
            break
        victim = min(candidates, key=lambda b: (b in pending, -counts[b], b))
        spot = find_buffer(occupancy[victim], free, [occupancy[o] for o in occupancy if o != victim]
                           + [grown[k] for k in pending.values()], reachable=reachable, pixel_to_xy=pixel_to_xy)
        if spot is None:
            for o in list(pending):
                if victim in blockers(o):
                    plan.skipped[o] = f"no free buffer space to clear its goal of object {victim}"
                    pending.pop(o)
            immovable.add(victim)
            continue
        (u, v), xy = spot
        plan.moves.append(Move(victim, None, xy, (u, v)))
        occupancy[victim] = _shift_to(occupancy[victim], u, v)
        in_buffer.add(victim)
    for o in pending:
        plan.skipped.setdefault(o, "move limit reached")
    return plan


def free_space(table: np.ndarray, occupied: Sequence[np.ndarray], margin_px: int = 4) -> np.ndarray:
    """Table pixels at least ``margin_px`` away from every occupied mask.

    Args:
        table: H×W bool, where objects may stand at all.
        occupied: masks to keep clear of.
        margin_px: clearance in pixels.

    Returns:
        H×W bool.
    """
    busy = np.zeros(table.shape, bool)
    for m in occupied:
        busy |= m.astype(bool)
    return table.astype(bool) & ~_grow(busy, margin_px)


def find_buffer(mask: np.ndarray, free: np.ndarray, occupied: Sequence[np.ndarray], *,
                pixel_to_xy: Callable[[float, float], XY], reachable: Callable[[XY], bool] | None = None,
                margin_px: int = 4) -> tuple[tuple[int, int], XY] | None:
    """A free spot where ``mask``'s object fits: the pixel farthest from everything.

    Args:
        mask: the object's current mask (its size decides the clearance needed).
        free: H×W bool, where objects may be put.
        occupied: masks of everything else (objects, and goals still to be filled).
        pixel_to_xy: pixel → world (x, y).
        reachable: world (x, y) → reachable; None = everywhere.
        margin_px: extra clearance in pixels.

    Returns:
        ``((u, v), (x, y))``, or ``None`` when nothing fits.
    """
    space = free_space(free, occupied, margin_px=0)
    # The clearance a spot needs: the object's radius about its centre, plus the margin.
    v, u = np.nonzero(mask)
    if len(u) == 0:
        return None
    radius = float(np.sqrt(((u - u.mean()) ** 2 + (v - v.mean()) ** 2).max())) + margin_px
    dist = cv2.distanceTransform(np.pad(space, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    order = np.argsort(-dist, axis=None, kind="stable")
    for idx in order[:2000]:
        vv, uu = np.unravel_index(int(idx), dist.shape)
        if dist[vv, uu] < radius:
            return None
        xy = pixel_to_xy(float(uu), float(vv))
        if reachable is None or reachable(xy):
            return (int(uu), int(vv)), xy
    return None


def _grow(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask.astype(bool)
    k = 2 * px + 1
    return cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)


def _mask_pixel(mask: np.ndarray) -> tuple[int, int]:
    v, u = np.nonzero(mask)
    return (int(round(u.mean())), int(round(v.mean()))) if len(u) else (0, 0)


def _shift_to(mask: np.ndarray, u: int, v: int) -> np.ndarray:
    """The mask translated so that its centroid lands on pixel (u, v)."""
    cu, cv_ = _mask_pixel(mask)
    m = np.float32([[1, 0, u - cu], [0, 1, v - cv_]])
    h, w = mask.shape
    return cv2.warpAffine(mask.astype(np.uint8), m, (w, h), flags=cv2.INTER_NEAREST).astype(bool)
