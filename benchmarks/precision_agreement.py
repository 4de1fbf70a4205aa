"""Start-up and precision: a warm clip_semfeat run's time, plots' time, and bf16 against fp32 on the CPU.

Issue 17 §3, start-up: a warm 50-problem ``objm run matcher=clip_semfeat`` (every crop and label in
the embedding cache, renders in the render cache) should take <= 2 s with ``plots=false``, and
plots <= 0.2 s a picture. Timed as the user runs it (the installed ``objm`` in a subprocess,
wall clock, start-up included), plots off, on for 1 problem and on for 5 alternately, medians; a
picture's time is the slope of the runs' own plots stage (``results.json``'s ``timings_s.plots``)
between the two plotted runs (a match picture and a heat map per problem) — the slope of their
whole wall clocks, printed beside it, carries the machine's noise of a whole process — and the
first picture's one-off cost (importing matplotlib) is printed beside it.

Issue 17 §3, precision: ``matcher.precision=bf16`` runs the CLIP towers in bfloat16 (fast on CPUs with
AVX-512 BF16 / AMX); float32 stays the default and the paper's presets pin it, unless the
agreement shown here is enough for you. The model is the one runs use (``ViT-B-32``, ``openai``
tag, QuickGELU), random weights (``allow_random_weights``), on a sim dataset's problems
(``n_way=8``, renders from objm's render cache). Printed, side by side:

- feature agreement: the cosine between each crop's float32 and bfloat16 image embedding (the
  minimum and the median over the crops);
- assignment agreement, for CLIP-SemFeat (``S = C_t C_sᵀ``, the labels present) and CLIPVisual
  (``S = v_t v_sᵀ``) from the same embeddings, with the Hungarian assigner: the fraction of
  problems whose whole assignment is identical, the fraction of targets matched to the same source,
  and both accuracies;
- speed: ``encode_images`` crops/s in each precision, medians over alternating repeats.

Random weights make a hard case: their crops' similarities lie close together, so a small
perturbation flips more assignments than it would with trained CLIP features (whose agreement is
not measured here: no weights are downloaded).

Usage::

    python benchmarks/precision_agreement.py                       # 100 problems, 5 repeats, warm 50-problem runs
    python benchmarks/precision_agreement.py --problems 20 --repeats 3 --warm-problems 0
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from _common import (Goal, Record, alternating_medians, hungarian_assignments, machine, median, print_records,
                     sim_problems, use_temporary_cache)

MODEL, PRETRAINED = "ViT-B-32", "openai"  # conf/matcher/clip_semfeat.yaml
#: The cosine a reduced precision must keep (issue 17 §7's criterion for fp16 on a GPU).
COSINE_GOAL = 0.999
WARM_GOAL, PLOT_GOAL = 2.0, 0.2


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--problems", type=int, default=100, help="sim problems (n_way=8) whose assignments are compared")
    p.add_argument("--speed-crops", type=int, default=128, help="crops per speed measurement")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--repeats", type=int, default=5, help="alternating repeats of the speed measurement")
    p.add_argument("--precision", default="bf16", help="the reduced precision compared with fp32 (bf16 on the CPU)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--warm-problems", type=int, default=50, help="problems of the timed warm runs (0: none)")
    p.add_argument("--warm-repeats", type=int, default=3, help="alternating repeats of the warm runs")
    return p


#: ``run(quick=True)``: 20 problems, 64 crops timed three times; the warm runs as in full.
QUICK = ["--problems", "20", "--speed-crops", "64", "--repeats", "3"]


def _objm(args: list[str], env: dict[str, str]) -> float:
    """Wall-clock seconds of the installed ``objm`` with ``args`` (a failure raises, with its stderr)."""
    exe = Path(sys.executable).with_name("objm")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "objm"]
    t = time.perf_counter()
    done = subprocess.run([*cmd, *args], capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - t
    if done.returncode != 0:
        raise RuntimeError(f"objm {' '.join(args)} exited {done.returncode}: {done.stderr.strip()[-500:]}")
    return elapsed


def warm_runs(n_problems: int, repeats: int, renders: Path, plotted: int = 5) -> list[Record]:
    """A warm clip_semfeat run's wall time with plots off, and the plots' seconds a picture.

    Three sides, alternating: ``plots=false``; ``plots=true plot_problems=1`` (a match picture and
    a heat map); ``plots=true plot_problems=<plotted>``. Seconds a picture: the slope between the
    two plotted sides (what each further picture costs); the one-off cost (importing matplotlib,
    its fonts): what the first side costs beyond that slope.
    """
    cache = Path(tempfile.mkdtemp(prefix="objm-bench-warm-"))
    if (renders / "sim").is_dir():  # the renders as they are; the embedding cache of its own
        (cache / "sim").symlink_to(renders / "sim", target_is_directory=True)
    env = {**os.environ, "OBJM_CACHE_DIR": str(cache), "OBJM_PROGRESS": "off"}
    runs = Path(tempfile.mkdtemp(prefix="objm-bench-warm-runs-"))
    base = ["run", "matcher=clip_semfeat", "matcher.allow_random_weights=true", f"n_problems={n_problems}",
            "device=cpu"]
    fill = _objm([*base, "plots=false", f"hydra.run.dir={runs / 'fill'}"], env)  # embeds every crop once
    sides = {"off": ["plots=false"], "one": ["plots=true", "plot_problems=1"],
             "many": ["plots=true", f"plot_problems={plotted}"]}
    times: dict[str, list[float]] = {name: [] for name in sides}
    drawing: dict[str, list[float]] = {name: [] for name in sides}  # the run's own plots stage (results.json)
    for r in range(max(1, repeats)):
        for name in (list(sides) if r % 2 == 0 else list(sides)[::-1]):
            folder = runs / f"{name}-{r}"
            times[name].append(_objm([*base, *sides[name], f"hydra.run.dir={folder}"], env))
            timings = json.loads((folder / "results.json").read_text()).get("timings_s", {})
            drawing[name].append(float(timings.get("plots", float("nan"))))
    pictures = {name: len(list((runs / f"{name}-0" / "plots").glob("*.png"))) for name in sides}
    off, one, many = (median(times[name]) for name in sides)
    further = max(1, pictures["many"] - pictures["one"])
    wall_slope = (many - one) / further
    # A picture's cost from the runs' own plots stage: the whole process's wall clock varies by
    # more than a picture from one run to the next on a shared machine; the stage timer does not.
    per_picture = (median(drawing["many"]) - median(drawing["one"])) / further
    one_off = median(drawing["one"]) - per_picture * pictures["one"]
    print(f"warm objm run matcher=clip_semfeat n_problems={n_problems}: {off:.2f} s with plots=false; plots=true: "
          f"{one:.2f} s ({pictures['one']} pictures), {many:.2f} s ({pictures['many']} pictures); the plots stage "
          f"{median(drawing['one']):.2f} s and {median(drawing['many']):.2f} s: {per_picture:.3f} s a further picture "
          f"(from the wall clocks: {wall_slope:.3f} s), {one_off:.2f} s once (matplotlib's import); the cold run "
          f"that filled the cache {fill:.1f} s")
    notes = f"installed objm in a subprocess, start-up included, median of {repeats}, ViT-B-32 random weights"
    return [Record(name=f"warm objm run matcher=clip_semfeat n_problems={n_problems}, plots=false", figure=off,
                   unit="s", goal=Goal(f"<= {WARM_GOAL} s", WARM_GOAL, "<="), notes=notes),
            Record(name="plots, seconds a picture", figure=per_picture, unit="s",
                   goal=Goal(f"<= {PLOT_GOAL} s a picture", PLOT_GOAL, "<="),
                   notes=f"slope of the runs' plots stage (results.json timings_s) between {pictures['one']} and "
                         f"{pictures['many']} pictures (match pictures and heat maps, random-weights label); the "
                         f"wall clocks' slope {wall_slope:.3f} s; {notes}"),
            Record(name="plots, one-off cost of the first picture", figure=one_off, unit="s",
                   notes=f"the plots stage of plots=true plot_problems=1 minus {pictures['one']} pictures at the "
                         f"slope: importing matplotlib and its fonts; {notes}")]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: fewer problems and repeats)."""
    return measure(parser().parse_args(QUICK if quick else []))


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    from objm.embedding.matcher import EmbeddingMatcher
    from objm_plugins.extractors.clip import ClipExtractor
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    from objm.paths import cache_root

    renders = cache_root()
    problems = sim_problems(max(args.problems, args.warm_problems))  # renders into (and from) the usual cache
    problems = problems[:args.problems]
    use_temporary_cache("precision")
    crops = list({c.key: c for p in problems for c in (*p.source, *p.target)}.values())
    ext = {name: ClipExtractor(model=MODEL, pretrained=PRETRAINED, allow_random_weights=True, device=args.device,
                               batch_size=args.batch_size, precision=name)
           for name in ("fp32", args.precision)}
    assert ext["fp32"].signature != ext[args.precision].signature  # another precision, another cache namespace
    low = args.precision
    print(f"# precision agreement: {MODEL}/{PRETRAINED} (QuickGELU; random weights), {args.device}, fp32 vs {low}, "
          f"{len(problems)} sim problems (n_way=8, {len(crops)} crops), Hungarian")
    print(f"# {machine()}")

    semfeat, visual = {}, {}
    for name, e in ext.items():
        semfeat[name] = ClipSemFeatMatcher.from_extractor(e, cache=False)
        semfeat[name].prepare(crops)
        visual[name] = EmbeddingMatcher(e, cache=False)
        visual[name].share_embeddings(semfeat[name])  # CLIPVisual's S from the same embeddings
        visual[name].prepare(crops)
    cos = np.sum(semfeat["fp32"].features(crops) * semfeat[low].features(crops), axis=1)
    print(f"image features: cosine fp32 vs {low}: min {cos.min():.6f}, median {np.median(cos):.6f}, "
          f"mean {cos.mean():.6f} over {len(crops)} crops")
    records = [Record(name=f"cosine fp32 vs {low}, min over crops", figure=float(cos.min()), unit="",
                      goal=Goal(f"cosine >= {COSINE_GOAL}", COSINE_GOAL, ">="),
                      notes=f"median {np.median(cos):.6f}, {len(crops)} sim crops, {MODEL}/{PRETRAINED} "
                            "random weights")]
    for label, matchers in (("CLIP-SemFeat", semfeat), ("CLIPVisual", visual)):
        (a32, c32, v32), (alow, clow, vlow) = hungarian_assignments(matchers["fp32"], problems), \
            hungarian_assignments(matchers[low], problems)
        same = float(np.mean([np.array_equal(a, b) for a, b in zip(a32, alow)]))
        targets = np.concatenate([a == b for a, b in zip(a32, alow)])
        print(f"{label}: identical assignment in {same:.1%} of problems, {targets.mean():.1%} of targets; "
              f"accuracy fp32 {c32 / max(v32, 1):.4f} ({c32}/{v32}), {low} {clow / max(vlow, 1):.4f} ({clow}/{vlow})")
        records.append(Record(name=f"{label}: problems with an identical assignment, fp32 vs {low}", figure=same,
                              unit="fraction", notes=f"{targets.mean():.4f} of targets; accuracy fp32 "
                                                     f"{c32 / max(v32, 1):.4f}, {low} {clow / max(vlow, 1):.4f}; "
                                                     f"{len(problems)} sim problems, random weights"))
    speed_crops = (crops * (-(-args.speed_crops // len(crops))))[:args.speed_crops]
    times = alternating_medians({name: (lambda e=e: e.encode_images(speed_crops)) for name, e in ext.items()},
                                args.repeats)
    rate = {name: len(speed_crops) / median(ts) for name, ts in times.items()}
    cpu = ""
    if args.device == "cpu" and low == "bf16":
        from objm.embedding.devices import native_bf16

        native = native_bf16()
        cpu = ("; CPU with native bf16" if native else "; CPU without native bf16 (emulated)" if native is False
               else "; CPU's bf16 support unknown")
    print(f"speed: fp32 {rate['fp32']:.2f} crops/s, {low} {rate[low]:.2f} crops/s: {rate[low] / rate['fp32']:.2f}x "
          f"(batch {args.batch_size}, {len(speed_crops)} crops, median of {args.repeats}{cpu})")
    records.append(Record(name=f"encode_images at {low}", figure=rate[low], unit="crops/s",
                          ratio=rate[low] / rate["fp32"], ratio_of=f"{low} / fp32 throughput",
                          notes=f"fp32 {rate['fp32']:.2f} crops/s, batch {args.batch_size}, median of {args.repeats}"
                                f"{cpu}"))
    if args.warm_problems > 0:
        records.extend(warm_runs(args.warm_problems, args.warm_repeats, renders))
    return records


def main() -> None:
    records = measure(parser().parse_args())
    print_records(records)


if __name__ == "__main__":
    main()
