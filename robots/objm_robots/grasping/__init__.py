"""Top-down parallel-jaw grasps from an overhead depth image and an object's mask.

- :mod:`~objm_robots.grasping.base`: the :class:`Grasp` every planner returns, the Panda
  hand's geometry, and a mask's depth geometry (:func:`mask_points`, :func:`table_height`,
  :func:`principal_axes`).
- :mod:`~objm_robots.grasping.antipodal`: :func:`antipodal_grasp` (no learning; ``robot.grasp=antipodal``).
- :mod:`~objm_robots.grasping.ggcnn`: :class:`~objm_robots.grasping.ggcnn.GGCNNGrasper`, GG-CNN
  from user-supplied weights (``robot.grasp=ggcnn``; its network needs torch, imported when built).

Every planner takes the gripper's widest opening as ``max_width`` (an argument, not an
import of the robot backend): the backend passes its gripper's.
"""

from __future__ import annotations

from objm_robots.grasping.antipodal import antipodal_grasp
from objm_robots.grasping.base import Grasp, mask_points, principal_axes, table_height

__all__ = ["Grasp", "antipodal_grasp", "mask_points", "principal_axes", "table_height"]
