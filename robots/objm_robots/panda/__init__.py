"""``pybullet_panda``: the Franka Panda from ``pybullet_data`` at a table.

- :mod:`~objm_robots.panda.env`: :class:`~objm_robots.panda.env.PandaEnv`, the environment
  (the ``objm.robots`` entry point): a fresh simulation per episode, physics, sensing.
- :mod:`~objm_robots.panda.primitives`: home, pick and place (mixed into ``PandaEnv``).
- :mod:`~objm_robots.panda.settings`: its settings in groups (camera, physics, gripper, motion, grasp).
- :mod:`~objm_robots.panda.pose`: object centres and yaws read from the simulation.
- :mod:`~objm_robots.panda.robot`: the arm, its inverse kinematics on a kinematic twin.
- :mod:`~objm_robots.panda.gripper`: the parallel-jaw hand, fingers coupled by a gear constraint.
- :mod:`~objm_robots.panda.motion`: straight hand lines and joint moves, stepping physics.
- :mod:`~objm_robots.panda.camera`: overhead, wrist and video cameras; ``tiny`` / ``egl`` rendering.
"""
