"""Perspective occlusion under an overhead camera: placing it, and measuring it.

A camera straight above the table at height ``C`` sees an object of height ``h`` as its
footprint together with its top, scaled by ``C / (C - h)`` about the camera's nadir (the
point of the table straight below the lens). A tall object therefore hides a strip of a
lower neighbour (height ``H``) standing radially outward, close behind it: with the tall
one's top edge at distance ``r`` from the nadir and a clearance ``g`` between the two,
the strip of the neighbour's top that is hidden is ``r · (h − H) / (C − h) − g`` wide
(plus the neighbour's side facing the nadir). From 1.2 m, with objects under 10 cm tall
inside a 27 cm disc, that is at most 1-1.5 cm: only a low object (a domino, a wooden
block) behind a flat-topped taller one loses a noticeable part (5-16 %), and no object
is ever buried.

- :func:`sample_occluded_slots`: a layout in which one object stands close behind a
  taller one (plain geometry, drawn from the generator alone, like
  :func:`~objm_robots.world.scene.sample_slots`).
- :func:`predicted_hidden_fraction`: the fraction of an object's top surface a neighbour
  hides, from the two objects' height maps (rays against collision shapes, no rendering).
- :func:`visible_fractions`: the measured fraction of each object's pixels that shows in
  a rendered image (rendering each object with the others out of the way).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

from objm.errors import DataError
from objm_robots.world.scene import HeightMap, Slot, Table, _corners, _overlap, sample_slots

__all__ = ["sample_occluded_slots", "predicted_hidden_fraction", "visible_fractions", "OCCLUDED_BELOW"]

#: An object counts as occluded when less than this fraction of its pixels is visible.
OCCLUDED_BELOW = 0.95
# Objects taken out of the way while another is rendered alone go this far below the table
# (beyond the overhead camera's far plane), one metre apart.
_AWAY_Z = -40.0


def predicted_hidden_fraction(front: Slot, front_map: HeightMap, back: Slot, back_map: HeightMap,
                              camera_height: float, nadir: tuple[float, float] = (0.0, 0.0),
                              samples: int = 16) -> float:
    """The fraction of ``back``'s top surface that ``front`` hides from the overhead camera.

    Every point of ``back``'s height map sends a ray to the camera; it is hidden where
    the ray passes below ``front``'s surface (``front``'s height map, posed in its slot).
    Pure geometry of the collision shapes, so it depends on nothing the renderer does.

    Args:
        front: the slot of the occluder (the taller object, nearer the nadir).
        front_map: its height map.
        back: the slot of the object behind it.
        back_map: its height map.
        camera_height: the camera's height above the table top (metres).
        nadir: (x, y) of the point straight below the camera.
        samples: points tested along each ray.

    Returns:
        Hidden / all of ``back``'s top-surface points, in [0, 1].
    """
    top = float(front_map.heights.max())
    iy, ix = np.nonzero(back_map.heights > 1e-3)
    if not len(iy):
        return 0.0
    z = back_map.heights[iy, ix]
    pts = _to_world(back, back_map.origin[0] + ix * back_map.step, back_map.origin[1] + iy * back_map.step)
    s_max = np.clip((top - z) / (camera_height - z), 0.0, None)  # past it the ray is above ``front``
    s = s_max[:, None] * np.linspace(0.0, 1.0, samples)[None, :]
    eye = np.asarray(nadir, dtype=np.float64)
    ray_xy = pts[:, None, :] + s[..., None] * (eye - pts)[:, None, :]
    ray_z = z[:, None] + s * (camera_height - z)[:, None]
    lx, ly = _to_local(front, ray_xy[..., 0], ray_xy[..., 1])
    blocked = (front_map.at(lx, ly) >= ray_z) & (s > 0)
    return float(blocked.any(axis=1).mean())


def sample_occluded_slots(
    rng: np.random.Generator,
    half_extents: Sequence[tuple[float, float]],
    height_maps: Sequence[HeightMap],
    table: Table,
    *,
    camera_height: float,
    near_gap: float = 0.003,
    min_hidden: float = 0.06,
    max_hidden: float = 0.6,
    min_step: float = 0.02,
    yaws: int = 24,
    nadir: tuple[float, float] = (0.0, 0.0),
    fill_gaps: Sequence[float] | None = None,
) -> tuple[list[Slot], tuple[int, int]] | None:
    """A layout in which one object stands close behind a taller one, partly hidden by it.

    Pairs (taller occluder, lower occluded) are tried in an order drawn from ``rng``,
    skipping those that could not hide ``min_hidden`` even at the rim of the placement
    disc. A pair stands on a random ray from the nadir, the occluder as far out as the
    disc allows with the other directly behind it, ``near_gap`` from it and its narrow
    side towards the nadir (so that the hidden strip is a larger part of it); ``yaws``
    turns of the occluder (a jittered grid: what an irregular object hides depends on
    which of its sides faces the other) are tried, and one of those that hide between
    ``min_hidden`` and ``max_hidden`` of the other's top surface
    (:func:`predicted_hidden_fraction`, from the objects' height maps) is drawn. The
    remaining objects then fill the table as :func:`~objm_robots.world.scene.sample_slots`
    does, keeping ``table.gap`` (or the first of ``fill_gaps`` that fits) from everything.
    Everything is drawn from ``rng``, so the result depends only on its state.

    Args:
        rng: the generator.
        half_extents: (hx, hy) of each object's footprint at yaw 0.
        height_maps: each object's :class:`~objm_robots.world.scene.HeightMap` (upright, yaw 0).
        table: the table (placement radius, gap between the other objects).
        camera_height: the overhead camera's height above the table top (metres).
        near_gap: clearance between the occluder's and the occluded's footprints (metres; > 0,
            so that they never touch).
        min_hidden: least predicted hidden fraction of the occluded object's top surface.
        max_hidden: most of it (the object stays partly visible).
        min_step: the occluder is at least this much taller (metres).
        yaws: turns of the occluder tried per pair.
        nadir: (x, y) of the point straight below the camera.
        fill_gaps: clearances tried in turn for the other objects when they do not fit
            (default: ``table.gap`` only).

    Returns:
        ``(slots, (occluder, occluded))`` with one slot per object in the order of
        ``half_extents``, or ``None`` where no such layout fits (the caller then draws an
        ordinary one).
    """
    n = len(half_extents)
    heights = [float(m.heights.max()) for m in height_maps]
    radius = table.placement_radius

    def could(t: int, s: int) -> bool:
        # Upper bound: the occluder's top edge at the rim hides r·Δh/(C − h) beyond it.
        strip = radius * (heights[t] - heights[s]) / (camera_height - heights[t]) - near_gap
        return heights[t] - heights[s] >= min_step and strip >= min_hidden * 2 * min(half_extents[s])

    pairs = [(t, s) for t in range(n) for s in range(n) if t != s and could(t, s)]
    centre = np.asarray(nadir, dtype=np.float64)
    for k in rng.permutation(len(pairs)) if pairs else []:
        t, s = pairs[int(k)]
        ext_t, ext_s = tuple(half_extents[t]), tuple(half_extents[s])
        phi = float(rng.uniform(-math.pi, math.pi))
        u = np.array([math.cos(phi), math.sin(phi)])
        # Narrow side towards the nadir (the slot's x axis radial if hx is the smaller), give or take.
        narrow = phi + (0.0 if ext_s[0] <= ext_s[1] else math.pi / 2)
        turns = (np.arange(yaws) + rng.uniform(-0.15, 0.15, size=yaws)) * (2 * math.pi / yaws)
        tilts = rng.uniform(-0.1, 0.1, size=yaws)
        fracs = rng.uniform(0.95, 1.0, size=yaws)
        found = []
        for turn, tilt, frac in zip(turns, tilts, fracs):
            yaw_t, yaw_s = phi + float(turn), narrow + float(tilt)
            d = _contact_distance(ext_t, yaw_t, ext_s, yaw_s, u, near_gap)

            def pair_at(r: float) -> tuple[Slot, Slot]:
                a, b = centre + r * u, centre + (r + d) * u
                return (Slot(float(a[0]), float(a[1]), yaw_t, ext_t), Slot(float(b[0]), float(b[1]), yaw_s, ext_s))

            r_max = _largest(lambda r: all(_inside(q, radius) for q in pair_at(r)), radius)
            if r_max is None:
                continue
            front, back = pair_at(float(frac) * r_max)
            hidden = predicted_hidden_fraction(front, height_maps[t], back, height_maps[s], camera_height, nadir)
            if min_hidden <= hidden <= max_hidden:
                found.append((front, back))
        if not found:
            continue
        front, back = found[int(rng.integers(len(found)))]
        for gap in fill_gaps or (table.gap,):
            try:
                slots = sample_slots(rng, half_extents, dataclasses.replace(table, gap=gap), fixed={t: front, s: back})
            except DataError:
                continue
            return slots, (t, s)
        return None  # the table is too full for the others: another pair would not help
    return None


def visible_fractions(client: int, bodies: Sequence[int], seg: np.ndarray,
                      render_seg: Callable[[], np.ndarray]) -> list[float]:
    """The fraction of each object's pixels that shows in an image (1.0 = unoccluded).

    Each object is rendered alone (the other objects moved out of sight) and its pixels
    in ``seg`` are divided by its pixels alone. The simulation's state is saved first and
    restored after every render (``p.saveState`` / ``p.restoreState``: poses, velocities
    and contact caches, bit for bit), with no physics step in between, so the simulation
    goes on exactly as if nothing had been measured. The robot and the table stay, so
    only occlusion by other objects counts.

    Args:
        client: the pybullet client.
        bodies: body ids of the objects.
        seg: the image's seg buffer (body ids).
        render_seg: renders the same camera and returns its seg buffer (body ids).

    Returns:
        One fraction per body, in [0, 1]; 0.0 for an object the camera does not see at all.
    """
    state = p.saveState(physicsClientId=client)
    out = []
    try:
        for body in bodies:
            p.restoreState(stateId=state, physicsClientId=client)
            for j, other in enumerate(bodies):
                if other != body:
                    p.resetBasePositionAndOrientation(other, [float(j), 100.0, _AWAY_Z], [0, 0, 0, 1],
                                                      physicsClientId=client)
            alone = int((render_seg() == body).sum())
            out.append(min(1.0, int((seg == body).sum()) / alone) if alone else 0.0)
    finally:
        p.restoreState(stateId=state, physicsClientId=client)
        p.removeState(state, physicsClientId=client)
    return out


# ------------------------------------------------------------------ geometry
def _contact_distance(ext_a: tuple[float, float], yaw_a: float, ext_b: tuple[float, float], yaw_b: float,
                      u: np.ndarray, gap: float) -> float:
    """Least distance along ``u`` at which box b keeps ``gap`` from box a (bisection)."""
    a = Slot(0.0, 0.0, yaw_a, tuple(ext_a))
    lo, hi = 0.0, math.hypot(*ext_a) + math.hypot(*ext_b) + gap + 1e-6
    for _ in range(40):
        mid = (lo + hi) / 2
        if _overlap(a, Slot(float(mid * u[0]), float(mid * u[1]), yaw_b, tuple(ext_b)), gap):
            lo = mid
        else:
            hi = mid
    return hi + 1e-5


def _inside(slot: Slot, radius: float) -> bool:
    """Whether a slot's footprint lies entirely inside the placement disc."""
    return bool(np.hypot(*_corners(slot, 0.0).T).max() <= radius)


def _largest(ok: Callable[[float], bool], high: float) -> float | None:
    """The largest r in [0, high] with ``ok(r)`` (``ok`` true on an interval from 0), or ``None``."""
    if not ok(0.0):
        return None
    lo = 0.0
    for _ in range(30):
        mid = (lo + high) / 2
        lo, high = (mid, high) if ok(mid) else (lo, mid)
    return lo


def _to_world(slot: Slot, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Footprint-frame points (yaw 0) of an object standing in ``slot`` → world (x, y), (n, 2)."""
    c, si = math.cos(slot.yaw), math.sin(slot.yaw)
    return np.stack([slot.x + c * x - si * y, slot.y + si * x + c * y], axis=-1)


def _to_local(slot: Slot, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) → the footprint frame (yaw 0) of an object standing in ``slot``."""
    c, si = math.cos(slot.yaw), math.sin(slot.yaw)
    dx, dy = x - slot.x, y - slot.y
    return c * dx + si * dy, -si * dx + c * dy
