"""Shared helpers of the benchmarks: the record every benchmark returns, timing, machine, synthetic data.

The protocol (``python benchmarks/run_all.py`` collects it): a benchmark script defines
``run(quick: bool) -> list[Record]`` — one :class:`Record` per figure, with its
:class:`Goal` and, when two things were measured side by side, their ratio — and keeps its
own command line, which prints the same records with :func:`print_records`. A script
that cannot run here raises :class:`Skip` with the reason (a missing optional dependency
is reported the same way by the runner).

Timings are medians over alternating repeats (:func:`alternating_medians`): the sides
of a comparison run in turn, A B C then C B A, so load from other processes and any drift
hit them alike; the median ignores the odd repeat a neighbour's burst slowed down.

The crops are synthetic (coloured, textured blobs of object-like sizes) so the benchmarks
run anywhere without data; throughput depends on crop count, sizes and the model, not on
what the pixels show. Models use random weights (``allow_random_weights``): speed does not
depend on the weights' values, and the benchmarks report ratios, never accuracy claims.
"""

from __future__ import annotations

import math
import os
import re
import statistics
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# tiny_models: the tests' tiny open_clip architecture (``--model objm-tiny-clip``).
sys.path.insert(0, str(ROOT / "tests" / "helpers"))

from objm.types import Crop, MatchingProblem  # noqa: E402

#: Directions a goal can take: the figure (or ratio) must be at least / at most / above / below the threshold.
DIRECTIONS = (">=", "<=", ">", "<")


class Skip(Exception):
    """Raised by a benchmark's ``run`` when it cannot run here; the message says why (and how to make it run)."""


@dataclass(frozen=True)
class Goal:
    """What a figure (or its ratio) should be.

    Attributes:
        text: the goal as the issue states it, e.g. ``"objm / bare open_clip >= 0.9"``.
        threshold: the number the figure (or ratio) is compared with.
        direction: one of :data:`DIRECTIONS` (``">="``: at least the threshold).
        on: ``"figure"`` or ``"ratio"``: which of the record's numbers the goal is about.
    """

    text: str
    threshold: float
    direction: str = ">="
    on: str = "figure"

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS or self.on not in ("figure", "ratio"):
            raise ValueError(f"goal {self.text!r}: direction must be one of {DIRECTIONS} and on figure or ratio")

    def met(self, value: float | None) -> bool | None:
        """Whether ``value`` meets the goal (None when there is no finite value)."""
        if value is None or not math.isfinite(value):
            return None
        t = self.threshold
        return {">=": value >= t, "<=": value <= t, ">": value > t, "<": value < t}[self.direction]

    @property
    def higher_is_better(self) -> bool:
        """True when a larger value is closer to (or further past) the goal."""
        return self.direction in (">=", ">")


@dataclass
class Record:
    """One measured figure.

    Attributes:
        name: what was measured, e.g. ``"objm extractor, batch 64"`` (unique within its benchmark).
        figure: the number (None when the benchmark was skipped or failed).
        unit: its unit, e.g. ``"crops/s"``, ``"s"``, ``"MB"``.
        goal: the goal, if the issue sets one.
        ratio: when two things were measured side by side, the ratio between them.
        ratio_of: what the ratio divides, e.g. ``"objm / bare open_clip"``.
        notes: how it was measured (model, batch, device, workers, sizes): "machine notes".
        benchmark: the script's name (filled in by the runner).
        status: ``"ok"``, ``"skipped"`` or ``"failed"``.
        reason: why it was skipped or failed.
    """

    name: str
    figure: float | None
    unit: str = ""
    goal: Goal | None = None
    ratio: float | None = None
    ratio_of: str = ""
    notes: str = ""
    benchmark: str = ""
    status: str = "ok"
    reason: str = ""

    def met(self) -> bool | None:
        """Whether the goal is met (None: no goal, or nothing measured)."""
        if self.goal is None or self.status != "ok":
            return None
        return self.goal.met(self.ratio if self.goal.on == "ratio" else self.figure)

    @property
    def higher_is_better(self) -> bool | None:
        """Whether a larger figure is an improvement: the goal's direction, else the unit's (None: unknown)."""
        if self.goal is not None and self.goal.on == "figure":
            return self.goal.higher_is_better
        unit = self.unit.strip()
        if unit.endswith("/s"):  # a rate
            return True
        if re.match(r"^(s|ms|µs|us|KB|MB|GB)(/| |$)", unit):  # a time or a size, of anything
            return False
        return None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (the goal as a dict, ``met`` added)."""
        out = asdict(self)
        for key in ("figure", "ratio"):  # JSON has no NaN or infinity
            if out[key] is not None and not math.isfinite(out[key]):
                out[key] = None
            elif out[key] is not None:
                out[key] = float(out[key])
        out["met"] = self.met()
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "Record":
        """The record :meth:`to_json` wrote (unknown keys ignored)."""
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        goal = known.get("goal")
        if isinstance(goal, Mapping):
            known["goal"] = Goal(**{k: goal[k] for k in ("text", "threshold", "direction", "on") if k in goal})
        return cls(**known)


def skipped(benchmark: str, reason: str, status: str = "skipped") -> Record:
    """The one record of a benchmark that did not run (``status`` ``skipped`` or ``failed``)."""
    return Record(name=benchmark, figure=None, benchmark=benchmark, status=status, reason=reason)


def format_number(value: float | None) -> str:
    """A figure with three significant digits (integers above 1,000 in full): ``0.0512``, ``18.3``, ``1,270``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    a = abs(value)
    if a >= 1000:
        return f"{value:,.0f}"
    if a == 0:
        return "0"
    if 0.99 <= a <= 1.0:  # agreements (cosines) are judged in the fourth decimal and beyond
        return f"{value:.6f}"
    digits = max(0, 2 - int(math.floor(math.log10(a))))
    return f"{value:.{digits}f}"


def describe(record: Record) -> str:
    """One line: name, figure, ratio, goal and whether it is met."""
    if record.status != "ok":
        return f"{record.name}: {record.status.upper()} ({record.reason})"
    line = f"{record.name}: {format_number(record.figure)} {record.unit}".rstrip()
    if record.ratio is not None:
        line += f"   ratio {format_number(record.ratio)}" + (f" ({record.ratio_of})" if record.ratio_of else "")
    if record.goal is not None:
        met = record.met()
        line += f"   goal {record.goal.text}: " + {True: "met", False: "NOT met", None: "unmeasured"}[met]
    if record.notes:
        line += f"   [{record.notes}]"
    return line


def print_records(records: Sequence[Record]) -> None:
    """Print the records as the runner collects them (what every benchmark's command line ends with)."""
    print("# records (each figure beside its goal):")
    for r in records:
        print(f"RECORD {describe(r)}")


# --------------------------------------------------------------------------------------- timing

def alternating_medians(sides: Mapping[str, Callable[[], Any]], repeats: int, *, warmup: bool = True,
                        sync: Callable[[], None] | None = None) -> dict[str, list[float]]:
    """Time each side ``repeats`` times, in alternating order, after one warm-up call each.

    Round ``r`` runs the sides in the given order when ``r`` is even and reversed when it is
    odd (A B C, C B A, …), so a slow spell of the machine falls on every side alike. Take
    :func:`statistics.median` of each list for the figure.

    Args:
        sides: name → a callable doing the measured work once.
        repeats: timed rounds (at least 1).
        warmup: call every side once, untimed, first (model build, allocator, caches).
        sync: called before reading the clock (e.g. ``torch.cuda.synchronize``).

    Returns:
        name → the ``repeats`` wall-clock seconds, in round order.
    """
    names = list(sides)
    if warmup:
        for name in names:
            sides[name]()
        if sync is not None:
            sync()
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(max(1, int(repeats))):
        for name in (names if r % 2 == 0 else names[::-1]):
            t = time.perf_counter()
            sides[name]()
            if sync is not None:
                sync()
            times[name].append(time.perf_counter() - t)
    return times


def median(values: Sequence[float]) -> float:
    """The median of ``values`` (the figure of a set of repeats)."""
    return float(statistics.median(values))


# --------------------------------------------------------------------------------------- machine

def _cpu_model() -> str:
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict[str, Any]:
    """Where the numbers were measured: CPU model, cores, torch version and threads, GPU, load."""
    import platform

    import torch

    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 1
    try:
        load = round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        load = None
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cpu": _cpu_model(), "arch": platform.machine(), "cores": os.cpu_count(), "usable_cores": usable,
            "torch": torch.__version__, "threads": torch.get_num_threads(), "gpu": gpu,
            "python": platform.python_version(), "load_1min": load}


def describe_machine(info: Mapping[str, Any]) -> str:
    """:func:`machine_info` as one line."""
    cores = f"{info.get('cores')} CPU(s)"
    if info.get("usable_cores") not in (None, info.get("cores")):
        cores += f" ({info['usable_cores']} usable)"
    load = f" · load {info['load_1min']}" if info.get("load_1min") is not None else ""
    return (f"{info.get('cpu')} · {cores} · torch {info.get('torch')} ({info.get('threads')} threads) · "
            f"{info.get('gpu') or 'no GPU'}{load}")


def machine() -> str:
    """One line describing where the numbers were measured."""
    return describe_machine(machine_info())


# --------------------------------------------------------------------------------------- synthetic data

def synthetic_crop(rng: np.random.Generator, label: int, key: str) -> Crop:
    """A crop of object-like size (48–160 px sides) whose colour depends on its label."""
    h, w = (int(v) for v in rng.integers(48, 160, size=2))
    base = np.array([(label * 53) % 256, (label * 97) % 256, (label * 151) % 256], dtype=np.float64)
    image = np.clip(base[None, None, :] + rng.normal(0, 25, (h, w, 3)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), bool)
    mask[h // 8: h - h // 8, w // 8: w - w // 8] = True
    return Crop(image=image, mask=mask, label=f"class{label:03d}", instance=key, key=key)


def crop_pool(n_classes: int, per_class: int, seed: int = 0) -> list[list[Crop]]:
    """``per_class`` crops of each of ``n_classes`` classes (an LVIS-like pool)."""
    rng = np.random.default_rng(seed)
    return [[synthetic_crop(rng, c, f"bench:{c}/{i}") for i in range(per_class)] for c in range(n_classes)]


def sim_problems(n_problems: int, n_way: int = 8) -> list[Any]:
    """The first ``n_problems`` sim problems (renders from objm's render cache)."""
    from objm_datasets.sim import SimDataset

    return [p for p in SimDataset(n_way=n_way, n_problems=n_problems).problems(0) if hasattr(p, "source")]


def hungarian_assignments(matcher: Any, problems: list[Any]) -> tuple[list[np.ndarray], int, int]:
    """Hungarian assignments of every problem from ``matcher``'s similarities, and the correct / valid counts."""
    from objm.method.match import match
    from objm_plugins.assigners import HungarianAssigner

    assigner = HungarianAssigner()
    out, correct, valid = [], 0, 0
    for problem, s in zip(problems, matcher.similarity_many(problems)):
        m = match(matcher, assigner, problem, s)
        out.append(m.assignment)
        correct, valid = correct + m.score.correct, valid + m.score.valid
    return out, correct, valid


def problems_from_pool(pool: list[list[Crop]], n_problems: int, n_way: int, seed: int = 0) -> list[MatchingProblem]:
    """The paper's LVIS recipe: N labels, then two different crops per label (source, target)."""
    rng = np.random.default_rng(seed)
    labels = [pool[c][0].label for c in range(len(pool))]
    out = []
    for i in range(n_problems):
        classes = rng.choice(len(pool), n_way, replace=False)
        pairs = [rng.choice(len(pool[c]), 2, replace=False) for c in classes]
        target = [pool[c][p[0]] for c, p in zip(classes, pairs)]
        source = [pool[c][p[1]] for c, p in zip(classes, pairs)]
        order = rng.permutation(n_way)
        out.append(MatchingProblem(id=f"bench:{i:06d}", source=[source[j] for j in order], target=target,
                                   labels=labels))
    return out


@contextmanager
def timed(results: dict[str, float], name: str) -> Iterator[None]:
    """Add the block's wall-clock seconds to ``results[name]``."""
    t = time.perf_counter()
    yield
    results[name] = results.get(name, 0.0) + time.perf_counter() - t


def use_temporary_cache(tag: str) -> Path:
    """Point objm's cache at a fresh folder (a cold embedding cache), return it."""
    import atexit
    import shutil
    import tempfile

    path = Path(tempfile.mkdtemp(prefix=f"objm-bench-{tag}-"))
    atexit.register(shutil.rmtree, path, True)  # benchmark caches are throw-away
    os.environ["OBJM_CACHE_DIR"] = str(path)
    return path
