"""Matching latency per goal/current pair, model warm: the Python API (objm.Matcher) and the service (objm serve).

Sim pairs (rendered table-top scenes, ground-truth masks) are matched one at a time:

- API: ``Matcher.match(goal_rgb, goal_masks, current_rgb, current_masks, labels)`` in this process, in
  the main thread and in one worker thread (where the service runs its matches);
- service: ``objm.deploy.client.match(url, …)`` against ``objm serve`` on 127.0.0.1 (uvicorn in a
  thread): PNG encoding, base64, HTTP, decoding and the same match;
- optionally (``--concurrency N``), N client threads at once: requests per second.

The model runs with random weights (speed does not depend on the weights' values; the
scores mean nothing) and, by default, without the embedding cache (``matcher.cache=false``),
so every request embeds its crops; ``--cache`` measures the cached path (every pair seen
once before). Figures are p50/p95 milliseconds over ``--pairs × --repeats`` matches,
measured side by side in one run. On a CPU shared with other work, torch's intra-op (OpenMP)
threads in the main thread can spin against each other and be many times slower than in a
worker thread (measured: 416 vs 24 ms a pair for the tiny CLIP at load 9 on 2 cores);
``OMP_NUM_THREADS=1`` removes the difference (21 vs 19 ms).

Usage::

    python benchmarks/deploy_latency.py                                  # CLIP-SemFeat ViT-B-32, CPU or GPU
    python benchmarks/deploy_latency.py --matcher colour_hist --pairs 20
    python benchmarks/deploy_latency.py --model objm-tiny-clip --concurrency 8

``run_all.py --quick`` runs ``--model objm-tiny-clip --pairs 5``; ``--full`` the defaults.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from _common import Record, machine, print_records, use_temporary_cache


def sim_pairs(n: int, n_way: int, image_size: tuple[int, int], seed: int = 0) -> tuple[list[tuple], list[str]]:
    """``n`` rendered pairs as (goal_rgb, goal_masks, current_rgb, current_masks), and the dataset's labels."""
    from objm_datasets.sim import SimDataset

    ds = SimDataset(n_way=n_way, n_problems=n, image_size=image_size, setting="cross_instance", difficulty="hard")
    pairs = []
    for i in range(n):
        source, target = ds.views(i, seed)
        masks = [[v.seg == j for j in range(len(v.instances)) if (v.seg == j).any()] for v in (target, source)]
        pairs.append((target.rgb, masks[0], source.rgb, masks[1]))
    ds.close()
    return pairs, list(ds.classes)


def percentiles(seconds: list[float]) -> str:
    ms = np.asarray(seconds) * 1000
    return f"p50 {np.percentile(ms, 50):8.1f} ms   p95 {np.percentile(ms, 95):8.1f} ms   (n = {len(ms)})"


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--matcher", default="clip_semfeat", help="objm matcher (clip_semfeat, clip_visual, colour_hist …)")
    parser.add_argument("--model", default="ViT-B-32", help="open_clip architecture for CLIP matchers (random weights)")
    parser.add_argument("--pairs", type=int, default=10, help="sim pairs")
    parser.add_argument("--repeats", type=int, default=2, help="times each pair is matched")
    parser.add_argument("--n-way", type=int, default=6, help="objects per scene")
    parser.add_argument("--image-size", type=int, nargs=2, default=(320, 240), metavar=("W", "H"))
    parser.add_argument("--device", default="auto")
    parser.add_argument("--cache", action="store_true", help="use the embedding cache (default: off, every request embeds)")
    parser.add_argument("--concurrency", type=int, default=0, help="also measure N client threads at once")
    return parser


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: the tiny CLIP model, 5 pairs; full: ViT-B-32, 10 pairs)."""
    return measure(parser().parse_args(["--model", "objm-tiny-clip", "--pairs", "5"] if quick else []))


def main() -> None:
    print_records(measure(parser().parse_args()))


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""

    import objm
    from objm.deploy import client
    from objm.deploy.service import ServiceThread, create_app

    use_temporary_cache("deploy")
    overrides = [f"matcher={args.matcher}", f"device={args.device}"]
    if args.matcher.startswith("clip"):
        if args.model == "objm-tiny-clip":
            from tiny_models import register_tiny_clip

            register_tiny_clip(Path(tempfile.mkdtemp()))
        overrides += [f"matcher.model={args.model}", "matcher.pretrained=null", "matcher.allow_random_weights=true",
                      f"matcher.cache={str(args.cache).lower()}"]
    pairs, labels = sim_pairs(args.pairs, args.n_way, tuple(args.image_size))
    t = time.perf_counter()
    m = objm.Matcher.from_config(overrides, labels=labels)
    load = time.perf_counter() - t
    objects = sum(len(p[1]) + len(p[3]) for p in pairs) / len(pairs)
    print(f"objm deploy latency: {args.matcher} ({args.model if args.matcher.startswith('clip') else 'no model'}), "
          f"{len(pairs)} sim pairs of {args.image_size[0]}×{args.image_size[1]}, {objects:.1f} objects per pair, "
          f"{len(labels)} labels; embedding cache {'on' if args.cache else 'off'}")
    print(f"machine: {machine()}")
    if m.describe()["weights"] == "random":
        print("weights: random (speed only: the scores mean nothing)")
    print(f"matcher built in {load:.2f} s; warming up …")
    for p in pairs:  # warm: model loaded, kernels compiled, and (with --cache) every pair seen once
        m.match(*p)

    def api_latencies() -> list[float]:
        out = []
        for _ in range(args.repeats):
            for p in pairs:
                t = time.perf_counter()
                m.match(*p)
                out.append(time.perf_counter() - t)
        return out

    api = api_latencies()
    # The service matches in a worker thread; measured there too, the API's figure is comparable (on a
    # loaded CPU, torch's intra-op threads in the main thread and in a worker thread can differ a lot).
    with ThreadPoolExecutor(1) as worker:
        api_thread = worker.submit(api_latencies).result()
    with ServiceThread(create_app(m)) as service:
        client.match(service.url, *pairs[0], labels=labels)
        http = []
        for _ in range(args.repeats):
            for p in pairs:
                t = time.perf_counter()
                client.match(service.url, *p, labels=labels)
                http.append(time.perf_counter() - t)
        rate = None
        if args.concurrency > 0:
            jobs = [pairs[k % len(pairs)] for k in range(max(len(pairs) * args.repeats, 4 * args.concurrency))]
            t = time.perf_counter()
            with ThreadPoolExecutor(args.concurrency) as pool:
                list(pool.map(lambda p: client.match(service.url, *p, labels=labels, timeout=600), jobs))
            rate = len(jobs) / (time.perf_counter() - t)
    print(f"API, main thread     {percentiles(api)}")
    print(f"API, worker thread   {percentiles(api_thread)}")
    print(f"service (HTTP)       {percentiles(http)}")
    print(f"service / API in a worker thread (p50): {np.percentile(http, 50) / np.percentile(api_thread, 50):.2f}×  "
          f"(the difference is PNG + base64 + HTTP + decoding)")
    if rate is not None:
        print(f"service, {args.concurrency} client threads: {rate:.1f} requests/s "
              f"({1000 / rate:.0f} ms per pair; one forward pass at a time)")
    model = args.model if args.matcher.startswith("clip") else "no model"
    notes = (f"{args.matcher} ({model}, random weights), {len(pairs)} sim pairs of {args.image_size[0]}x"
             f"{args.image_size[1]}, cache {'on' if args.cache else 'off'}, n = {len(api)}")
    api_ms, http_ms = 1000 * float(np.percentile(api, 50)), 1000 * float(np.percentile(http, 50))
    thread_ms = 1000 * float(np.percentile(api_thread, 50))
    records = [Record("match, Python API, p50", api_ms, "ms", notes=notes),
               Record("match, Python API in a worker thread, p50", thread_ms, "ms", notes=notes),
               Record("match, service over HTTP, p50", http_ms, "ms", ratio=http_ms / thread_ms,
                      ratio_of="service / API in a worker thread, p50", notes=notes)]
    if rate is not None:
        records.append(Record(f"service, {args.concurrency} client threads", rate, "requests/s", notes=notes))
    return records


if __name__ == "__main__":
    main()
