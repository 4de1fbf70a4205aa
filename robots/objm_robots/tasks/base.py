"""The base task: what a task owes the environment and the evaluation.

A task arranges a fresh simulation (:meth:`Task.reset`), scores it (:meth:`Task.reward`,
:meth:`Task.done`) and knows the answer (:meth:`Task.oracle`, the ground-truth goal
of every object), so every task can be run end to end with a scripted oracle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Task", "OracleTarget"]


@dataclass(frozen=True)
class OracleTarget:
    """Where one object must end up.

    Attributes:
        body: the object's body id in the current scene.
        label: its class.
        goal: world (x, y, z) of its goal centre.
        goal_yaw: yaw (radians) of its goal pose about the world z axis.
    """

    body: int
    label: str
    goal: tuple[float, float, float]
    goal_yaw: float


class Task:
    """Base class of robot tasks (one short subclass per task)."""

    def reset(self, env: Any, seed: int, index: int = 0) -> Any:
        """Build the episode's scene in a fresh simulation of ``env``.

        Args:
            env: the robot backend (:class:`objm.protocols.RobotBackend`).
            seed: the run's seed.
            index: the episode's index; (seed, index) alone decides the scene.

        Returns:
            What the policy is given (task-specific).
        """
        raise NotImplementedError

    def reward(self, env: Any) -> float:
        """Progress in [0, 1] (e.g. the fraction of objects in place)."""
        raise NotImplementedError

    def done(self, env: Any) -> bool:
        """Whether the task is solved."""
        raise NotImplementedError

    def oracle(self, env: Any) -> list[OracleTarget]:
        """The ground-truth goal of every object (for scripted policies and tests)."""
        raise NotImplementedError
