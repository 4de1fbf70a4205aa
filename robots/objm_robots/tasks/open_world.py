"""Open-world rearrangement scenes: distractors, missing goal objects and the distractor bin.

The paper's protocol puts the goal's objects (or their twins) and nothing else in the
current scene. ``scene.distractors=k`` adds k current objects of classes the goal does not
hold; ``scene.missing=k`` leaves k goal objects out of the current scene. Each is an
integer, or ``[low, high]`` drawn per episode. Both are drawn from a random stream of their
own (:func:`draw_open_world`), only when asked for, so with both at 0 (the default) every
scene is exactly the paper's.

Objects are indexed in one *truth* space shared by both images, so that a goal segment and
a current segment are the same object exactly when their truth indices agree:
``0 … n-1`` the *achievable* objects (in both scenes), ``n … n+m-1`` the missing ones (goal
only), ``n+m … n+m+d-1`` the distractors (current only).

``task.clear_distractors=true`` puts every current object the matcher left unmatched into
a bin (:class:`Bin`, a rectangle on the table top outside the placement disc that the arm
reaches, where the objects' centres go): :func:`plan_clearing` gives each one a free spot
there, which the policy treats as one more goal.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import cv2
import numpy as np

from objm.errors import ConfigError
from objm_robots.perception import Located
from objm_robots.planning import free_space
from objm_robots.policy import table_pixel_to_xy, workspace_mask

__all__ = ["CountRange", "open_count", "check_open_counts", "draw_open_world", "MissingObject", "Distractor",
           "Bin", "Clearing", "plan_clearing", "mark_bin_moves"]

#: ``(low, high)``, both included.
CountRange = tuple[int, int]
_EXAMPLES = {"bin_centre": "[-0.29,0.27]", "bin_size": "[0.18,0.12]"}


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def open_count(name: str, value: Any) -> CountRange:
    """Parse ``scene.distractors`` or ``scene.missing``: an integer >= 0, or ``[low, high]``.

    Raises:
        ConfigError: one line naming the key, the value and what is allowed.
    """
    if _is_int(value) and value >= 0:
        return int(value), int(value)
    if not isinstance(value, (str, bytes)) and hasattr(value, "__iter__"):
        vals = list(value)
        if len(vals) == 2 and all(_is_int(v) for v in vals) and 0 <= vals[0] <= vals[1]:
            return int(vals[0]), int(vals[1])
    raise ConfigError(f"scene.{name}={value!r} must be an integer >= 0 or [low, high] with 0 <= low <= high "
                      "(a count drawn per episode)", hint=f"e.g. scene.{name}=1 or scene.{name}=[0,2]")


def check_open_counts(distractors: CountRange, missing: CountRange, n_range: CountRange, n_classes: int) -> None:
    """Refuse counts no scene can have: more classes than the catalogue holds, or no achievable object.

    Args:
        distractors, missing: the parsed counts.
        n_range: objects per goal scene ``(low, high)``.
        n_classes: the catalogue's classes (distractors are of classes the goal does not hold).

    Raises:
        ConfigError: one line with the largest value that works.
    """
    lo, hi = n_range
    if hi + distractors[1] > n_classes:
        raise ConfigError(f"scene.distractors={distractors[1]} with up to {hi} goal objects needs "
                          f"{hi + distractors[1]} object classes; the catalogue has {n_classes}",
                          hint=f"use at most scene.distractors={max(0, n_classes - hi)}")
    if missing[1] > lo - 1:
        raise ConfigError(f"scene.missing={missing[1]} must leave at least one goal object in the current scene "
                          f"(goal scenes have as few as {lo} object(s))",
                          hint=f"use at most scene.missing={lo - 1}" if lo > 1 else "raise scene.n_objects")


def draw_open_world(rng: np.random.Generator, classes: Sequence[Any], chosen: Sequence[str],
                    distractors: CountRange, missing: CountRange) -> tuple[list[int], list[str]]:
    """Which goal objects are missing and which distractors join the current scene.

    Everything is drawn from ``rng`` in a fixed order (the two counts, the missing objects,
    then each distractor's class and instance), so it depends only on the generator's state.

    Args:
        rng: the episode's open-world generator.
        classes: the catalogue's classes (``name``, ``instances`` with ``id``).
        chosen: the goal scene's class names, in object order.
        distractors, missing: the counts.

    Returns:
        ``(missing, distractor_ids)``: indices into ``chosen`` (ascending), and instance ids of
        classes absent from ``chosen``.
    """
    m = int(rng.integers(missing[0], missing[1] + 1))
    d = int(rng.integers(distractors[0], distractors[1] + 1))
    gone = sorted(int(j) for j in rng.choice(len(chosen), size=m, replace=False)) if m else []
    others = [c for c in classes if c.name not in set(chosen)]
    ids = []
    for k in (rng.choice(len(others), size=d, replace=False) if d else []):
        cls = others[int(k)]
        ids.append(cls.instances[int(rng.integers(len(cls.instances)))].id)
    return gone, ids


@dataclass(frozen=True)
class MissingObject:
    """A goal object absent from the current scene.

    Attributes:
        label: its class; ``goal_instance``: its instance in the goal scene.
        goal_centre: world (x, y, z) of its goal; ``goal_yaw``: its goal yaw.
    """

    label: str
    goal_instance: str
    goal_centre: tuple[float, float, float]
    goal_yaw: float


@dataclass(frozen=True)
class Distractor:
    """A current object of a class the goal does not hold.

    Attributes:
        label: its class; ``instance``: its instance id; ``body``: its body id.
        start: world (x, y, z) of its centre at rest in the first image (where "left in place" is measured from).
    """

    label: str
    instance: str
    body: int
    start: tuple[float, float, float]


@dataclass(frozen=True)
class Bin:
    """Where distractors are cleared to: an axis-aligned rectangle on the table top.

    Attributes:
        centre: world (x, y) of its centre (metres).
        size: its extent along x and y (metres).
    """

    centre: tuple[float, float]
    size: tuple[float, float]

    @classmethod
    def from_config(cls, centre: Any, size: Any, table: Any) -> "Bin":
        """The bin of ``task.bin_centre`` / ``task.bin_size``, checked to lie on the table top.

        Raises:
            ConfigError: not two finite numbers each, a size not > 0, or a rectangle off the table.
        """
        def pair(key: str, value: Any) -> tuple[float, float]:
            vals = list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__iter__") else [value]
            if len(vals) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                         and math.isfinite(v) for v in vals):
                raise ConfigError(f"task.{key}={value!r} must be [x, y] in metres",
                                  hint=f"e.g. task.{key}={_EXAMPLES[key]}")
            return float(vals[0]), float(vals[1])

        c, s = pair("bin_centre", centre), pair("bin_size", size)
        if min(s) <= 0:
            raise ConfigError(f"task.bin_size={list(s)} must be two sizes > 0 (metres)", hint="e.g. task.bin_size=[0.18,0.12]")
        half = (table.size[0] / 2, table.size[1] / 2)
        if any(abs(c[i]) + s[i] / 2 > half[i] for i in range(2)):
            raise ConfigError(f"task.bin_centre={list(c)} with task.bin_size={list(s)} reaches off the table top "
                              f"(x within ±{half[0]:g} m, y within ±{half[1]:g} m)")
        return cls(centre=c, size=s)

    def contains(self, x: Any, y: Any) -> Any:
        """Whether world (x, y) lies inside the bin (arrays broadcast)."""
        return (np.abs(np.asarray(x) - self.centre[0]) <= self.size[0] / 2) & \
            (np.abs(np.asarray(y) - self.centre[1]) <= self.size[1] / 2)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain data for records."""
        return {"centre": list(self.centre), "size": list(self.size)}


@dataclass
class Clearing:
    """The bin moves added to the policy's goals: one per unmatched current segment that fits.

    Attributes:
        sources: per bin goal, the current segment it is for.
        masks: per bin goal, the segment's mask moved to its bin spot.
        located: per bin goal, the spot's world position (not turned: elongation 1).
        no_room: unmatched segments for which the bin had no free spot left.
    """

    sources: list[int] = dataclasses.field(default_factory=list)
    masks: list[np.ndarray] = dataclasses.field(default_factory=list)
    located: list[Located] = dataclasses.field(default_factory=list)
    no_room: list[int] = dataclasses.field(default_factory=list)


def plan_clearing(bin_: Bin, camera: Any, table: Any, reachable: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  masks: Sequence[np.ndarray], goal_masks: Sequence[np.ndarray], assignment: Sequence[int], *,
                  edge_m: float = 0.015, margin_m: float = 0.01) -> Clearing:
    """A free, reachable bin spot for every current segment the assignment leaves unmatched.

    A spot is where the object's *centre* goes: inside the bin and in the arm's reach. The
    object, moved there as it stands (its mask shifted, not turned), may reach over the bin's
    edge, but must stay ``edge_m`` inside the table top and ``margin_m`` clear of every current
    object, every goal and whatever went into the bin before it (segment order). Of the spots
    where it fits, the one deepest inside the bin is taken (then the one farthest from the rest).

    Args:
        bin_: the bin.
        camera: the overhead camera of ``masks``; ``table``: the table (its top height and size).
        reachable: vectorised ``(x, y) arrays -> bool array`` reach test.
        masks: current segments (source order); ``goal_masks``: goal segments.
        assignment: per goal, its source index or -1.
        edge_m: clearance from the table top's edges (metres).
        margin_m: clearance from everything else (metres).

    Returns:
        The :class:`Clearing`.
    """
    to_xy = table_pixel_to_xy(camera, table.top_z)
    u0, v0 = camera.width / 2, camera.height / 2
    px = max(1, int(round(margin_m / math.dist(to_xy(u0, v0), to_xy(u0 + 1, v0)))))  # margin_m in pixels
    everywhere = dataclasses.replace(table, placement_radius=math.inf)
    hx, hy = table.size[0] / 2 - edge_m, table.size[1] / 2 - edge_m
    on_table = workspace_mask(camera, everywhere, lambda x, y: (np.abs(x) <= hx) & (np.abs(y) <= hy))
    centres = workspace_mask(camera, everywhere, lambda x, y: np.asarray(reachable(x, y), bool) & bin_.contains(x, y))
    matched = {int(a) for a in assignment if int(a) >= 0}
    out = Clearing()
    taken: list[np.ndarray] = []
    for s, mask in enumerate(masks):
        if s in matched:
            continue
        others = [np.asarray(m, bool) for j, m in enumerate(masks) if j != s]
        spot = _bin_spot(np.asarray(mask, bool), on_table, centres,
                         [*others, *(np.asarray(g, bool) for g in goal_masks), *taken], px)
        if spot is None:
            out.no_room.append(s)
            continue
        u, v = spot
        x, y = to_xy(float(u), float(v))
        moved = _shift_to(np.asarray(mask, bool), u, v)
        taken.append(moved)
        out.sources.append(s)
        out.masks.append(moved)
        out.located.append(Located(xy=(float(x), float(y)), axis_yaw=0.0, elongation=1.0))
    return out


def _bin_spot(mask: np.ndarray, on_table: np.ndarray, centres: np.ndarray, occupied: Sequence[np.ndarray],
              margin_px: int) -> tuple[int, int] | None:
    """The centre pixel (u, v) among ``centres`` where the mask, moved there (not turned), stays on the
    table and ``margin_px`` clear of everything occupied, deepest inside ``centres``; None if none fits."""
    rows, cols = np.nonzero(mask)
    if not len(rows) or not centres.any():
        return None
    busy = np.zeros(mask.shape, bool)
    for m in occupied:
        busy |= m
    forbidden = ~free_space(on_table, [busy], margin_px=margin_px)
    # Correlate the forbidden pixels with the object's shape, anchored at its centroid: 0 where it fits.
    r0, c0 = rows.min(), cols.min()
    kernel = mask[r0:rows.max() + 1, c0:cols.max() + 1].astype(np.float32)
    ay, ax = int(round(rows.mean())) - r0, int(round(cols.mean())) - c0
    ph, pw = kernel.shape
    padded = np.pad(forbidden.astype(np.float32), ((ph, ph), (pw, pw)), constant_values=1.0)
    hits = cv2.filter2D(padded, -1, kernel, anchor=(int(ax), int(ay)), borderType=cv2.BORDER_CONSTANT)
    fits = centres & (hits[ph:-ph, pw:-pw] < 0.5)
    if not fits.any():
        return None
    # Deepest inside the bin (a place a centimetre off still lands in it), then farthest from the rest.
    depth = cv2.distanceTransform(np.pad(centres, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    clear = cv2.distanceTransform(np.pad(~forbidden, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    score = np.where(fits, depth + 1e-3 * clear + 1.0, 0.0)
    v, u = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(u), int(v)


def mark_bin_moves(events: list[dict[str, Any]], n_goals: int) -> None:
    """Rewrite the policy's moves onto bin goals (goal index >= ``n_goals``) as ``goal: None, bin: True``."""
    for e in events:
        goal = e.get("goal")
        if isinstance(goal, int) and goal >= n_goals:
            e["goal"] = None
            e["bin"] = True


def _shift_to(mask: np.ndarray, u: int, v: int) -> np.ndarray:
    """The mask translated so that its centroid lands on pixel (u, v)."""
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return mask.copy()
    shift = np.float32([[1, 0, u - round(cols.mean())], [0, 1, v - round(rows.mean())]])
    h, w = mask.shape
    return cv2.warpAffine(mask.astype(np.uint8), shift, (w, h), flags=cv2.INTER_NEAREST).astype(bool)
