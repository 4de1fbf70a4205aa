"""``pybullet_panda``: the environment — a Panda at a table, an overhead RGB-D camera, physics.

Every episode gets a fresh simulation (:meth:`PandaEnv.reset` opens a new ``p.DIRECT``
client through a new :class:`~objm_robots.world.World`) with a fixed time step, so an
episode depends only on its task and seed, never on the episodes before it.

The environment knows nothing about rearrangement: a task (:mod:`objm_robots.tasks`)
arranges the scene, and a policy drives the arm through the primitives here
(:meth:`~PandaEnv.pick`, :meth:`~PandaEnv.place`, :meth:`~PandaEnv.home`, mixed in from
:mod:`objm_robots.panda.primitives`).
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

from objm_robots.grasping import Grasp, antipodal_grasp
from objm_robots.panda.camera import load_egl, overhead_camera, render_view, video_camera, wrist_camera
from objm_robots.panda.gripper import MAX_WIDTH, Gripper
from objm_robots.panda.motion import DEFAULT_TIME_LIMIT, Motion
from objm_robots.panda.primitives import PandaPrimitives
from objm_robots.panda.robot import PandaArm
from objm_robots.panda.settings import GRASPS, SLEEP_BELOW, PandaSettings
from objm.runs.timer import StageTimer
from objm_robots.world import Catalogue, Render, Table, World
from objm_robots.world.occlusion import visible_fractions
from objm_robots.panda.pose import body_centre, centre_offset

__all__ = ["PandaEnv", "StageTimer", "GRASPS"]



class PandaEnv(PandaPrimitives):
    """The simulated Panda robot at a table (the ``pybullet_panda`` robot backend).

    Constructing it is cheap; :meth:`reset` builds each episode's simulation.

    Args: the flat ``robot.*`` keys of ``conf/robot/pybullet_panda.yaml`` (one comment each there),
    sorted into groups and documented by :mod:`objm_robots.panda.settings`
    (:class:`~objm_robots.panda.settings.PandaSettings`; :meth:`from_settings` takes the groups).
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
        video_size: Sequence[int] = (640, 480),
        video_every: int = 96,
        grasp: str = "antipodal",
        ggcnn_weights: str | None = None,
        device: str | None = None,
        move_time_limit: float = DEFAULT_TIME_LIMIT,
        video_view: str = "overhead",
        video_fov: float = 28.0,
        sleeping: bool = True,
        ik_half_turns: str = "nearer",
        ik_waypoint_restarts: int = 2,
        solver_residual_threshold: float = 1e-4,
    ) -> None:
        args = dict(locals())
        del args["self"]
        self._configure(PandaSettings.from_flat(**args))

    @classmethod
    def from_settings(cls, settings: PandaSettings) -> "PandaEnv":
        """The environment of grouped :class:`~objm_robots.panda.settings.PandaSettings`."""
        return cls(**settings.flat())

    def _configure(self, settings: PandaSettings) -> None:
        """Keep the validated settings; load GG-CNN now, so that bad weights fail before any episode."""
        self.settings = settings
        cam, phys, motion = settings.camera, settings.physics, settings.motion
        self.renderer, self.image_size, self.shadows = cam.renderer, cam.image_size, cam.shadows
        self.time_step, self.video_every = phys.time_step, cam.video_every
        self.base, self.reach = motion.base, motion.reach
        self._grasper: Any = None
        if settings.grasp.grasp == "ggcnn":
            from objm_robots.grasping.ggcnn import GGCNNGrasper

            self._grasper = GGCNNGrasper(settings.grasp.ggcnn_weights, device=str(settings.grasp.device or "cpu"),
                                         max_width=MAX_WIDTH)
        self.timer = StageTimer()
        self.steps = 0
        self.world: World | None = None
        #: The overhead camera of the episode (None before :meth:`reset`).
        self.camera: Any = None
        self.arm: PandaArm | None = None
        self.gripper: Gripper | None = None
        self.record = False
        self.frames: list[np.ndarray] = []
        self.wrist_frames: list[np.ndarray] = []
        #: Per video frame, the physics step it shows and the arm's stage then (:attr:`stage`).
        self.frame_steps: list[int] = []
        self.frame_stages: list[str] = []
        #: What the arm is doing (``settle``, ``approach``, ``descend``, ``grasp``, ``lift``, ``carry``,
        #: ``lower``, ``release``, ``retreat``, ``home``), set by the primitives, shown on the rollout video.
        self.stage = "settle"
        self._objects: list[int] = []
        self._offsets: dict[int, np.ndarray] = {}
        self._failure: str | None = None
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
        self.frame_steps, self.frame_stages, self.stage = [], [], "settle"
        # The EGL plugin renders only bodies created after it is loaded: load it first.
        world = World(catalogue, table, mesh_mass_at_centre=True,
                      on_connect=load_egl if self.renderer == "egl" else None)
        cid = world.client
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        phys = self.settings.physics
        p.setPhysicsEngineParameter(fixedTimeStep=self.time_step, numSolverIterations=phys.solver_iterations,
                                    solverResidualThreshold=phys.solver_residual_threshold,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        p.changeDynamics(world.table_body, -1, lateralFriction=self.settings.physics.object_friction, physicsClientId=cid)
        self.world = world
        self.arm = PandaArm(cid, self.base)
        self.gripper = Gripper(cid, self.arm.body, force=self.settings.gripper.gripper_force,
                               speed=self.settings.gripper.gripper_speed,
                               friction=self.settings.gripper.finger_friction)
        self.camera = overhead_camera(self.image_size, self.settings.camera.camera_height, self.settings.camera.fov,
                                      table.top_z)
        self.video_camera = self._video_camera(table.top_z)
        self.motion = Motion(self, time_limit=self.settings.motion.move_time_limit,
                             half_turns=self.settings.motion.ik_half_turns,
                             waypoint_restarts=self.settings.motion.ik_waypoint_restarts)
        self._objects = []
        self._offsets = {}
        self._failure = None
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

    @property
    def table(self) -> Table | None:
        """The table of the episode (as given to :meth:`reset`; None before it)."""
        return self.world.table if self.world is not None else None

    @property
    def failure(self) -> str | None:
        """Why the last :meth:`plan_grasp`, :meth:`pick` or :meth:`place` failed (None: it did not,
        or a pick missed without a refused move)."""
        return self._failure

    def _video_camera(self, top_z: float) -> Any:
        """The rollout video's camera (``robot.video_view``): overhead, cropped to the table, or oblique."""
        cam = self.settings.camera
        if cam.video_view == "oblique":
            return video_camera(cam.video_size, top_z)
        return overhead_camera(cam.video_size, cam.camera_height, cam.video_fov, top_z)

    @property
    def video_fps(self) -> float:
        """Frames per simulated second of the rollout video (``record=true``)."""
        return 1.0 / (self.video_every * self.time_step)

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
            m = self.settings.physics.object_mass
            # Inertia of the box around the object, for this mass (the URDFs' inertias belong
            # to their own masses, e.g. the 10 kg football).
            inertia = [m / 12 * (ext[1] ** 2 + ext[2] ** 2), m / 12 * (ext[0] ** 2 + ext[2] ** 2),
                       m / 12 * (ext[0] ** 2 + ext[1] ** 2)]
            p.changeDynamics(body, -1, mass=m, localInertiaDiagonal=inertia, lateralFriction=self.settings.physics.object_friction,
                             rollingFriction=self.settings.physics.rolling_friction, spinningFriction=self.settings.physics.rolling_friction,
                             restitution=0.0, linearDamping=0.1, angularDamping=0.1, physicsClientId=cid)
            if self.settings.physics.sleeping:
                # Awake now (a body re-posed while asleep would hang where it was put), and free to
                # fall asleep once still (robot.sleeping); the arm never sleeps, so whatever it touches wakes.
                awake = p.ACTIVATION_STATE_ENABLE_SLEEPING | p.ACTIVATION_STATE_WAKE_UP
                p.changeDynamics(body, -1, activationState=awake, sleepThreshold=SLEEP_BELOW ** 2, physicsClientId=cid)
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
                self.frame_steps.append(self.steps)
                self.frame_stages.append(self.stage)

    def settle(self, seconds: float = 0.5, *, until_still: bool = True) -> None:
        """Step physics until the objects are still (or ``seconds`` have passed)."""
        n = int(round(seconds / self.time_step))
        for k in range(n):
            self.step()
            if until_still and k % 12 == 11 and self._still():
                return

    def settle_objects(self, bodies: Sequence[int], seconds: float) -> None:
        """Make ``bodies`` the scene's objects (:meth:`activate`), let them come to rest
        (:meth:`settle`), and fix the centre of each body not seen before in this episode
        (the point :meth:`object_pose` follows).

        Args:
            bodies: body ids of the objects now on the table.
            seconds: longest physics time to let them settle.
        """
        self.activate(bodies)
        self.settle(seconds)
        for body in bodies:
            if int(body) not in self._offsets:
                self._offsets[int(body)] = centre_offset(self.client, int(body))

    def object_pose(self, body: int) -> tuple[np.ndarray, float]:
        """World ``(3,)`` centre of an object (the point fixed by :meth:`settle_objects`) and its yaw.

        Args:
            body: the object's body id.

        Returns:
            ``(centre, yaw)``; yaw (radians) is the angle of the body's x axis in the table plane.
        """
        return body_centre(self.client, int(body), self._offsets[int(body)])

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

    def observe(self, *, shadows: bool | None = None) -> Render:
        """An overhead RGB-D image of the table (send the arm :meth:`home` first).

        Args:
            shadows: override the environment's shadow setting.
        """
        return self.render(self.camera, shadows=shadows)

    def visible_fractions(self, bodies: Sequence[int], seg: np.ndarray) -> list[float]:
        """Per body, the fraction of its pixels that an overhead ``seg`` (body ids) shows.

        Each body is rendered alone from the overhead camera; the simulation's state is saved
        before and restored after, bit for bit, with no physics step between
        (:func:`objm_robots.world.occlusion.visible_fractions`).
        """
        return visible_fractions(self.client, list(bodies), seg, lambda: self.observe(shadows=False).seg)

    def observe_wrist(self) -> Render:
        """An RGB-D image from the camera on the hand, looking along the fingers."""
        assert self.arm is not None
        pos, orn = self.arm.link_pose(8)
        return self.render(wrist_camera(self.settings.camera.wrist_image_size, pos, orn), shadows=False)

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
            grasp = antipodal_grasp(depth, mask, camera, table_z=table_z, max_width=MAX_WIDTH)
            why = "no grasp fits the gripper"
        if grasp is not None and not grasp.finite():
            grasp, why = None, "the grasp has non-finite values"
        self.grasp_failure = self._failure = None if grasp is not None else why
        return grasp

    # ---------------------------------------------------------------- ground truth
    def objects(self) -> list[int]:
        """Body ids of the dynamic objects on the table."""
        return list(self._objects)
