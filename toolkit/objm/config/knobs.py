"""The top-level knobs every command shares (``n_way``, ``n_problems``, ``seed``, ``device``, ``shard``, plots…).

:func:`validate_knobs` checks them in one place before any work, so a bad knob fails
with one line (a :class:`~objm.errors.ConfigError`) before a run directory is touched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig

from objm.errors import ConfigError
from objm.runs.sharding import parse_shard

__all__ = ["Knobs", "validate_knobs", "validate_seed", "MAX_SEED"]

_DEVICES = ("auto", "cpu", "cuda", "mps")

#: Seeds objm accepts: every consumer uses them without wrap-around (datasets fold them into
#: 64-bit entropy words, prompt tuning's split into 32 bits), so 2**32 and 0 never coincide.
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class Knobs:
    """The validated top-level knobs shared by commands."""

    n_way: int
    n_problems: int
    seed: int
    device: str
    max_failure_rate: float
    chunk_size: int
    shard: tuple[int, int] | None = None  # (i, n): this job scores problems k with k % n == i
    plots: bool = False  # write per-run PNGs (match visualisation, similarity heat map)
    plot_problems: int = 1  # … for the first this-many problems scored by this run
    plot_problem: str | None = None  # … and for this problem id (rebuilt if already scored)


def _int_knob(cfg: DictConfig, key: str, minimum: int) -> int:
    value = cfg.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}", hint=f"e.g. {key}={max(minimum, 8)}")
    return value


def validate_seed(value: Any) -> int:
    """The ``seed`` knob, checked to be an integer in ``0 … MAX_SEED``.

    Raises:
        ConfigError: in one line, naming the value and the range.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
        wraps = isinstance(value, int) and not isinstance(value, bool) and value > MAX_SEED
        raise ConfigError(f"seed must be an integer in 0…{MAX_SEED} (2**32 - 1), got {value!r}"
                          + (": a larger seed would wrap around to the problems of a smaller one" if wraps else ""),
                          hint="e.g. seed=0")
    return value


def validate_knobs(cfg: DictConfig) -> Knobs:
    """Check the top-level knobs (``n_way``, ``n_problems``, ``seed``, ``device``, ``shard``, plots…) before any work.

    Raises:
        ConfigError: the first bad knob, in one line naming it, its value and an example.
    """
    device = str(cfg.get("device", "auto"))
    base = device.split(":", 1)[0]
    if base not in _DEVICES or (":" in device and (base != "cuda" or not device.split(":", 1)[1].isdigit())):
        raise ConfigError(f"device must be auto, cpu, cuda, cuda:N or mps, got {device!r}")
    rate = cfg.get("max_failure_rate", 0.05)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 <= rate <= 1:
        raise ConfigError(f"max_failure_rate must be a fraction in [0, 1], got {rate!r}", hint="e.g. max_failure_rate=0.05")
    plots = cfg.get("plots", False)
    if not isinstance(plots, bool):
        raise ConfigError(f"plots must be true or false, got {plots!r}", hint="e.g. plots=false")
    plot_problem = cfg.get("plot_problem")
    return Knobs(
        n_way=_int_knob(cfg, "n_way", 1),
        n_problems=_int_knob(cfg, "n_problems", 1),
        seed=validate_seed(cfg.get("seed")),
        device=device,
        max_failure_rate=float(rate),
        chunk_size=_int_knob(cfg, "chunk_size", 1) if "chunk_size" in cfg else 256,
        shard=parse_shard(cfg.get("shard")),
        plots=plots,
        plot_problems=_int_knob(cfg, "plot_problems", 0) if "plot_problems" in cfg else 1,
        plot_problem=None if plot_problem is None else str(plot_problem),
    )
