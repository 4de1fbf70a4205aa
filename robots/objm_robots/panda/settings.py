"""The Panda's settings, grouped: one frozen dataclass per part of ``conf/robot/pybullet_panda.yaml``.

The YAML stays flat (every ``robot.KEY=…`` override keeps its name): each field name here is
one YAML key, and :meth:`PandaSettings.from_flat` sorts the flat keys into their groups,
validating each value once (a bad one is a one-line :class:`~objm.errors.ConfigError`
naming ``robot.KEY``). :class:`~objm_robots.panda.env.PandaEnv` keeps the flat keyword
constructor (constructor defaults are the config, DESIGN.md) and reads its groups.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping, Sequence

from objm.errors import ConfigError
from objm_robots.panda.camera import RENDERERS
from objm_robots.panda.motion import DEFAULT_TIME_LIMIT
from objm_robots.panda.robot import IK_RESTARTS

__all__ = ["CameraSettings", "PhysicsSettings", "GripperSettings", "MotionSettings", "GraspSettings",
           "PandaSettings", "GRASPS", "VIDEO_VIEWS", "IK_HALF_TURNS", "SLEEP_AFTER_S", "SLEEP_BELOW",
           "EARLIER_SPEED_SETTINGS"]

#: Grasp methods of ``robot.grasp``.
GRASPS = ("antipodal", "ggcnn")
#: Views of the rollout video, ``robot.video_view``.
VIDEO_VIEWS = ("overhead", "oblique")
#: ``robot.ik_half_turns``: which of the hand's two half turns inverse kinematics solves per waypoint.
IK_HALF_TURNS = ("nearer", "both")
#: The physics and inverse-kinematics settings objm shipped before issue 17 (goal 6) made episodes
#: faster: ``robot.KEY=VALUE`` overrides that bring the earlier behaviour back
#: (``benchmarks/rearrange_speed.py`` runs them beside the shipped ones).
EARLIER_SPEED_SETTINGS: Mapping[str, Any] = MappingProxyType({
    "solver_residual_threshold": 1e-7, "sleeping": False, "ik_half_turns": "both", "ik_waypoint_restarts": 12})
#: ``robot.sleeping``: an object still for this long (simulated seconds) falls asleep (Bullet's own
#: timeout for multibodies, which pybullet does not expose) ...
SLEEP_AFTER_S = 2.0
#: ... while the norm of its linear and angular velocity (m/s and rad/s together) stays under this.
SLEEP_BELOW = 0.02


def _positive(**values: Any) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise ConfigError(f"robot.{name}={value!r} must be a positive number")


def _size(value: Sequence[int], name: str) -> tuple[int, int]:
    vals = list(value) if not isinstance(value, str) else []
    if len(vals) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 16 for v in vals):
        raise ConfigError(f"robot.{name}={value!r} must be [width, height], two integers >= 16")
    return int(vals[0]), int(vals[1])


def _set(obj: Any, **values: Any) -> None:
    for name, value in values.items():
        object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class CameraSettings:
    """Rendering and the cameras: overhead RGB-D, wrist, rollout video.

    Attributes:
        renderer: ``tiny`` (CPU TinyRenderer, deterministic, default) or ``egl``
            (pybullet's EGL plugin, hardware OpenGL where a GPU driver offers it).
        image_size: [width, height] of the overhead camera.
        camera_height: height of the overhead camera above the table top (metres).
        fov: its vertical field of view (degrees).
        shadows: render shadows (about twice the render time with ``tiny``).
        wrist_camera: also render a camera on the hand before each grasp (kept in the rollout).
        wrist_image_size: [width, height] of the wrist camera.
        video_size: [width, height] of the rollout video camera (``record=true``).
        video_every: physics steps between video frames.
        video_view: ``overhead`` (the overhead camera's pose, cropped to the table by
            ``video_fov``: the view the robot plans in) or ``oblique`` (from across the table,
            the robot in view).
        video_fov: vertical field of view of the ``overhead`` video (degrees; the overhead
            camera's ``fov`` shows the whole image, a smaller one crops around the table).
    """

    renderer: str = "tiny"
    image_size: tuple[int, int] = (480, 360)
    camera_height: float = 1.2
    fov: float = 35.0
    shadows: bool = True
    wrist_camera: bool = False
    wrist_image_size: tuple[int, int] = (160, 120)
    video_size: tuple[int, int] = (640, 480)
    video_every: int = 96
    video_view: str = "overhead"
    video_fov: float = 28.0

    def __post_init__(self) -> None:
        if self.renderer not in RENDERERS:
            raise ConfigError(f"robot.renderer={self.renderer!r} is not valid; use one of: {', '.join(RENDERERS)}")
        _positive(camera_height=self.camera_height, fov=self.fov, video_fov=self.video_fov)
        if self.video_view not in VIDEO_VIEWS:
            raise ConfigError(f"robot.video_view={self.video_view!r} is not valid; use one of: {', '.join(VIDEO_VIEWS)}")
        if not float(self.video_fov) < 180:
            raise ConfigError(f"robot.video_fov={self.video_fov!r} must be under 180 degrees")
        _set(self, image_size=_size(self.image_size, "image_size"), camera_height=float(self.camera_height),
             fov=float(self.fov), shadows=bool(self.shadows), wrist_camera=bool(self.wrist_camera),
             wrist_image_size=_size(self.wrist_image_size, "wrist_image_size"),
             video_size=_size(self.video_size, "video_size"), video_every=max(1, int(self.video_every)),
             video_fov=float(self.video_fov))


@dataclass(frozen=True)
class PhysicsSettings:
    """The simulation: fixed time step, solver, the objects' mass and friction.

    Attributes:
        time_step: physics time step (seconds); fixed, so episodes are deterministic.
        solver_iterations: most constraint solver iterations per step (more holds grasps stiffer;
            100 costs about 3 times 10 a step).
        solver_residual_threshold: the solver stops before ``solver_iterations`` once its
            least-squares residual (velocity error) is below this (pybullet's
            ``solverResidualThreshold``): a step with nothing hard to solve stops early, a grasp
            still gets every iteration it needs. ``1e-7`` (pybullet's default) was objm's earlier
            behaviour.
        object_friction: lateral friction of the objects (and the table).
        object_mass: mass given to every object (kg), so grasps do not depend on the
            assets' odd URDF masses (the football's is 10 kg).
        rolling_friction: rolling and spinning friction of objects, so balls and lying
            cylinders come to rest where they are put.
        sleeping: objects that have stayed still for :data:`SLEEP_AFTER_S` seconds (the norm
            of their linear and angular velocity under :data:`SLEEP_BELOW`) sleep, Bullet's
            deactivation: no contacts and no solver work for them until something awake touches
            them (the fingers, a carried object), which wakes them; the arm never sleeps.
            ``false``: every object is simulated at every step, objm's earlier behaviour (the
            resting objects' contacts were most of each step's cost).
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 100
    solver_residual_threshold: float = 1e-4
    object_friction: float = 1.0
    object_mass: float = 0.15
    rolling_friction: float = 0.002
    sleeping: bool = True

    def __post_init__(self) -> None:
        _positive(time_step=self.time_step, object_mass=self.object_mass)
        if isinstance(self.solver_iterations, bool) or not isinstance(self.solver_iterations, int) \
                or self.solver_iterations < 1:
            raise ConfigError(f"robot.solver_iterations={self.solver_iterations!r} must be a positive integer "
                              f"(objm's earlier default: robot.solver_iterations=100)")
        r = self.solver_residual_threshold
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r >= 0):
            raise ConfigError(f"robot.solver_residual_threshold={r!r} must be a number >= 0 "
                              f"(objm's earlier behaviour: robot.solver_residual_threshold=1e-7)")
        if not isinstance(self.sleeping, bool):
            raise ConfigError(f"robot.sleeping={self.sleeping!r} must be true or false")
        _set(self, time_step=float(self.time_step), solver_iterations=int(self.solver_iterations),
             solver_residual_threshold=float(self.solver_residual_threshold),
             object_friction=float(self.object_friction), object_mass=float(self.object_mass),
             rolling_friction=float(self.rolling_friction))


@dataclass(frozen=True)
class GripperSettings:
    """The parallel-jaw hand.

    Attributes:
        gripper_force: squeezing force of the fingers (N).
        gripper_speed: finger speed (m/s).
        finger_friction: lateral friction of the finger pads.
    """

    gripper_force: float = 40.0
    gripper_speed: float = 0.1
    finger_friction: float = 1.5

    def __post_init__(self) -> None:
        _positive(gripper_force=self.gripper_force)
        _set(self, gripper_force=float(self.gripper_force), gripper_speed=float(self.gripper_speed),
             finger_friction=float(self.finger_friction))


@dataclass(frozen=True)
class MotionSettings:
    """Where the arm stands, what it reaches, how fast and how long it moves.

    Attributes:
        base: [x, y, z] of the robot's base (the table is centred at the origin, top at z=0).
        reach: [near, far] distances from the base (metres) between which the hand reaches
            straight down to the table (measured with the IK for this arm; the planner
            skips objects outside, and a move still fails cleanly where IK does).
        approach_speed: hand speed while descending to grasp or place and lifting (m/s).
        transit_speed: hand speed between pick and place at the safe height (m/s).
        safe_height: height above the table of transit moves (metres).
        move_time_limit: longest arm move (simulated seconds); a longer one, like one to a
            non-finite or unreachable target, fails (the episode records it and goes on).
        ik_half_turns: the Panda hand looks the same turned by half a turn, so every waypoint
            of a hand line has two inverse-kinematics targets. ``nearer`` solves the one nearer
            the seed's hand (the previous waypoint's) and the other only when that one misses;
            ``both`` solves both at every waypoint and keeps the solution nearer the seed
            (objm's earlier behaviour: twice the solves, the same joint targets wherever the
            nearer one reaches).
        ik_waypoint_restarts: solver restarts (1 to :data:`~objm_robots.panda.robot.IK_RESTARTS`)
            of a hand line's intermediate waypoints, each seeded with the one before; a line's
            last waypoint, where the arm comes to rest, always gets ``IK_RESTARTS`` (12), and
            so does a waypoint that fewer restarts do not reach. The hand follows the same
            straight line either way; fewer restarts only leave the arm's elbow (the null
            space) a little nearer the seed. 12: objm's earlier behaviour.
    """

    base: tuple[float, float, float] = (-0.52, 0.0, 0.0)
    reach: tuple[float, float] = (0.25, 0.78)
    approach_speed: float = 0.15
    transit_speed: float = 0.5
    safe_height: float = 0.25
    move_time_limit: float = DEFAULT_TIME_LIMIT
    ik_half_turns: str = "nearer"
    ik_waypoint_restarts: int = 2

    def __post_init__(self) -> None:
        r = self.ik_waypoint_restarts
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= IK_RESTARTS:
            raise ConfigError(f"robot.ik_waypoint_restarts={r!r} must be an integer from 1 to {IK_RESTARTS} "
                              f"({IK_RESTARTS}: objm's earlier behaviour)")
        if self.ik_half_turns not in IK_HALF_TURNS:
            raise ConfigError(f"robot.ik_half_turns={self.ik_half_turns!r} is not valid; use one of: "
                              f"{', '.join(IK_HALF_TURNS)}")
        _positive(approach_speed=self.approach_speed, transit_speed=self.transit_speed,
                  safe_height=self.safe_height, move_time_limit=self.move_time_limit)
        if len(list(self.base)) != 3:
            raise ConfigError(f"robot.base={self.base!r} must be [x, y, z] in metres")
        r = list(self.reach)
        if len(r) != 2 or not 0 <= float(r[0]) < float(r[1]):
            raise ConfigError(f"robot.reach={self.reach!r} must be [near, far] metres with 0 <= near < far")
        if not math.isfinite(float(self.move_time_limit)):
            raise ConfigError(f"robot.move_time_limit={self.move_time_limit!r} must be a finite number of seconds")
        _set(self, base=tuple(float(v) for v in self.base), reach=(float(r[0]), float(r[1])),
             approach_speed=float(self.approach_speed), transit_speed=float(self.transit_speed),
             safe_height=float(self.safe_height), move_time_limit=float(self.move_time_limit))


@dataclass(frozen=True)
class GraspSettings:
    """How grasps are planned: ``antipodal`` (no learning) or ``ggcnn`` (its weights, its device).

    Attributes:
        grasp: ``antipodal`` (top-down antipodal grasps from depth and the mask, no
            learning) or ``ggcnn`` (GG-CNN from ``ggcnn_weights``).
        ggcnn_weights: path of a GG-CNN state dict (``.pt``/``.pth``/``.safetensors``).
        device: where GG-CNN runs (``auto``, ``cpu``, ``cuda``…); the simulation runs on the CPU.
    """

    grasp: str = "antipodal"
    ggcnn_weights: str | None = None
    device: str | None = None

    def __post_init__(self) -> None:
        if self.grasp not in GRASPS:
            raise ConfigError(f"robot.grasp={self.grasp!r} is not valid; use one of: {', '.join(GRASPS)}")
        if self.grasp == "ggcnn" and not self.ggcnn_weights:
            raise ConfigError("robot.grasp=ggcnn needs the network's weights: robot.ggcnn_weights=PATH",
                              hint="a GG-CNN state dict (.pt/.safetensors), or use robot.grasp=antipodal")


_GROUPS = {"camera": CameraSettings, "physics": PhysicsSettings, "gripper": GripperSettings,
           "motion": MotionSettings, "grasp": GraspSettings}


@dataclass(frozen=True)
class PandaSettings:
    """Every setting of ``pybullet_panda``, by group (the flat YAML keys are the fields' names)."""

    camera: CameraSettings = CameraSettings()
    physics: PhysicsSettings = PhysicsSettings()
    gripper: GripperSettings = GripperSettings()
    motion: MotionSettings = MotionSettings()
    grasp: GraspSettings = GraspSettings()

    @classmethod
    def from_flat(cls, **values: Any) -> "PandaSettings":
        """Sort flat ``robot.*`` keys into their groups (missing keys keep their defaults).

        Raises:
            ConfigError: an unknown key, or a value its group refuses.
        """
        known = {f.name: group for group, klass in _GROUPS.items() for f in dataclasses.fields(klass)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"unknown robot setting(s) {unknown}", hint=f"valid: {', '.join(sorted(known))}")
        parts: dict[str, dict[str, Any]] = {group: {} for group in _GROUPS}
        for key, value in values.items():
            parts[known[key]][key] = value
        return cls(**{group: _GROUPS[group](**parts[group]) for group in _GROUPS})

    def flat(self) -> dict[str, Any]:
        """The flat ``robot.*`` keys and values (the inverse of :meth:`from_flat`)."""
        return {k: v for group in _GROUPS for k, v in dataclasses.asdict(getattr(self, group)).items()}
