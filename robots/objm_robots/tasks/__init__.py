"""Robot tasks: one base class (:class:`~objm_robots.tasks.base.Task`: reset, reward, done,
oracle) and one short module per task (:mod:`~objm_robots.tasks.rearrange`), with the
rearrangement's open-world scenes (:mod:`~objm_robots.tasks.open_world`: distractors, missing
goal objects, the bin) and their counting (:mod:`~objm_robots.tasks.open_world_metrics`)."""

from objm_robots.tasks.base import OracleTarget, Task
from objm_robots.tasks.rearrange import RearrangeTask

__all__ = ["OracleTarget", "RearrangeTask", "Task"]
