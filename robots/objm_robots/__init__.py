"""objm's simulated robot: a Franka Panda in PyBullet that rearranges a table to match a goal image.

- :mod:`~objm_robots.world`: the simulated world (catalogue, scenes, cameras, rendering).
- :mod:`~objm_robots.panda`: the ``pybullet_panda`` robot backend — the environment
  (:class:`~objm_robots.panda.env.PandaEnv`), the arm and its IK, the coupled gripper,
  the cameras.
- :mod:`~objm_robots.tasks`: the base task and the rearrangement task.
- :mod:`~objm_robots.grasping`: top-down grasps from depth and a mask, antipodal or GG-CNN
  (user weights); the gripper's width is an argument.
- :mod:`~objm_robots.planning`: the mask-based collision planner (pure functions).
- :mod:`~objm_robots.perception`, :mod:`~objm_robots.policy`, :mod:`~objm_robots.episode`,
  :mod:`~objm_robots.runner`: from images to moves, one episode, and ``objm rearrange``'s run.

Importing this package imports nothing heavy; PyBullet loads with the submodules that use it.
"""
