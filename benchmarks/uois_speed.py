"""Benchmark the ``uois`` segmenter's stages on a rendered table scene.

    python benchmarks/uois_speed.py                          # 6 objects, 480x360, the CPU
    python benchmarks/uois_speed.py --image-size 640 480 --objects 10
    python benchmarks/uois_speed.py --device cuda            # also fp16 beside fp32

Times, for one image, each stage of UOIS-Net-3D as :class:`UOISSegmenter` runs it: the
point cloud, the Depth Seeding Network, mean shift over the centre votes of the scene's
object pixels, and the Region Refinement Network on one crop per object (``run_all.py``:
the defaults, on CUDA where a GPU is visible; ``--quick`` one timed repeat). The networks
have the released models' size (feature width 64) but **random weights**: the timings
are those of the real models (the same layers and shapes), the masks they would give are
not, so the mean shift is fed the votes a perfect DSN would cast (each object pixel voting
its object's centre, plus 5 mm of noise). On CUDA each network is also timed in fp16 and
the ratio to fp32 printed.
"""

from __future__ import annotations

import argparse
import time

from _common import Record, median, print_records


def _median_time(fn, repeat: int) -> float:
    fn()  # warm-up (allocations, cuDNN autotuning)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        _sync()
        times.append(time.perf_counter() - t0)
    return median(times)  # the median: robust to a neighbour's burst of load


def _sync() -> None:
    import torch

    if torch.cuda.is_available():
        torch.cuda.synchronize()


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=6, help="objects on the table (default 6)")
    ap.add_argument("--image-size", type=int, nargs=2, default=(480, 360), metavar=("W", "H"))
    ap.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N, mps (default cpu)")
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats; the median is shown (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    return ap


def run(quick: bool) -> list[Record]:
    """The records of one measurement (CUDA where visible, else the CPU; ``--quick``: one timed repeat)."""
    import torch

    device = "cuda" if torch.cuda.is_available() else "cpu"
    return measure(parser().parse_args(["--device", device, "--repeat", "1" if quick else "3"]))


def main() -> None:
    print_records(measure(parser().parse_args()))


def measure(args: argparse.Namespace) -> list[Record]:
    """Time the stages, print the detail lines, and return the records."""

    import numpy as np
    import torch

    from objm.embedding.devices import describe_device, resolve_device
    from objm_plugins.segmenters.uois import UOISSegmenter, camera_xyz
    from objm_plugins.segmenters.uois_cluster import GaussianMeanShift
    from objm_plugins.segmenters.uois_networks import build_dsn, build_rrn
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=tuple(args.image_size))
    task = RearrangeTask(n_objects=args.objects)
    ep = task.reset(env, seed=args.seed, index=0)
    render, truth = ep.initial, task.object_seg(ep.initial.seg)
    env.close()
    device = resolve_device(args.device)
    torch.manual_seed(args.seed)
    seg = UOISSegmenter.with_networks(build_dsn(), build_rrn(), device=str(device), precision="fp32")
    w, h = args.image_size
    ids = [int(j) for j in np.unique(truth[truth >= 0])]
    print(f"UOIS-Net-3D stages (random weights of the released models' size), {w}x{h}, {len(ids)} objects, "
          f"{describe_device(device)}")

    xyz_np = camera_xyz(render.depth, render.camera)
    t_xyz = _median_time(lambda: camera_xyz(render.depth, render.camera), args.repeat)
    xyz = torch.from_numpy(xyz_np).to(device)
    with torch.no_grad():
        t_dsn = _median_time(lambda: seg._dsn(xyz), args.repeat)
    gen = torch.Generator().manual_seed(args.seed)
    votes = []
    for j in ids:
        m = torch.from_numpy(truth == j)
        pts = torch.from_numpy(xyz_np)[:, m].T
        votes.append(pts.mean(dim=0) + 0.005 * torch.randn(len(pts), 3, generator=gen))
    votes = torch.cat(votes).to(device)
    t_ms = _median_time(lambda: GaussianMeanShift(seed=args.seed).fit(votes), args.repeat)
    rgb = torch.zeros(len(ids), 3, 224, 224, device=device)
    masks = torch.zeros(len(ids), 224, 224, device=device)
    with torch.no_grad():
        t_rrn = _median_time(lambda: seg.rrn(rgb, masks), args.repeat)
    rows = [("point cloud", t_xyz), ("depth seeding network", t_dsn),
            (f"mean shift ({len(votes)} votes)", t_ms), (f"region refinement ({len(ids)} crops)", t_rrn)]
    total = sum(t for _, t in rows)
    print(f"{'stage':<34} {'seconds':>9} {'share':>7}")
    for name, t in rows:
        print(f"{name:<34} {t:>9.3f} {t / total:>6.1%}")
    print(f"{'total':<34} {total:>9.3f}")
    print(f"RRN per object: {t_rrn / len(ids):.3f} s; DSN / mean shift: {t_dsn / t_ms:.1f}x")
    notes = f"{w}x{h}, {len(ids)} objects, random weights of the released size, {describe_device(device)}, " \
            f"median of {args.repeat}"
    records = [Record("UOIS-Net-3D, one image", total, "s", notes=notes),
               Record("UOIS depth seeding network", t_dsn, "s", notes=notes),
               Record("UOIS region refinement, per object", t_rrn / len(ids), "s", notes=notes)]
    if device.type == "cuda":
        half = UOISSegmenter.with_networks(build_dsn(), build_rrn(), device=str(device), precision="fp16")
        with torch.no_grad():
            t_dsn16 = _median_time(lambda: half._dsn(xyz), args.repeat)
            t_rrn16 = _median_time(lambda: half.rrn(rgb.half(), masks.half()), args.repeat)
        print(f"fp16 beside fp32: DSN {t_dsn16:.4f} s ({t_dsn / t_dsn16:.2f}x faster), "
              f"RRN {t_rrn16:.4f} s ({t_rrn / t_rrn16:.2f}x faster)")
        records += [Record("UOIS depth seeding network, fp16", t_dsn16, "s", ratio=t_dsn / t_dsn16,
                           ratio_of="fp32 / fp16 time", notes=notes),
                    Record("UOIS region refinement, fp16, per object", t_rrn16 / len(ids), "s", ratio=t_rrn / t_rrn16,
                           ratio_of="fp32 / fp16 time", notes=notes)]
    return records


if __name__ == "__main__":
    main()
