"""Which APC image pairs make a problem, per difficulty (the paper's settings).

Goodwin et al. (ICRA 2022) define, on the APC 2016 "Shelf & Tote" data:

- easy: the same scene, close views;
- medium: the same scene, maximally dissimilar (diagonally opposite) views;
- hard: different scenes of the same setting (shelf–shelf or tote–tote), every pair
  with at least one valid match;
- hardest: a shelf scene against a tote scene;

and remove pairs where both scenes hold a single object. A valid match is the same
object present in both images. Here that is made exact:

- *Views* are decided from the camera poses of ``cam.info.txt``, not frame numbers:
  the tote's 18 views are six sweeps of three, so frames ``i`` and ``i+1`` can be
  half a metre apart (``data/sample/calibration/tote/cam.poses.txt``).
  Close views: camera centres at most ``close_ratio`` × the nearer of the two views'
  nearest-view spacing apart, and optical axes at most ``close_max_angle`` degrees
  apart (on the shelf's 3×5 grid these are exactly its 22 grid neighbours).
  Opposite views: the ``opposite_count`` disjoint frame pairs of largest camera-centre
  distance, chosen greedily (on the shelf grid: the two diagonals, corner to corner).
  A scene without poses falls back on capture order: consecutive frames (easy), the
  first and the last frame (medium).
- *Present* means visible: at least ``min_area`` mask pixels in that frame. Every pair
  of every difficulty has at least one object visible in both images (a pair without
  one scores nothing).
- *Single object* counts the distinct objects a scene's ``cam.info.txt`` lists.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from objm_datasets.apc.format import ApcScene

__all__ = ["Candidate", "close_view_pairs", "opposite_view_pairs", "visible_sets", "candidates",
           "valid_frame_pairs", "DIFFICULTIES"]

DIFFICULTIES = ("easy", "medium", "hard", "hardest")

Visible = dict[str, dict[int, frozenset[str]]]


@dataclass(frozen=True)
class Candidate:
    """One candidate pair of images (or of scenes, whose frames are drawn per problem).

    Attributes:
        first: scene id (the earlier of the two in sorted order; the problem draws which is source).
        second: scene id (equal to ``first`` for easy and medium).
        frames: ``(frame of first, frame of second)`` for easy and medium; ``None`` for
            hard and hardest, where each problem draws one of :func:`valid_frame_pairs`.
    """

    first: str
    second: str
    frames: tuple[int, int] | None = None


def _distances(centres: np.ndarray) -> np.ndarray:
    return np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)


def close_view_pairs(centres: np.ndarray, axes: np.ndarray, *, ratio: float = 1.5,
                     max_angle: float = 25.0) -> list[tuple[int, int]]:
    """Pairs of neighbouring viewpoints looking in nearly the same direction.

    Args:
        centres: n×3 camera centres.
        axes: n×3 unit optical axes.
        ratio: views ``i, j`` are neighbours when their distance is at most ``ratio`` ×
            ``min(nearest-view distance of i, of j)``.
        max_angle: the largest angle (degrees) between the two optical axes.

    Returns:
        ``(i, j)`` row indices with ``i < j``, sorted.
    """
    n = len(centres)
    if n < 2:
        return []
    d = _distances(centres)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    cos = np.clip(axes @ axes.T, -1.0, 1.0)
    limit = np.cos(np.radians(max_angle))
    return [(i, j) for i, j in itertools.combinations(range(n), 2)
            if d[i, j] <= ratio * min(nearest[i], nearest[j]) + 1e-9 and cos[i, j] >= limit - 1e-12]


def opposite_view_pairs(centres: np.ndarray, *, count: int = 2) -> list[tuple[int, int]]:
    """The most distant views: ``count`` disjoint pairs, greedily by camera-centre distance.

    Disjointness matters: the second-farthest pair usually shares a corner with the
    farthest; requiring new frames picks the other diagonal instead.

    Args:
        centres: n×3 camera centres.
        count: how many pairs.

    Returns:
        ``(i, j)`` row indices with ``i < j``, farthest first.
    """
    d = _distances(centres)
    order = sorted(itertools.combinations(range(len(centres)), 2), key=lambda p: (-round(d[p], 9), p))
    used: set[int] = set()
    out: list[tuple[int, int]] = []
    for i, j in order:
        if len(out) >= count:
            break
        if i in used or j in used or d[i, j] <= 0:
            continue
        out.append((i, j))
        used.update((i, j))
    return out


def visible_sets(scenes: list[ApcScene], index: dict[str, dict[int, dict[str, int] | None]],
                 min_area: int) -> Visible:
    """Objects visible (``>= min_area`` pixels) per scene and frame.

    A frame whose mask could not be read counts as showing every listed object, so
    that the problem using it is built — and fails, naming the file — rather than
    silently left out.
    """
    out: Visible = {}
    for s in scenes:
        frames = index.get(s.id, {})
        out[s.id] = {f: frozenset(s.objects) if frames.get(f) is None
                     else frozenset(o for o, a in frames[f].items() if a >= min_area and o in s.objects)
                     for f in s.frames}
    return out


def valid_frame_pairs(a: ApcScene, b: ApcScene, visible: Visible) -> list[tuple[int, int]]:
    """Frame pairs ``(frame of a, frame of b)`` showing at least one common object."""
    va, vb = visible[a.id], visible[b.id]
    return [(fa, fb) for fa in a.frames for fb in b.frames if va[fa] & vb[fb]]


def _same_scene(scene: ApcScene, visible: Visible, difficulty: str, close_ratio: float,
                close_max_angle: float, opposite_count: int) -> list[Candidate]:
    frames = scene.frames
    if scene.centres is None or scene.axes is None:
        # No camera poses: fall back on the capture order (sweeps), first and last frame.
        rows = [(k, k + 1) for k in range(len(frames) - 1)] if difficulty == "easy" else [(0, len(frames) - 1)]
    elif difficulty == "easy":
        rows = close_view_pairs(scene.centres, scene.axes, ratio=close_ratio, max_angle=close_max_angle)
    else:
        rows = opposite_view_pairs(scene.centres, count=opposite_count)
    vis = visible[scene.id]
    return [Candidate(scene.id, scene.id, (frames[i], frames[j])) for i, j in sorted(rows)
            if i != j and vis[frames[i]] & vis[frames[j]]]


def candidates(scenes: list[ApcScene], visible: Visible, difficulty: str, *, close_ratio: float = 1.5,
               close_max_angle: float = 25.0, opposite_count: int = 2) -> list[Candidate]:
    """Every candidate pair of a difficulty, in a deterministic order.

    Args:
        scenes: the scenes, sorted by id.
        visible: :func:`visible_sets` of the scenes.
        difficulty: ``easy``, ``medium``, ``hard`` or ``hardest``.
        close_ratio: see :func:`close_view_pairs`.
        close_max_angle: see :func:`close_view_pairs`.
        opposite_count: see :func:`opposite_view_pairs`.

    Returns:
        The candidates, sorted by (first, second, frames).
    """
    out: list[Candidate] = []
    if difficulty in ("easy", "medium"):
        for s in scenes:
            if len(s.objects) > 1:  # both "scenes" of the pair are this one
                out += _same_scene(s, visible, difficulty, close_ratio, close_max_angle, opposite_count)
        return out
    union = {s.id: frozenset().union(*visible[s.id].values()) for s in scenes}
    if difficulty == "hard":
        pairs = [(a, b) for a, b in itertools.combinations(scenes, 2) if a.environment == b.environment]
    else:
        shelves = [s for s in scenes if s.environment == "shelf"]
        totes = [s for s in scenes if s.environment == "tote"]
        pairs = [(a, b) if a.id < b.id else (b, a) for a in shelves for b in totes]
    for a, b in pairs:
        if len(a.objects) == 1 and len(b.objects) == 1:
            continue  # the paper removes pairs where both scenes hold a single object
        # An object visible in some frame of each scene makes that frame pair valid.
        if union[a.id] & union[b.id]:
            out.append(Candidate(a.id, b.id))
    return sorted(out, key=lambda c: (c.first, c.second))
