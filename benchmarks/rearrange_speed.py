"""Benchmark rearrangement episodes: seconds an episode and its split, shipped beside the earlier settings.

    python benchmarks/rearrange_speed.py                      # one 6-object episode with each settings
    python benchmarks/rearrange_speed.py --episodes 3         # episodes 0-2 of each, in alternating order
    python benchmarks/rearrange_speed.py --no-before          # the shipped settings only
    python benchmarks/rearrange_speed.py --objects 10 --segmenter depth_tabletop --image-size 640 480

Runs episodes with ``matcher=ground_truth`` and ``segmenter=sim_ground_truth`` (unless told
otherwise) and the tiny renderer, as ``objm rearrange`` would, twice over: with the shipped
robot settings and with the earlier ones (``objm_robots.panda.settings.EARLIER_SPEED_SETTINGS``:
100 solver iterations, no sleeping, both IK half turns and 12 restarts at every waypoint), the
same episodes side by side in alternating order (A B, B A, …) so that a neighbour's load falls
on both. For each episode it prints the wall seconds, the process's CPU seconds, the stages'
seconds (physics, rendering, perception, matching, planning, and planning's inverse-kinematics
part), the simulated seconds and the objects in place.

The goal (issue 17, goal 6) is at most 8 s a 6-object episode on 2 cores, with the objects in
place unchanged. The episode runs in one process on one core, so on an otherwise idle machine
its wall time is its CPU time; on a machine shared with other work the wall time is longer, and
the CPU seconds are the figure to compare with the goal (both are printed and recorded). The
split is physics (``stepSimulation``), IK (the hand lines' inverse kinematics) and other
(rendering, perception, the mask planner, matching and Python around them).

``run_all.py`` runs one 6-object episode of each with ``--quick``, three without.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

from _common import Goal, Record, print_records

GOAL_S = 8.0  # issue 17, goal 6
STAGES = ("physics", "rendering", "perception", "matching", "planning", "ik")
#: Seconds a 6-object episode took with the earlier settings on 2 cores when the goal was set
#: (issue 17: 15-23 s, ~9 s physics and ~4.5 s planning).
ISSUE_BEFORE_S = "15-23 s"


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=6, help="objects per scene (default 6)")
    ap.add_argument("--episodes", type=int, default=1, help="episodes to run with each settings (default 1)")
    ap.add_argument("--setting", default="same_instance", choices=("same_instance", "cross_instance"))
    ap.add_argument("--segmenter", default="sim_ground_truth", help="segmenter plugin (default sim_ground_truth)")
    ap.add_argument("--matcher", default="ground_truth", help="matcher plugin (default ground_truth)")
    ap.add_argument("--image-size", type=int, nargs=2, default=None, metavar=("W", "H"),
                    help="overhead camera size (default: the robot config's, 480 360)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-before", action="store_true",
                    help="skip the earlier settings (no side-by-side ratio)")
    return ap


def run(quick: bool) -> list[Record]:
    """The records of one measurement: one 6-object episode of each settings with ``--quick``, three without."""
    return measure(parser().parse_args(["--episodes", "1" if quick else "3"]))


def main() -> None:
    print_records(measure(parser().parse_args()))


class _Side:
    """One settings' environment and the episodes measured with it."""

    def __init__(self, name: str, env_kwargs: dict[str, Any]) -> None:
        from objm.registry import create_plugin

        self.name = name
        self.env = create_plugin("robot", "pybullet_panda", **env_kwargs)
        self.episodes: list[dict[str, Any]] = []

    def run(self, task: Any, parts: tuple[Any, Any, Any], seed: int, index: int) -> dict[str, Any]:
        from objm_robots.episode import run_episode

        t0, c0 = time.perf_counter(), time.process_time()
        rec, _ = run_episode(self.env, task, *parts, seed=seed, index=index)
        out = {"index": index, "wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
               "stages": {s: self.env.timer.seconds.get(s, 0.0) for s in STAGES},
               "sim_s": rec["steps"] * self.env.time_step, "steps": rec["steps"],
               "in_place": [o["label"] for o in rec["objects"] if o["success"]],
               "n_objects": rec["n_objects"]}
        self.episodes.append(out)
        return out

    def mean(self, key: str) -> float:
        return statistics.fmean(e[key] for e in self.episodes)

    def split(self) -> dict[str, float]:
        """Mean seconds of physics, IK and the rest of an episode (wall clock)."""
        physics = statistics.fmean(e["stages"]["physics"] for e in self.episodes)
        ik = statistics.fmean(e["stages"]["ik"] for e in self.episodes)
        return {"physics": physics, "IK": ik, "other": self.mean("wall") - physics - ik}

    def summary(self) -> str:
        wall = self.mean("wall")
        parts = ", ".join(f"{k} {v:.2f} s ({100 * v / wall:.0f} %)" for k, v in self.split().items())
        placed = sum(len(e["in_place"]) for e in self.episodes)
        total = sum(e["n_objects"] for e in self.episodes)
        return (f"{self.name}: {wall:.2f} s an episode (CPU {self.mean('cpu'):.2f} s; {parts}); "
                f"{placed}/{total} objects in place")


def _row(name: str, e: dict[str, Any]) -> str:
    st = e["stages"]
    return (f"{name:>8} {e['index']:>3} {e['wall']:>7.2f}s {e['cpu']:>7.2f}s "
            + " ".join(f"{st[s]:>9.2f}s" for s in STAGES)
            + f" {e['sim_s']:>6.1f}s {e['steps']:>6} {len(e['in_place']):>4}/{e['n_objects']:<3}")


def measure(args: argparse.Namespace) -> list[Record]:
    """Run the episodes (each settings in turn, alternating), print the detail lines, return the records."""
    from objm.registry import create_plugin
    from objm_robots.panda.settings import EARLIER_SPEED_SETTINGS
    from objm_robots.tasks.rearrange import RearrangeTask

    env_kwargs = {"image_size": tuple(args.image_size)} if args.image_size else {}
    task = RearrangeTask(n_objects=args.objects, setting=args.setting)
    parts = (create_plugin("segmenter", args.segmenter), create_plugin("matcher", args.matcher),
             create_plugin("assigner", "hungarian"))
    now = _Side("now", env_kwargs)
    sides = [now] if args.no_before else [now, _Side("before", {**env_kwargs, **EARLIER_SPEED_SETTINGS})]
    load0 = _load()
    print(f"{args.objects} objects, {args.setting}, segmenter={args.segmenter}, matcher={args.matcher}, "
          f"renderer={now.env.renderer}, image {now.env.image_size[0]}x{now.env.image_size[1]}; "
          f"before = robot." + " robot.".join(f"{k}={_yaml(v)}" for k, v in EARLIER_SPEED_SETTINGS.items()))
    print(f"{'settings':>8} {'ep':>3} {'wall':>8} {'cpu':>8} " + " ".join(f"{s:>10}" for s in STAGES)
          + f" {'sim':>7} {'steps':>6} {'in place':>8}")
    for i in range(args.episodes):
        for side in (sides if i % 2 == 0 else sides[::-1]):
            print(_row(side.name, side.run(task, parts, args.seed, i)), flush=True)
    for side in sides:
        side.env.close()
    load = f"1-min load {load0} before, {_load()} after, on {os.cpu_count()} cores"
    for side in sides:
        print(side.summary())
    wall, cpu = now.mean("wall"), now.mean("cpu")
    print(f"goal: <= {GOAL_S:g} s a {args.objects}-object episode: {wall:.2f} s wall "
          f"({wall / GOAL_S:.2f} of the goal), {cpu:.2f} s CPU ({cpu / GOAL_S:.2f} of the goal); {load}")
    split = ", ".join(f"{k} {v:.2f} s" for k, v in now.split().items())
    notes = f"mean of {len(now.episodes)}, {args.setting}, {split}; {load}"
    before = sides[1] if len(sides) > 1 else None
    speedup = speedup_cpu = None
    if before is not None:
        speedup, speedup_cpu = before.mean("wall") / wall, before.mean("cpu") / cpu
        same = [e["in_place"] == b["in_place"] for e, b in zip(now.episodes, before.episodes)]
        print(f"before (earlier settings, same episodes): {before.mean('wall'):.2f} s wall, {before.mean('cpu'):.2f} s "
              f"CPU: {speedup:.2f}x wall, {speedup_cpu:.2f}x CPU faster now; the same objects in place in "
              f"{sum(same)}/{len(same)} episodes (the issue's figure before: {ISSUE_BEFORE_S})")
        notes += (f"; before {before.mean('wall'):.2f} s wall / {before.mean('cpu'):.2f} s CPU, same objects in place "
                  f"in {sum(same)}/{len(same)} episodes")
    six = args.objects == 6
    goal = Goal(f"<= {GOAL_S:g} s a 6-object episode on 2 cores", GOAL_S, "<=") if six else None
    records = [
        Record(f"{args.objects}-object episode, wall", wall, "s", goal, ratio=speedup,
               ratio_of="before / now (side by side)" if speedup else "", notes=notes),
        Record(f"{args.objects}-object episode, CPU", cpu, "s", goal, ratio=speedup_cpu,
               ratio_of="before / now (side by side)" if speedup_cpu else "",
               notes="process CPU seconds: the wall time on an otherwise idle core"),
    ]
    if before is not None:
        bsplit = ", ".join(f"{k} {v:.2f} s" for k, v in before.split().items())
        records.append(Record(f"{args.objects}-object episode with the earlier settings, wall", before.mean("wall"),
                              "s", notes=f"CPU {before.mean('cpu'):.2f} s; {bsplit}"))
    return records


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except (AttributeError, OSError):
        return "?"


def _yaml(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


if __name__ == "__main__":
    main()
