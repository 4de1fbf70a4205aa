"""Table-top layouts: where each object stands, as plain data (no pybullet here).

A layout is sampled in two steps so that twins can share it: :func:`sample_slots` draws
non-overlapping oriented footprints (``Slot``: centre, yaw, half extents) on the table,
and :func:`place` puts a particular instance into a slot, resting on the table top.
Cross-instance "same scene" problems put one twin in each slot for the source and the
other twin for the target, so both arrangements are physically valid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from objm.errors import DataError

__all__ = ["Table", "Footprint", "HeightMap", "Slot", "Placement", "SceneSpec", "sample_slots", "place"]


@dataclass(frozen=True)
class Table:
    """The table the objects stand on (centred at the world origin).

    Attributes:
        size: table-top length along x and width along y (metres).
        thickness: table-top thickness (metres).
        top_z: height of the table-top surface (metres).
        placement_radius: objects stand entirely inside this disc around the centre, so
            a camera orbiting the centre sees all of them from every azimuth.
        gap: least clearance between two objects' footprints (metres).
    """

    size: tuple[float, float] = (0.9, 0.7)
    thickness: float = 0.05
    top_z: float = 0.0
    placement_radius: float = 0.28
    gap: float = 0.01

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-able) for cache keys."""
        return {
            "size": list(self.size),
            "thickness": self.thickness,
            "top_z": self.top_z,
            "placement_radius": self.placement_radius,
            "gap": self.gap,
        }


@dataclass(frozen=True)
class Footprint:
    """An upright object's axis-aligned extent at yaw 0, relative to its base position.

    Measured from pybullet's AABB of the collision shape, which is what physics rests on;
    for meshes it includes pybullet's collision margin (about 2 mm), so a placed mesh
    object may hover that much above the table until physics is stepped.

    Attributes:
        centre: (x, y) of the box centre relative to the body's base position.
        half_extents: (hx, hy) half sizes of the box in x and y.
        bottom: z of the lowest point relative to the base position (negative if the
            base is above the bottom).
        height: the object's height.
    """

    centre: tuple[float, float]
    half_extents: tuple[float, float]
    bottom: float
    height: float


@dataclass(frozen=True)
class HeightMap:
    """An upright object's top surface seen straight from above, at yaw 0.

    Attributes:
        heights: (ny, nx) height of the object above its bottom at each grid point
            (metres; 0 where a vertical ray misses it).
        origin: (x, y) of grid point [0, 0] relative to the footprint centre.
        step: grid spacing (metres).
    """

    heights: np.ndarray
    origin: tuple[float, float]
    step: float

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Heights at footprint-frame points (nearest grid point; 0 off the grid)."""
        i = np.rint((np.asarray(y) - self.origin[1]) / self.step).astype(np.int64)
        j = np.rint((np.asarray(x) - self.origin[0]) / self.step).astype(np.int64)
        ny, nx = self.heights.shape
        inside = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(np.shape(i), dtype=np.float64)
        out[inside] = self.heights[i[inside], j[inside]]
        return out


@dataclass(frozen=True)
class Slot:
    """A place on the table: footprint centre, yaw (radians) and the box it reserves."""

    x: float
    y: float
    yaw: float
    half_extents: tuple[float, float]


@dataclass(frozen=True)
class Placement:
    """One object at rest on the table.

    Attributes:
        instance: the catalogue instance id (``"<class>/<name>"``).
        position: base position in world coordinates (metres).
        orientation: base orientation quaternion (x, y, z, w).
        slot: the slot it occupies.
    """

    instance: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    slot: Slot


@dataclass(frozen=True)
class SceneSpec:
    """The objects of one scene, in object-index order (index = position in the tuple)."""

    objects: tuple[Placement, ...]

    @property
    def instances(self) -> list[str]:
        """Instance ids in object-index order."""
        return [o.instance for o in self.objects]

    def to_dict(self) -> list[dict[str, Any]]:
        """Plain data (JSON-able): instance id, position and orientation of each object."""
        return [
            {"instance": o.instance, "position": list(o.position), "orientation": list(o.orientation)}
            for o in self.objects
        ]


def sample_slots(
    rng: np.random.Generator,
    half_extents: Sequence[tuple[float, float]],
    table: Table,
    *,
    tries_per_object: int = 200,
    restarts: int = 50,
    fixed: Mapping[int, Slot] | None = None,
) -> list[Slot]:
    """Draw non-overlapping slots with random yaw inside the table's placement disc.

    Objects are placed largest first (they are hardest to fit), by rejection sampling;
    when one does not fit, the whole layout restarts. Everything is drawn from ``rng``
    in a fixed order, so the result depends only on the generator's state.

    Args:
        rng: the generator.
        half_extents: (hx, hy) of each object's footprint at yaw 0.
        table: the table (placement radius and gap).
        tries_per_object: positions tried per object before restarting.
        restarts: layouts tried before giving up.
        fixed: slots already decided, by object index (e.g. an occluding pair); they are
            kept as they are, and the other objects keep ``table.gap`` from them. Without
            it the draws are exactly those of a layout with nothing fixed.

    Returns:
        One :class:`Slot` per object, in the order of ``half_extents``.

    Raises:
        DataError: if the objects do not fit (too many or too large for the table).
    """
    n = len(half_extents)
    fixed = dict(fixed or {})
    order = sorted((k for k in range(n) if k not in fixed), key=lambda k: -half_extents[k][0] * half_extents[k][1])
    radius = table.placement_radius
    for _ in range(restarts):
        slots: dict[int, Slot] = dict(fixed)
        for k in order:
            hx, hy = half_extents[k]
            reach = math.hypot(hx, hy)
            if reach > radius:
                raise DataError(f"an object with footprint {2 * hx:.3f}×{2 * hy:.3f} m does not fit the table")
            for _ in range(tries_per_object):
                yaw = float(rng.uniform(-math.pi, math.pi))
                r = (radius - reach) * math.sqrt(float(rng.uniform()))
                phi = float(rng.uniform(-math.pi, math.pi))
                cand = Slot(r * math.cos(phi), r * math.sin(phi), yaw, (hx, hy))
                if all(not _overlap(cand, s, table.gap) for s in slots.values()):
                    slots[k] = cand
                    break
            else:
                break
        if len(slots) == n:
            return [slots[k] for k in range(n)]
    raise DataError(
        f"could not place {n} objects on the table without overlap; use fewer objects (n_way) "
        f"or a larger placement_radius than {radius}"
    )


def place(instance: str, footprint: Footprint, slot: Slot, base_rpy_deg: Sequence[float], table: Table) -> Placement:
    """Stand an instance upright in a slot, resting on the table top.

    Args:
        instance: the instance id.
        footprint: its footprint (from the world, measured at yaw 0).
        slot: where it goes.
        base_rpy_deg: the instance's upright rotation (catalogue ``rpy``, degrees).
        table: the table (its top height).

    Returns:
        The :class:`Placement` (base position and orientation).
    """
    c, s = math.cos(slot.yaw), math.sin(slot.yaw)
    cx, cy = footprint.centre
    # The footprint centre, not the (arbitrary) mesh origin, goes to the slot centre.
    x = slot.x - (c * cx - s * cy)
    y = slot.y - (s * cx + c * cy)
    # A hair above the table so the bottom face does not z-fight with the table top.
    z = table.top_z - footprint.bottom + 5e-4
    quat = _quat_mul(_quat_yaw(slot.yaw), _quat_rpy(*(math.radians(a) for a in base_rpy_deg)))
    return Placement(instance=instance, position=(x, y, z), orientation=quat, slot=slot)


# ------------------------------------------------------------------ geometry helpers
def _corners(s: Slot, grow: float) -> np.ndarray:
    hx, hy = s.half_extents[0] + grow, s.half_extents[1] + grow
    c, si = math.cos(s.yaw), math.sin(s.yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -si], [si, c]])
    return local @ rot.T + np.array([s.x, s.y])


def _overlap(a: Slot, b: Slot, gap: float) -> bool:
    """Separating-axis test of two oriented rectangles, each grown by half the gap."""
    if math.hypot(a.x - b.x, a.y - b.y) > math.hypot(*a.half_extents) + math.hypot(*b.half_extents) + gap:
        return False  # cheap reject: circumscribed circles apart
    ca, cb = _corners(a, gap / 2), _corners(b, gap / 2)
    for yaw in (a.yaw, b.yaw):
        for axis in (np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])):
            pa, pb = ca @ axis, cb @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def _quat_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    # Same convention as pybullet.getQuaternionFromEuler (fixed axes x, then y, then z).
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )
