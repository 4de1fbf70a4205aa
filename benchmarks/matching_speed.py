"""Similarity + Hungarian assignment for 20,000 20-way problems, embeddings given (goal < 2 s on 2 CPU cores).

The matching stage alone: every crop's embedding is already known (as after
``matcher.prepare``), so this measures the similarity matrices and the assignments, for
the visual matchers (``S = v_t v_sᵀ``) and CLIP-SemFeat (-N and -K, K = 40 labels as in
the paper's LVIS subset), two ways, side by side:

- per problem: ``matcher.similarity`` then ``hungarian_assignment``, one problem at a time
  (what a matcher without ``similarity_many`` gets);
- vectorised: ``matcher.similarity_many`` over chunks of ``--chunk-size`` problems (batched
  matrix products over the problems' unique crops), then ``hungarian_assignment`` per
  problem (scipy, in C) — the pipeline's loop today (``objm run``'s scorer makes one
  ``similarity_many`` call per chunk of ``chunk_size`` = 256 problems for a matcher that has it).

Both must give identical assignments. Times are medians over alternating repeats.

Usage::

    python benchmarks/matching_speed.py                    # 20,000 problems, 20-way, d = 512
    python benchmarks/matching_speed.py --problems 5000    # the figure is also scaled to 20,000
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from _common import Goal, Record, alternating_medians, machine, median, print_records
from objm.types import Crop, MatchingProblem


class GivenEmbeddings:
    """An extractor whose image embeddings are given (a table by crop key) and text ones fixed."""

    def __init__(self, table: dict[str, np.ndarray], dim: int) -> None:
        self.table, self.dim = table, dim
        self.signature = {"extractor": "given-embeddings", "dim": dim}
        self.weights_identity = "given"

    def encode_images(self, crops):
        return np.stack([self.table[c.key] for c in crops])

    def encode_texts(self, texts):
        out = []
        for t in texts:
            seed = int.from_bytes(hashlib.blake2b(t.encode(), digest_size=4).digest(), "little")
            v = np.random.default_rng(seed).normal(size=self.dim)
            out.append(v / np.linalg.norm(v))
        return np.asarray(out, dtype=np.float32)


def build(n_problems: int, n_way: int, n_classes: int, per_class: int, dim: int, seed: int = 0):
    """LVIS-like problems over a pool of crops, and the pool's (class-clustered) embeddings."""
    rng = np.random.default_rng(seed)
    img, mask = np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), bool)
    centres = rng.normal(size=(n_classes, dim))
    pool, table = [], {}
    for c in range(n_classes):
        crops = []
        for i in range(per_class):
            key = f"given:{c}/{i}"
            v = centres[c] + 1.5 * rng.normal(size=dim)
            table[key] = (v / np.linalg.norm(v)).astype(np.float32)
            crops.append(Crop(image=img, mask=mask, label=f"class{c:03d}", instance=key, key=key))
        pool.append(crops)
    labels = [p[0].label for p in pool]
    problems = []
    for i in range(n_problems):
        classes = rng.choice(n_classes, n_way, replace=False)
        pairs = [rng.choice(per_class, 2, replace=False) for _ in classes]
        order = rng.permutation(n_way)
        source = [pool[c][p[1]] for c, p in zip(classes, pairs)]
        problems.append(MatchingProblem(id=str(i), source=[source[j] for j in order],
                                        target=[pool[c][p[0]] for c, p in zip(classes, pairs)], labels=labels))
    return problems, table


GOAL_S, GOAL_PROBLEMS = 2.0, 20_000


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=20_000)
    parser.add_argument("--n-way", type=int, default=20)
    parser.add_argument("--classes", type=int, default=40)
    parser.add_argument("--per-class", type=int, default=900, help="~36,000 crops, as the paper's LVIS subset")
    parser.add_argument("--dim", type=int, default=512, help="embedding dimension (CLIP ViT-B-32: 512)")
    parser.add_argument("--chunk-size", type=int, default=256, help="problems per similarity_many call")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats; the median is reported")
    return parser


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: 5,000 problems, the figure scaled to 20,000)."""
    return measure(parser().parse_args(["--problems", "5000"] if quick else []))


def main() -> None:
    print_records(measure(parser().parse_args()))


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    from objm.method.assignment import hungarian_assignment
    from objm.method.metrics import score_problem
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher
    from objm_plugins.matchers.visual import EmbeddingMatcher, VisualMatcher

    problems, table = build(args.problems, args.n_way, args.classes, args.per_class, args.dim)
    given = GivenEmbeddings(table, args.dim)

    class GivenVisual(EmbeddingMatcher):
        similarity = VisualMatcher.similarity

    matchers = {
        "visual (S = v_t v_s^T)": GivenVisual(given, cache=False),
        "CLIP-SemFeat-N": ClipSemFeatMatcher.from_extractor(given, labels="present", cache=False),
        "CLIP-SemFeat-K": ClipSemFeatMatcher.from_extractor(given, labels="all", cache=False),
    }
    crops = list({c.key: c for p in problems for c in (*p.source, *p.target)}.values())
    print(f"# matching speed: {args.problems} problems, {args.n_way}-way, d = {args.dim}, {len(crops)} unique crops, "
          f"embeddings given; Hungarian assignment")
    print(f"# {machine()}")
    worst = 0.0
    records: list[Record] = []
    for name, m in matchers.items():
        m.prepare(crops)  # "embeddings given": looked up before the clock starts
        m.label_features(problems[0].labels) if hasattr(m, "label_features") else None

        def per_problem():
            return [hungarian_assignment(m.similarity(p.source, p.target, p.labels)) for p in problems]

        def vectorised():
            out = []
            for a in range(0, len(problems), args.chunk_size):
                out.extend(hungarian_assignment(s) for s in m.similarity_many(problems[a:a + args.chunk_size]))
            return out

        # Medians over alternating repeats: other processes' load hits both sides alike.
        got: dict[str, list] = {}
        times = alternating_medians({"per problem": lambda: got.__setitem__("loop", per_problem()),
                                     "vectorised": lambda: got.__setitem__("vec", vectorised())},
                                    args.repeats, warmup=False)
        t_loop, t_vec = median(times["per problem"]), median(times["vectorised"])
        loop, vec = got["loop"], got["vec"]
        same = all(np.array_equal(x, y) for x, y in zip(loop, vec))
        acc = sum(score_problem(p, a).correct for p, a in zip(problems, vec)) / (args.n_way * len(problems))
        worst = max(worst, t_vec)
        print(f"{name:24s} per problem {t_loop:6.2f} s   vectorised {t_vec:6.2f} s   "
              f"speed-up {t_loop / t_vec:4.1f}x   identical assignments {same}   accuracy {100 * acc:5.1f}%")
        scale = GOAL_PROBLEMS / args.problems
        records.append(Record(
            name=f"{name}, vectorised", figure=t_vec * scale, unit=f"s / {GOAL_PROBLEMS:,} problems",
            goal=Goal(f"< {GOAL_S:g} s for {GOAL_PROBLEMS:,} {args.n_way}-way problems", GOAL_S, "<"),
            ratio=t_loop / t_vec, ratio_of="per-problem loop / vectorised time",
            notes=f"{args.problems:,} {args.n_way}-way problems" + (f" (scaled x{scale:g})" if scale != 1 else "")
                  + f", d = {args.dim}, median of {args.repeats}; identical assignments: {same}"))
    print(f"RATIO slowest vectorised matching stage / 2 s goal = {worst * GOAL_PROBLEMS / args.problems / GOAL_S:.2f} "
          f"({worst:.2f} s for {args.problems:,} problems; goal < 1)")
    return records


if __name__ == "__main__":
    main()
