"""``pybullet_panda``: the environment — a Panda at a table, an overhead RGB-D camera, physics.

Every episode gets a fresh simulation (:meth:`PandaEnv.reset` opens a new ``p.DIRECT``
client through a new :class:`~objm_robots.world.World`) with a fixed time step, so an
episode depends only on its task and seed, never on the episodes before it.

The environment knows nothing about rearrangement: a task (:mod:`objm_robots.tasks`)
arranges the scene, and a policy drives the arm through the primitives here
(:meth:`~PandaEnv.pick`, :meth:`~PandaEnv.place`, :meth:`~PandaEnv.home`).
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np
import pybullet as p

from objm.errors import ConfigError
from objm_robots.grasping import Grasp, antipodal_grasp
from objm_robots.panda.camera import RENDERERS, load_egl, overhead_camera, render_view, video_camera, wrist_camera
from objm_robots.panda.gripper import MAX_WIDTH, Gripper
from objm_robots.panda.motion import DEFAULT_TIME_LIMIT, Motion
from objm_robots.panda.robot import HOME, PandaArm
from objm_robots.panda.timing import StageTimer
from objm_robots.world import Catalogue, Render, Table, World

__all__ = ["PandaEnv", "StageTimer", "GRASPS"]

#: Grasp methods of ``robot.grasp``.
GRASPS = ("antipodal", "ggcnn")


class PandaEnv:
    """The simulated Panda robot at a table (the ``pybullet_panda`` robot backend).

    Constructing it is cheap; :meth:`reset` builds each episode's simulation.

    Args:
        renderer: ``tiny`` (CPU TinyRenderer, deterministic, default) or ``egl``
            (pybullet's EGL plugin, hardware OpenGL where a GPU driver offers it).
        time_step: physics time step (seconds); fixed, so episodes are deterministic.
        solver_iterations: constraint solver iterations per step (more holds grasps stiffer).
        image_size: [width, height] of the overhead camera.
        camera_height: height of the overhead camera above the table top (metres).
        fov: its vertical field of view (degrees).
        shadows: render shadows (about twice the render time with ``tiny``).
        wrist_camera: also render a camera on the hand before each grasp (kept in the rollout).
        wrist_image_size: [width, height] of the wrist camera.
        base: [x, y, z] of the robot's base (the table is centred at the origin, top at z=0).
        reach: [near, far] distances from the base (metres) between which the hand reaches
            straight down to the table (measured with the IK for this arm; the planner
            skips objects outside, and a move still fails cleanly where IK does).
        gripper_force: squeezing force of the fingers (N).
        gripper_speed: finger speed (m/s).
        finger_friction: lateral friction of the finger pads.
        object_friction: lateral friction of the objects (and the table).
        object_mass: mass given to every object (kg), so grasps do not depend on the
            assets' odd URDF masses (the football's is 10 kg).
        rolling_friction: rolling and spinning friction of objects, so balls and lying
            cylinders come to rest where they are put.
        approach_speed: hand speed while descending to grasp or place and lifting (m/s).
        transit_speed: hand speed between pick and place at the safe height (m/s).
        safe_height: height above the table of transit moves (metres).
        video_size: [width, height] of the rollout video camera (``record=true``).
        video_every: physics steps between video frames.
        grasp: ``antipodal`` (top-down antipodal grasps from depth and the mask, no
            learning) or ``ggcnn`` (GG-CNN from ``ggcnn_weights``).
        ggcnn_weights: path of a GG-CNN state dict (``.pt``/``.pth``/``.safetensors``).
        device: where GG-CNN runs (``auto``, ``cpu``, ``cuda``…); the simulation runs on the CPU.
        move_time_limit: longest arm move (simulated seconds); a longer one, like one to a
            non-finite or unreachable target, fails (the episode records it and goes on).
    """

    def __init__(
        self,
        renderer: str = "tiny",
        time_step: float = 1.0 / 240.0,
        solver_iterations: int = 100,
        image_size: Sequence[int] = (480, 360),
        camera_height: float = 1.2,
        fov: float = 35.0,
        shadows: bool = True,
        wrist_camera: bool = False,
        wrist_image_size: Sequence[int] = (160, 120),
        base: Sequence[float] = (-0.52, 0.0, 0.0),
        reach: Sequence[float] = (0.25, 0.78),
        gripper_force: float = 40.0,
        gripper_speed: float = 0.1,
        finger_friction: float = 1.5,
        object_friction: float = 1.0,
        object_mass: float = 0.15,
        rolling_friction: float = 0.002,
        approach_speed: float = 0.15,
        transit_speed: float = 0.5,
        safe_height: float = 0.25,
        video_size: Sequence[int] = (320, 240),
        video_every: int = 48,
        grasp: str = "antipodal",
        ggcnn_weights: str | None = None,
        device: str | None = None,
        move_time_limit: float = DEFAULT_TIME_LIMIT,
    ) -> None:
        if renderer not in RENDERERS:
            raise ConfigError(f"robot.renderer={renderer!r} is not valid; use one of: {', '.join(RENDERERS)}")
        for name, value in (("time_step", time_step), ("camera_height", camera_height), ("fov", fov),
                            ("gripper_force", gripper_force), ("approach_speed", approach_speed),
                            ("transit_speed", transit_speed), ("safe_height", safe_height),
                            ("object_mass", object_mass), ("move_time_limit", move_time_limit)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ConfigError(f"robot.{name}={value!r} must be a positive number")
        self.renderer = renderer
        self.time_step = float(time_step)
        self.solver_iterations = int(solver_iterations)
        self.image_size = _size(image_size, "image_size")
        self.camera_height, self.fov, self.shadows = float(camera_height), float(fov), bool(shadows)
        self.use_wrist_camera = bool(wrist_camera)
        self.wrist_image_size = _size(wrist_image_size, "wrist_image_size")
        if len(list(base)) != 3:
            raise ConfigError(f"robot.base={base!r} must be [x, y, z] in metres")
        self.base = tuple(float(v) for v in base)
        r = list(reach)
        if len(r) != 2 or not 0 <= float(r[0]) < float(r[1]):
            raise ConfigError(f"robot.reach={reach!r} must be [near, far] metres with 0 <= near < far")
        self.reach = (float(r[0]), float(r[1]))
        self.gripper_force, self.gripper_speed = float(gripper_force), float(gripper_speed)
        self.finger_friction, self.object_friction = float(finger_friction), float(object_friction)
        self.object_mass, self.rolling_friction = float(object_mass), float(rolling_friction)
        self.approach_speed, self.transit_speed = float(approach_speed), float(transit_speed)
        self.safe_height = float(safe_height)
        self.move_time_limit = float(move_time_limit)
        if not math.isfinite(self.move_time_limit):
            raise ConfigError(f"robot.move_time_limit={move_time_limit!r} must be a finite number of seconds")
        self.video_size = _size(video_size, "video_size")
        self.video_every = max(1, int(video_every))
        if grasp not in GRASPS:
            raise ConfigError(f"robot.grasp={grasp!r} is not valid; use one of: {', '.join(GRASPS)}")
        self.grasp_method = grasp
        self._grasper: Any = None
        if grasp == "ggcnn":
            if not ggcnn_weights:
                raise ConfigError("robot.grasp=ggcnn needs the network's weights: robot.ggcnn_weights=PATH",
                                  hint="a GG-CNN state dict (.pt/.safetensors), or use robot.grasp=antipodal")
            from objm_robots.ggcnn import GGCNNGrasper

            # Loaded now, so that absent or wrong weights fail before any episode runs.
            self._grasper = GGCNNGrasper(ggcnn_weights, device=str(device or "cpu"))
        self.timer = StageTimer()
        self.steps = 0
        self.world: World | None = None
        self.arm: PandaArm | None = None
        self.gripper: Gripper | None = None
        self.record = False
        self.frames: list[np.ndarray] = []
        self.wrist_frames: list[np.ndarray] = []
        self._objects: list[int] = []
        #: Why the last :meth:`plan_grasp` gave no grasp (None after one that gave a grasp).
        self.grasp_failure: str | None = None

    # ---------------------------------------------------------------- episode lifecycle
    def reset(self, catalogue: Catalogue, table: Table, *, record: bool = False) -> World:
        """Start a fresh simulation: a new client, the table, the robot at home, no objects.

        Args:
            catalogue: the object catalogue the task draws from.
            table: the table geometry.
            record: capture video frames while physics runs.

        Returns:
            The new :class:`~objm_robots.world.World` (the task arranges objects in it).
        """
        self.close()
        self.timer = StageTimer()
        self.steps = 0
        self.record, self.frames, self.wrist_frames = bool(record), [], []
        # The EGL plugin renders only bodies created after it is loaded: load it first.
        world = World(catalogue, table, mesh_mass_at_centre=True,
                      on_connect=load_egl if self.renderer == "egl" else None)
        cid = world.client
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self.time_step, numSolverIterations=self.solver_iterations,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        p.changeDynamics(world.table_body, -1, lateralFriction=self.object_friction, physicsClientId=cid)
        self.world = world
        self.arm = PandaArm(cid, self.base)
        self.gripper = Gripper(cid, self.arm.body, force=self.gripper_force, speed=self.gripper_speed,
                               friction=self.finger_friction)
        self.camera = overhead_camera(self.image_size, self.camera_height, self.fov, table.top_z)
        self.video_camera = video_camera(self.video_size, table.top_z)
        self.motion = Motion(self, time_limit=self.move_time_limit)
        self._objects = []
        return world

    def close(self) -> None:
        """Free the episode's simulation (also done by the next :meth:`reset`)."""
        if self.arm is not None:
            self.arm.close()
            self.arm = None
        if self.world is not None:
            self.world.close()
            self.world = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    @property
    def client(self) -> int:
        """The episode's pybullet client id."""
        if self.world is None:
            raise RuntimeError("PandaEnv.reset() must be called first")
        return self.world.client

    # ---------------------------------------------------------------- objects and physics
    def activate(self, bodies: Sequence[int]) -> None:
        """Make ``bodies`` the dynamic objects of the scene; every other loaded object static.

        The world parks unused objects far below the table; with physics running they
        would fall for ever, so they get zero mass (static) here.

        Args:
            bodies: body ids of the objects now on the table.
        """
        cid, world = self.client, self.world
        assert world is not None
        active = set(int(b) for b in bodies)
        for body in world.bodies.values():
            if body not in active:
                p.changeDynamics(body, -1, mass=0.0, physicsClientId=cid)
        for body in sorted(active):
            lo, hi = (np.array(x) for x in p.getAABB(body, -1, physicsClientId=cid))
            ext = np.maximum(hi - lo, 1e-3)
            m = self.object_mass
            # Inertia of the box around the object, for this mass (the URDFs' inertias belong
            # to their own masses, e.g. the 10 kg football).
            inertia = [m / 12 * (ext[1] ** 2 + ext[2] ** 2), m / 12 * (ext[0] ** 2 + ext[2] ** 2),
                       m / 12 * (ext[0] ** 2 + ext[1] ** 2)]
            p.changeDynamics(body, -1, mass=m, localInertiaDiagonal=inertia, lateralFriction=self.object_friction,
                             rollingFriction=self.rolling_friction, spinningFriction=self.rolling_friction,
                             restitution=0.0, linearDamping=0.1, angularDamping=0.1, physicsClientId=cid)
        self._objects = sorted(active)

    def step(self, n: int = 1) -> None:
        """Advance physics ``n`` fixed time steps (recording video frames if asked)."""
        cid = self.client
        for _ in range(int(n)):
            t0 = time.perf_counter()
            p.stepSimulation(physicsClientId=cid)
            self.timer.add("physics", time.perf_counter() - t0)
            self.steps += 1
            if self.record and self.steps % self.video_every == 0:
                self.frames.append(self.render(self.video_camera, shadows=False).rgb)

    def settle(self, seconds: float = 0.5, *, until_still: bool = True) -> None:
        """Step physics until the objects are still (or ``seconds`` have passed)."""
        n = int(round(seconds / self.time_step))
        for k in range(n):
            self.step()
            if until_still and k % 12 == 11 and self._still():
                return

    def _still(self, tol: float = 2e-3) -> bool:
        cid = self.client
        for body in self._objects:
            lin, ang = p.getBaseVelocity(body, physicsClientId=cid)
            if np.linalg.norm(lin) > tol or np.linalg.norm(ang) > 20 * tol:
                return False
        return True

    # ---------------------------------------------------------------- sensing
    def render(self, camera: Any, *, shadows: bool | None = None) -> Render:
        """Render the scene from ``camera`` (timed as rendering).

        Args:
            camera: a :class:`~objm_robots.world.Camera`.
            shadows: override the environment's shadow setting.

        Returns:
            The :class:`~objm_robots.world.Render` (its ``seg`` holds body ids).
        """
        assert self.world is not None
        t0 = time.perf_counter()
        out = render_view(self.world, camera, self.renderer, self.shadows if shadows is None else shadows)
        self.timer.add("rendering", time.perf_counter() - t0)
        return out

    def observe(self) -> Render:
        """An overhead RGB-D image of the table (send the arm :meth:`home` first)."""
        return self.render(self.camera)

    def observe_wrist(self) -> Render:
        """An RGB-D image from the camera on the hand, looking along the fingers."""
        assert self.arm is not None
        pos, orn = self.arm.link_pose(8)
        return self.render(wrist_camera(self.wrist_image_size, pos, orn), shadows=False)

    def plan_grasp(self, depth: np.ndarray, mask: np.ndarray, camera: Any, table_z: float) -> Grasp | None:
        """A top-down grasp of the object under ``mask`` (the configured method).

        Args:
            depth: H×W metric depth.
            mask: the object's H×W bool mask.
            camera: the camera of ``depth``.
            table_z: height of the table top.

        Returns:
            The :class:`~objm_robots.grasping.Grasp`, or ``None`` if none fits the hand or
            the method's output is not finite (a failed grasp; :attr:`grasp_failure` says why).
        """
        if self._grasper is not None:
            grasp = self._grasper(depth, mask, camera, table_z)
            why = self._grasper.failure or "GG-CNN found no grasp on the object"
        else:
            grasp = antipodal_grasp(depth, mask, camera, table_z=table_z)
            why = "no grasp fits the gripper"
        if grasp is not None and not grasp.finite():
            grasp, why = None, "the grasp has non-finite values"
        self.grasp_failure = None if grasp is not None else why
        return grasp

    # ---------------------------------------------------------------- primitives
    def home(self) -> bool:
        """Move the arm to its tucked pose, out of the overhead camera's view (False if refused)."""
        return self.motion.joints(HOME, speed=1.5)

    def pick(self, position: Sequence[float], yaw: float, opening: float) -> bool:
        """Top-down grasp: pre-shape, approach from above, descend, close, lift.

        Args:
            position: world position of the grasp point between the finger pads.
            yaw: direction the fingers close along (radians).
            opening: finger opening before closing (metres).

        Returns:
            True if something is held after lifting (the fingers did not close fully),
            False if the grasp missed or the pose is unreachable, not finite or too far
            (``motion.failure`` says why).
        """
        assert self.gripper is not None
        self.motion.failure = None
        x, y, z = (float(v) for v in position)
        top = self.world.table.top_z + self.safe_height  # type: ignore[union-attr]
        self.gripper.open(min(MAX_WIDTH, opening))
        if not self.motion.line((x, y, top), yaw, self.transit_speed):
            return False
        if self.use_wrist_camera:
            self.wrist_frames.append(self.observe_wrist().rgb)
        if not self.motion.line((x, y, z), yaw, self.approach_speed):
            self.motion.line((x, y, top), yaw, self.approach_speed)
            return False
        self.gripper.close()
        self._wait_fingers()
        self.motion.line((x, y, top), yaw, self.approach_speed)
        return self.holding()

    def place(self, position: Sequence[float], yaw: float, release_width: float) -> bool:
        """Carry what is held to ``position`` at the safe height, lower it, open, retreat.

        Args:
            position: world position the grasp point is lowered to.
            yaw: finger closing direction while placing (radians).
            release_width: finger opening to release to (metres; a little wider than the object).

        Returns:
            False if the place pose is unreachable (the object is still held), else True.
        """
        assert self.gripper is not None
        self.motion.failure = None
        x, y, z = (float(v) for v in position)
        top = self.world.table.top_z + self.safe_height  # type: ignore[union-attr]
        if not self.motion.line((x, y, top), yaw, self.transit_speed):
            return False
        if not self.motion.line((x, y, z), yaw, self.approach_speed):
            return False
        self.gripper.open(min(MAX_WIDTH, release_width))
        self._wait_fingers(0.4)
        self.motion.line((x, y, top), yaw, self.approach_speed)
        return True

    def holding(self, min_width: float = 0.004) -> bool:
        """Whether the closed fingers are held apart by something."""
        assert self.gripper is not None
        return self.gripper.width() > min_width

    def _wait_fingers(self, seconds: float = 0.6) -> None:
        """Step until the fingers stop moving (contact or target reached)."""
        assert self.gripper is not None
        last = self.gripper.width()
        for k in range(int(round(seconds / self.time_step))):
            self.step()
            if k % 6 == 5:
                w = self.gripper.width()
                if abs(w - last) < 2e-4 and k > 24:
                    return
                last = w

    def reachable(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether the hand reaches straight down to table points (x, y) (vectorised)."""
        d = np.hypot(np.asarray(x) - self.base[0], np.asarray(y) - self.base[1])
        return (d >= self.reach[0]) & (d <= self.reach[1])

    # ---------------------------------------------------------------- ground truth
    def objects(self) -> list[int]:
        """Body ids of the dynamic objects on the table."""
        return list(self._objects)


def _size(value: Sequence[int], name: str) -> tuple[int, int]:
    vals = list(value) if not isinstance(value, str) else []
    if len(vals) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 16 for v in vals):
        raise ConfigError(f"robot.{name}={value!r} must be [width, height], two integers >= 16")
    return int(vals[0]), int(vals[1])

