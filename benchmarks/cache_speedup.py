"""A 2,000-problem 8-way CLIP-SemFeat-N run: objm vs embedding every crop of every problem (goal >= 5x).

LVIS-like problems (the paper's recipe: N labels, two different crops per label) are
drawn from a pool of crops, so crops recur across problems as they do in the paper's
20,000-problem benchmark. Measured side by side in one run, with one model:

- straightforward: for each problem, embed its 8 source and 8 target crops, compute
  ``S = C_t C_sᵀ`` and the Hungarian assignment (label text features computed once —
  only the crops are re-embedded);
- objm, cold cache: the pipeline's loop — chunks of 256 problems, ``matcher.prepare``
  with each chunk's unique crops (batched, through the on-disk embedding cache), then
  per-problem ``similarity`` and Hungarian;
- objm, rerun: the same again in a new process-like matcher (cache warm: 0 crops embedded).

Accuracy is the paper's, computed for all three; the assignments must be identical.

Usage::

    python benchmarks/cache_speedup.py                               # ViT-B-32 (use a GPU)
    python benchmarks/cache_speedup.py --model objm-tiny-clip        # minutes on a CPU

``run_all.py`` runs ViT-B-32 where a GPU is visible, else ``objm-tiny-clip`` (100 problems
with ``--quick``): on a CPU the cache's speed-up is measured, not the model's speed.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from _common import Goal, Record, crop_pool, machine, print_records, problems_from_pool, timed, use_temporary_cache

GOAL_SPEEDUP = 5.0
#: The scale the goal is set for (``--full``, and this script's default).
FULL_PROBLEMS = 2000


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="ViT-B-32", help="open_clip architecture (random weights)")
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--n-way", type=int, default=8)
    parser.add_argument("--classes", type=int, default=40, help="pool classes (the paper's LVIS subset: 40)")
    parser.add_argument("--per-class", type=int, default=45, help="pool crops per class")
    parser.add_argument("--chunk-size", type=int, default=256, help="the pipeline's chunk_size")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--device", default="auto")
    return parser


def run(quick: bool) -> list[Record]:
    """The records of one measurement: ViT-B-32 on a GPU, else the tiny model; ``--quick``: 100 problems."""
    import torch

    model = "ViT-B-32" if torch.cuda.is_available() else "objm-tiny-clip"
    return measure(parser().parse_args(["--model", model, "--problems", "100" if quick else "2000"]))


def main() -> None:
    print_records(measure(parser().parse_args()))


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""

    from objm.method.assignment import hungarian_assignment
    from objm.method.metrics import score_problem
    from objm.method.similarity import semantic_similarity
    from objm_plugins.extractors.clip import ClipExtractor
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    if args.model == "objm-tiny-clip":
        from tiny_models import register_tiny_clip

        register_tiny_clip(Path(tempfile.mkdtemp()))
    use_temporary_cache("speedup")
    pool = crop_pool(args.classes, args.per_class)
    problems = problems_from_pool(pool, args.problems, args.n_way)
    unique = len({c.key for p in problems for c in (*p.source, *p.target)})
    ext = ClipExtractor(model=args.model, pretrained=None, allow_random_weights=True, device=args.device,
                        batch_size=args.batch_size)
    ext.encode_images(pool[0][:2])  # build the model outside the timings (both sides share it)
    texts = ClipSemFeatMatcher.from_extractor(ext, cache=False)  # label features, computed once for the baseline

    def score(assignments: list[np.ndarray]) -> tuple[float, list[list[int]]]:
        correct = valid = 0
        for p, a in zip(problems, assignments):
            s = score_problem(p, a)
            correct, valid = correct + s.correct, valid + s.valid
        return correct / valid, [list(map(int, a)) for a in assignments]

    def straightforward() -> list[np.ndarray]:
        out = []
        for p in problems:
            s = texts.label_features(texts.problem_labels(p.target, p.labels))
            sim = semantic_similarity(ext.encode_images(p.source), ext.encode_images(p.target), s)
            out.append(hungarian_assignment(sim))
        return out

    def objm_loop() -> tuple[list[np.ndarray], dict]:
        m = ClipSemFeatMatcher.from_extractor(ext)  # the on-disk cache of $OBJM_CACHE_DIR
        out = []
        for a in range(0, len(problems), args.chunk_size):
            chunk = problems[a:a + args.chunk_size]
            m.prepare(list({c.key: c for p in chunk for c in (*p.source, *p.target)}.values()))
            out.extend(hungarian_assignment(m.similarity(p.source, p.target, p.labels)) for p in chunk)
        return out, m.stats()

    seconds: dict[str, float] = {}
    with timed(seconds, "straightforward"):
        base = straightforward()
    with timed(seconds, "objm, cold cache"):
        cold, cold_stats = objm_loop()
    with timed(seconds, "objm, rerun"):
        warm, warm_stats = objm_loop()

    acc = {name: score(a) for name, a in (("straightforward", base), ("objm, cold cache", cold), ("objm, rerun", warm))}
    print(f"# cache speedup: {args.problems} problems, {args.n_way}-way, CLIP-SemFeat-N, {args.model} "
          f"(random weights), {ext.device}; {unique} unique crops of {2 * args.n_way * args.problems} drawn")
    print(f"# {machine()}")
    embedded = {"straightforward": 2 * args.n_way * args.problems, "objm, cold cache": cold_stats["crops_embedded"],
                "objm, rerun": warm_stats["crops_embedded"]}
    for name, t in seconds.items():
        print(f"{name:18s} {t:9.2f} s   crops embedded {embedded[name]:7d}   accuracy {100 * acc[name][0]:5.1f}%   "
              f"speed-up {seconds['straightforward'] / t:6.1f}x")
    same = acc["straightforward"][1] == acc["objm, cold cache"][1] == acc["objm, rerun"][1]
    print(f"identical assignments: {same}")
    print(f"RATIO straightforward/objm time = {seconds['straightforward'] / seconds['objm, cold cache']:.1f}x cold, "
          f"{seconds['straightforward'] / seconds['objm, rerun']:.1f}x rerun (goal >= 5x at equal accuracy, "
          f"at {FULL_PROBLEMS:,} problems)")
    drawn = 2 * args.n_way * args.problems
    notes = (f"{args.problems:,} {args.n_way}-way CLIP-SemFeat-N problems, {args.model} random weights, {ext.device}, "
             f"{unique:,} unique crops of {drawn:,} drawn; identical assignments: {same}; one run each")
    goal = Goal(f"straightforward / objm >= {GOAL_SPEEDUP:g}x", GOAL_SPEEDUP, ">=", "ratio")
    if args.problems < FULL_PROBLEMS:  # too few problems for crops to recur: the goal is the full scale's
        goal = None
        notes += (f"; the {GOAL_SPEEDUP:g}x goal is for {FULL_PROBLEMS:,} problems — here a crop is drawn "
                  f"{drawn / max(unique, 1):.2f} times on average (all that reuse can save; batching adds the rest)")
    return [Record(name, seconds[name], "s", goal, ratio=seconds["straightforward"] / seconds[name],
                   ratio_of="straightforward / objm time", notes=notes) for name in ("objm, cold cache", "objm, rerun")]


if __name__ == "__main__":
    main()
