"""Building sim problems on a warm cache beside the method's own work, colour_hist (goal: <= 2 ms a problem).

Issue 17, goal 1: problem building >= 5x faster on a warm cache, <= 2 ms a problem for
colour_hist on sim at 5,000 problems, so that similarity + assignment is at least half of
the run. Three things, measured side by side on the same N problems (the default dataset:
8-way, 320×240, same_instance/easy, seed 0), as medians over alternating repeats:

- previous path: building each problem as objm did before the problem cache, and still does
  when the cache lacks a problem (:meth:`SimDataset.build_problem`): plan both scenes, read
  both renders from the render cache (zlib, checksum) and cut the crops;
- problem cache: :meth:`SimDataset.problems` on a warm cache — one verified file a problem;
- similarity + assignment: colour_hist's S and the Hungarian assignment (with the score) of
  the same problems, chunk by chunk, as ``objm run`` does (its :class:`ChunkScorer`).

The two building paths must give identical problems (ids, crop keys, pixels, masks, boxes):
the script checks that for every problem and says so.

The caches are objm's own (``$OBJM_CACHE_DIR``, default ``~/.cache/objm``), or ``--cache-dir``:
a first run renders the scenes the render cache lacks (at ~25 scenes/s, two a problem:
minutes for 5,000 problems) and stores the problems; it is untimed and says what it did.

Usage::

    python benchmarks/problem_building.py --quick         # 500 problems
    python benchmarks/problem_building.py                 # 5,000 problems (the goal's)
    python benchmarks/problem_building.py --problems 2000 --repeats 5
"""

from __future__ import annotations

import argparse
import hashlib
import os
import time

from _common import Goal, Record, alternating_medians, machine, median, print_records

GOAL_MS, GOAL_SPEEDUP, GOAL_SHARE, GOAL_PROBLEMS = 2.0, 5.0, 0.5, 5000

#: The whole command before the problem cache, as measured (labelled, not re-measured here: the
#: "previous path" side is this script's in-process reference). Issue 17's figures, and three runs
#: of the code before the change on the shared 2-core machine (load ~5-6), alternating with three of
#: the code after it (those: 13.4, 15.7 and 18.4 s in all, building 3.0, 3.4 and 4.3 s).
BEFORE = {
    "date": "2026-12-15",
    "command": "objm run matcher=colour_hist n_problems=5000 plots=false (warm render cache)",
    "figures": "issue 17: 58 s in all, 50 s building (10 ms a problem), 5.5 s similarity, 0.2 s assignment; "
               "measured again: 94, 95 and 111 s in all, building 79, 81 and 94 s (16-19 ms a problem)",
}


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--problems", type=int, default=GOAL_PROBLEMS)
    p.add_argument("--quick", action="store_true", help="500 problems")
    p.add_argument("--repeats", type=int, default=3, help="alternating repeats; the median is reported")
    p.add_argument("--chunk-size", type=int, default=256, help="problems per chunk (objm run's chunk_size)")
    p.add_argument("--check", type=int, default=1000, help="problems whose two builds are compared (untimed)")
    p.add_argument("--cache-dir", default=None,
                   help="objm cache folder to use (default: $OBJM_CACHE_DIR or ~/.cache/objm)")
    return p


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``quick``: 500 problems)."""
    return measure(parser().parse_args(["--quick"] if quick else []))


def main() -> None:
    print_records(measure(parser().parse_args()))


def _digest(problem) -> str:
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{problem.id}|{problem.match_by}|{sorted(problem.meta.items())}".encode())
    for side in (problem.source, problem.target):
        h.update(b"|")
        for c in side:
            h.update(f"{c.key}|{c.label}|{c.instance}|{c.box}|{c.image.shape}".encode())
            h.update(c.image.tobytes())
            h.update(c.mask.tobytes())
    return h.hexdigest()


def measure(args: argparse.Namespace) -> list[Record]:
    """Warm the caches, measure the three sides, print the detail lines, return the records."""
    if args.cache_dir:
        os.environ["OBJM_CACHE_DIR"] = str(args.cache_dir)
    from objm.commands.scoring import ChunkScorer
    from objm.registry import create_matcher, create_plugin
    from objm.runs.timer import StageTimer
    from objm_datasets.sim import SimDataset

    n = 500 if args.quick else int(args.problems)
    seed = 0
    ds = SimDataset(n_problems=n)
    print(f"# problem building: sim (8-way, 320×240, same_instance/easy), {n:,} problems, colour_hist + Hungarian; "
          f"median of {args.repeats} alternating repeats")
    print(f"# {machine()}")

    t = time.perf_counter()
    problems = list(ds.problems(seed))  # warm-up: renders and stores what the caches lack
    print(f"warm-up: {time.perf_counter() - t:.1f} s ({ds.renders} scenes rendered, "
          f"{ds.problems_from_cache} of {n} problems already in the problem cache)")

    matcher, assigner = create_matcher("colour_hist"), create_plugin("assigner", "hungarian")
    scorer = ChunkScorer(matcher=matcher, assigner=assigner, matcher_name="colour_hist", plots=None,
                         timer=StageTimer(), records={})
    fresh = SimDataset(n_problems=n)  # another dataset, as another run has (its problem keys' prefix made once)
    fresh.problem_key(0, seed)

    def previous() -> None:
        for i in range(n):
            ds.build_problem(i, seed)

    def cached() -> None:
        before = fresh.problems_from_cache
        problems[:] = list(fresh.problems(seed))
        if fresh.problems_from_cache - before != n:
            raise RuntimeError(f"only {fresh.problems_from_cache - before} of {n} problems came from the problem cache")

    def similarity_assignment() -> None:
        for a in range(0, n, args.chunk_size):
            chunk = problems[a:a + args.chunk_size]
            scorer.prepare(chunk)
            batch = scorer.similarities(chunk)
            for k, problem in enumerate(chunk):
                scorer.match(problem, batch[k] if batch is not None else None)

    # Untimed: the two paths give the same problems (every one, up to --check problems).
    cached()
    checked = min(n, args.check)
    identical = all(_digest(ds.build_problem(i, seed)) == _digest(problems[i]) for i in range(checked))
    times = alternating_medians({"previous path": previous, "problem cache": cached,
                                 "similarity + assignment": similarity_assignment}, args.repeats, warmup=False)
    prev, now, method = (1e3 * median(times[k]) / n for k in ("previous path", "problem cache",
                                                               "similarity + assignment"))
    speedup, share_now, share_prev = prev / now, method / (now + method), method / (prev + method)
    print(f"previous path (plan + render cache + crops) {prev:7.2f} ms/problem   "
          f"building / (similarity + assignment) = {prev / method:5.2f}")
    print(f"problem cache                               {now:7.2f} ms/problem   "
          f"building / (similarity + assignment) = {now / method:5.2f}")
    print(f"similarity + assignment (colour_hist)       {method:7.2f} ms/problem")
    print(f"speed-up of building: {speedup:.1f}x (goal >= {GOAL_SPEEDUP:g}x); similarity + assignment share of "
          f"build + match: {share_prev:.0%} before -> {share_now:.0%} now (goal >= {GOAL_SHARE:.0%}); "
          f"identical problems (first {checked:,}): {identical}")
    print(f"before (measured {BEFORE['date']}, not by this run): {BEFORE['command']}: {BEFORE['figures']}")
    notes = (f"{n:,} problems, sim default (8-way 320x240), warm caches, median of {args.repeats} alternating; "
             f"identical problems (first {checked:,}): {identical}")
    return [
        Record(name="problem building, warm cache", figure=now, unit="ms/problem",
               goal=Goal(f"<= {GOAL_MS:g} ms a problem (colour_hist, sim, {GOAL_PROBLEMS:,} problems)", GOAL_MS, "<="),
               ratio=speedup, ratio_of="previous path / problem cache", notes=notes),
        Record(name="problem building speed-up", figure=speedup, unit="x",
               goal=Goal(f">= {GOAL_SPEEDUP:g}x faster than the previous path", GOAL_SPEEDUP, ">="),
               ratio=speedup, ratio_of="previous path / problem cache", notes=notes),
        Record(name="similarity + assignment share of building + matching", figure=share_now, unit="",
               goal=Goal(f">= {GOAL_SHARE:g} of the run", GOAL_SHARE, ">="),
               ratio=now / method, ratio_of="building / (similarity + assignment)", notes=notes),
        Record(name="previous path (plan + render cache + crops)", figure=prev, unit="ms/problem",
               ratio=prev / method, ratio_of="building / (similarity + assignment)", notes=notes),
        Record(name="similarity + assignment (colour_hist, Hungarian)", figure=method, unit="ms/problem",
               notes=notes),
    ]


if __name__ == "__main__":
    main()
