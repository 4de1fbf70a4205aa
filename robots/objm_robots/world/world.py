"""The simulated table-top world: one pybullet DIRECT client holding a table and the
catalogue's objects.

Bodies are loaded once, on first use, and then only re-posed: a scene moves its objects
onto the table and parks every other loaded object far below it, where neither the
camera nor the shadow map sees it (loading is what is slow; posing is free). Parked
URDF bodies keep their mass, so a simulation that steps physics should make them static
(``p.changeDynamics(body, -1, mass=0)``) or remove them first.

There is no floor body: everything behind the table is the appearance's flat background
colour, filled in where the segmentation buffer saw no body. A floor-sized polygon
costs TinyRenderer more than the whole table top with its objects (it more than doubles
the render time with shadows), and a flat backdrop is all the benchmark needs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

from objm.errors import DataError
from objm_robots.world.appearance import Appearance, resolve_texture
from objm_robots.world.camera import Camera
from objm_robots.world.catalogue import Catalogue, ObjectInstance
from objm_robots.world.render import Lighting, Render, render
from objm_robots.world.scene import Footprint, HeightMap, Placement, SceneSpec, Slot, Table, place, sample_slots

__all__ = ["World"]

# Parked bodies sit on a grid this far below the world origin (metres), one metre apart,
# so that they never overlap each other if a robot simulation steps physics.
_PARK_Z = -20.0
# Where an object stands upright, alone, while vertical rays measure its height map.
_PROBE_Z = -60.0


class World:
    """A pybullet world with a table and (lazily loaded) catalogue objects.

    Args:
        catalogue: the object catalogue.
        table: table geometry.
        appearance: initial table/background/light look; ``None`` uses :class:`Appearance`'s defaults.
        mesh_mass_at_centre: put an OBJ mesh body's centre of mass at the centre of its
            collision shape's box rather than at the mesh file's origin (which can lie far
            outside the object, e.g. ``toys/cylinder.obj``). Only physics notices it; a
            simulation that steps physics wants it, rendering does not need it.
        on_connect: called with the new client id before anything is built in it (e.g. to
            load pybullet's EGL renderer plugin, which only sees bodies created after it).

    Attributes:
        client: the pybullet physics client id (``p.DIRECT``; pass it to every pybullet call).
        catalogue: the catalogue.
        table: the table.
        table_body: body id of the table.
    """

    def __init__(self, catalogue: Catalogue, table: Table | None = None, appearance: Appearance | None = None,
                 *, mesh_mass_at_centre: bool = False, on_connect: Callable[[int], None] | None = None) -> None:
        self.catalogue = catalogue
        self.mesh_mass_at_centre = bool(mesh_mass_at_centre)
        self.table = table or Table()
        self.client = p.connect(p.DIRECT)
        if on_connect is not None:
            on_connect(self.client)
        self._bodies: dict[str, int] = {}
        self._footprints: dict[str, Footprint] = {}
        self._height_maps: dict[str, HeightMap] = {}
        self._textures: dict[Path, int] = {}
        self._placed: set[str] = set()
        self._build_table()
        self.appearance = Appearance()
        self.set_appearance(appearance or Appearance())

    # ---------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Disconnect the pybullet client (the world is unusable afterwards)."""
        if self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass
            self.client = -1

    def __del__(self) -> None:  # pragma: no cover - best effort when not closed explicitly
        try:
            self.close()
        except Exception:
            pass

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- objects
    def body(self, instance_id: str) -> int:
        """The body id of an instance, loading (and parking) it on first use.

        Args:
            instance_id: catalogue id, ``"<class>/<name>"``.

        Returns:
            The pybullet body id.
        """
        if instance_id not in self._bodies:
            inst = self.catalogue.instance(instance_id)
            body = self._load(inst)
            self._bodies[instance_id] = body
            self._footprints[instance_id] = self._measure(body, inst)
            self._park(instance_id)
        return self._bodies[instance_id]

    @property
    def bodies(self) -> dict[str, int]:
        """Instance id → body id of every instance loaded so far."""
        return dict(self._bodies)

    def instance_of(self, body: int) -> str | None:
        """The instance id of a body id, or ``None`` (table, robot)."""
        for iid, b in self._bodies.items():
            if b == body:
                return iid
        return None

    def footprint(self, instance_id: str) -> Footprint:
        """An instance's footprint when upright at yaw 0 (loads it if needed)."""
        self.body(instance_id)
        return self._footprints[instance_id]

    def height_map(self, instance_id: str, step: float = 0.002) -> HeightMap:
        """An instance's top surface when upright at yaw 0, from vertical rays at its collision shape.

        The body is stood alone far below the table for the rays and then put back where
        it was (pose and velocity), so the simulation is not disturbed. Pure geometry: the
        same instance always gives the same map.

        Args:
            instance_id: catalogue id.
            step: grid spacing (metres).

        Returns:
            The :class:`~objm_robots.world.scene.HeightMap` (cached per world).
        """
        key = f"{instance_id}@{step}"
        if key not in self._height_maps:
            cid, body, fp = self.client, self.body(instance_id), self.footprint(instance_id)
            saved = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            velocity = p.getBaseVelocity(body, physicsClientId=cid)
            orn = p.getQuaternionFromEuler([math.radians(a) for a in self.catalogue.instance(instance_id).rpy])
            p.resetBasePositionAndOrientation(body, [0.0, 0.0, _PROBE_Z], orn, physicsClientId=cid)
            try:
                (hx, hy), (cx, cy) = fp.half_extents, fp.centre
                xs, ys = np.arange(-hx, hx + 1e-9, step), np.arange(-hy, hy + 1e-9, step)
                gx, gy = np.meshgrid(xs + cx, ys + cy)
                bottom = _PROBE_Z + fp.bottom
                starts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, bottom + fp.height + 0.05)], axis=1)
                ends = starts.copy()
                ends[:, 2] = bottom - 0.01
                hits = []
                for k in range(0, len(starts), 4096):  # pybullet's batch limit is higher; stay well below it
                    hits += p.rayTestBatch(starts[k:k + 4096].tolist(), ends[k:k + 4096].tolist(),
                                           physicsClientId=cid)
                z = np.array([h[3][2] - bottom if h[0] == body else 0.0 for h in hits]).reshape(gx.shape)
            finally:
                p.resetBasePositionAndOrientation(body, saved[0], saved[1], physicsClientId=cid)
                p.resetBaseVelocity(body, velocity[0], velocity[1], physicsClientId=cid)
            self._height_maps[key] = HeightMap(heights=np.clip(z, 0.0, None), origin=(float(-hx), float(-hy)),
                                               step=float(step))
        return self._height_maps[key]

    def sample_slots(self, rng: np.random.Generator, groups: Sequence[Iterable[str]]) -> list[Slot]:
        """Non-overlapping slots, one per group of instances that will share it.

        Args:
            rng: the generator.
            groups: per slot, the instance ids that may stand in it (e.g. a pair of twins);
                the slot is large enough for each of them.

        Returns:
            The slots, in the order of ``groups``.
        """
        extents = []
        for group in groups:
            fps = [self.footprint(i) for i in group]
            extents.append((max(f.half_extents[0] for f in fps), max(f.half_extents[1] for f in fps)))
        return sample_slots(rng, extents, self.table)

    def scene(self, instances: Sequence[str], slots: Sequence[Slot]) -> SceneSpec:
        """Stand each instance in its slot.

        Args:
            instances: instance ids, one per slot.
            slots: slots from :meth:`sample_slots`.

        Returns:
            The :class:`SceneSpec` (object index = position in ``instances``).
        """
        if len(instances) != len(slots):
            raise ValueError(f"{len(instances)} instances for {len(slots)} slots")
        if len(set(instances)) != len(instances):
            raise DataError(f"a scene cannot hold the same instance twice: {list(instances)}")
        objs = tuple(
            place(i, self.footprint(i), s, self.catalogue.instance(i).rpy, self.table) for i, s in zip(instances, slots)
        )
        return SceneSpec(objects=objs)

    def arrange(self, scene: SceneSpec) -> dict[str, int]:
        """Pose the scene's objects on the table and park every other loaded object.

        Args:
            scene: the scene.

        Returns:
            Instance id → body id of the scene's objects.
        """
        wanted = {o.instance for o in scene.objects}
        for iid in sorted(self._placed - wanted):
            self._park(iid)
        out = {}
        for o in scene.objects:
            body = self.body(o.instance)
            self._pose(body, o)
            out[o.instance] = body
        self._placed = wanted
        return out

    # ---------------------------------------------------------------- appearance, rendering
    def set_appearance(self, appearance: Appearance) -> None:
        """Change the table's texture and colour, the background colour and the default light."""
        cid = self.client
        tex_path = resolve_texture(appearance.table_texture)
        tex = self._texture(tex_path) if tex_path else -1
        p.changeVisualShape(
            self.table_body, -1, rgbaColor=list(appearance.table_rgba), textureUniqueId=tex, physicsClientId=cid
        )
        self.appearance = appearance

    def render(self, camera: Camera, lighting: Lighting | None = None) -> Render:
        """Render the current arrangement.

        Args:
            camera: the camera.
            lighting: the light; ``None`` uses the current appearance's.

        Returns:
            The :class:`~objm_robots.world.render.Render` (seg holds body ids).
        """
        return render(
            self.client, camera, lighting or self.appearance.lighting, background=self.appearance.background
        )

    def orbit_target(self) -> tuple[float, float, float]:
        """The point cameras orbit: the table centre, a little above its surface."""
        return (0.0, 0.0, self.table.top_z + 0.03)

    # ---------------------------------------------------------------- internals
    def _build_table(self) -> None:
        cid, t = self.client, self.table
        import pybullet_data

        # The unit cube mesh has texture coordinates on every face (a primitive box has
        # none in TinyRenderer), so the table top can carry an image.
        cube = str(Path(pybullet_data.getDataPath()) / "cube.obj")
        hx, hy, hz = t.size[0] / 2, t.size[1] / 2, t.thickness / 2
        vis = p.createVisualShape(p.GEOM_MESH, fileName=cube, meshScale=[2 * hx, 2 * hy, 2 * hz], physicsClientId=cid)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=cid)
        self.table_body = p.createMultiBody(0, col, vis, basePosition=[0, 0, t.top_z - hz], physicsClientId=cid)

    def _texture(self, path: Path) -> int:
        if path not in self._textures:
            if not path.is_file():
                raise DataError(f"texture {path} not found")
            self._textures[path] = p.loadTexture(str(path), physicsClientId=self.client)
        return self._textures[path]

    def _load(self, inst: ObjectInstance) -> int:
        cid = self.client
        orn = p.getQuaternionFromEuler([math.radians(a) for a in inst.rpy])
        try:
            if inst.kind == "urdf":
                body = p.loadURDF(
                    str(inst.asset), [0, 0, _PARK_Z], orn, globalScaling=inst.scale, physicsClientId=cid
                )
            else:
                scale = [inst.scale] * 3
                vis = p.createVisualShape(
                    p.GEOM_MESH, fileName=str(inst.asset), meshScale=scale, physicsClientId=cid
                )
                col = p.createCollisionShape(p.GEOM_MESH, fileName=str(inst.asset), meshScale=scale, physicsClientId=cid)
                com = self._mesh_centre(col) if self.mesh_mass_at_centre else [0.0, 0.0, 0.0]
                body = p.createMultiBody(inst.mass, col, vis, [0, 0, _PARK_Z], orn, baseInertialFramePosition=com,
                                         physicsClientId=cid)
        except p.error as exc:
            raise DataError(f"cannot load asset {inst.asset} of instance {inst.id!r}: {exc}") from None
        if body < 0:
            raise DataError(f"cannot load asset {inst.asset} of instance {inst.id!r}")
        self._colour(body, inst)
        return body

    def _mesh_centre(self, collision_shape: int) -> list[float]:
        """Centre of a collision shape's box in its own frame (a static probe body measures it)."""
        cid = self.client
        probe = p.createMultiBody(0, collision_shape, -1, [0, 0, _PARK_Z], physicsClientId=cid)
        lo, hi = p.getAABB(probe, -1, physicsClientId=cid)
        p.removeBody(probe, physicsClientId=cid)
        return [(a + b) / 2 - o for a, b, o in zip(lo, hi, (0.0, 0.0, _PARK_Z))]

    def _colour(self, body: int, inst: ObjectInstance) -> None:
        kwargs: dict[str, object] = {}
        if inst.rgba is not None:
            kwargs["rgbaColor"] = list(inst.rgba)
        if inst.texture == "none":
            kwargs["textureUniqueId"] = -1  # a texture would hide the rgba colour
        elif isinstance(inst.texture, Path):
            kwargs["textureUniqueId"] = self._texture(inst.texture)
        if not kwargs:
            return
        for link in range(-1, p.getNumJoints(body, physicsClientId=self.client)):
            p.changeVisualShape(body, link, physicsClientId=self.client, **kwargs)

    def _measure(self, body: int, inst: ObjectInstance) -> Footprint:
        cid = self.client
        orn = p.getQuaternionFromEuler([math.radians(a) for a in inst.rpy])
        p.resetBasePositionAndOrientation(body, [0, 0, 0], orn, physicsClientId=cid)
        lo, hi = _aabb(body, cid)
        return Footprint(
            centre=((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2),
            half_extents=((hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2),
            bottom=lo[2],
            height=hi[2] - lo[2],
        )

    def _park(self, instance_id: str) -> None:
        k = list(self._bodies).index(instance_id)
        pos = [float(k % 16), float(k // 16), _PARK_Z]
        p.resetBasePositionAndOrientation(self._bodies[instance_id], pos, [0, 0, 0, 1], physicsClientId=self.client)
        self._placed.discard(instance_id)

    def _pose(self, body: int, placement: Placement) -> None:
        p.resetBasePositionAndOrientation(
            body, list(placement.position), list(placement.orientation), physicsClientId=self.client
        )
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)


def _aabb(body: int, cid: int) -> tuple[np.ndarray, np.ndarray]:
    """World AABB over all links of a body."""
    los, his = [], []
    for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
        lo, hi = p.getAABB(body, link, physicsClientId=cid)
        los.append(lo)
        his.append(hi)
    return np.min(los, axis=0), np.max(his, axis=0)
