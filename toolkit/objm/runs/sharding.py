"""Sharding: ``shard=i/n`` splits one benchmark's problems deterministically across jobs.

Problem ``k`` — the ``k``-th item of ``dataset.problems(seed)``, which is problem index
``k`` (id ``problem_id(k)``) for every built-in dataset — belongs to shard ``k % n``.
Positions, not hashes of ids: shards are balanced to within one problem, and the
assignment is obvious from an id (``sim:000042`` is in shard ``42 % n``).

Where a dataset numbers its problems (a ``problem_id(k)`` method and an integer
``n_problems``, as sim, apc, lvis and folder do) the other shards' ids go to its
``skip=``, so they are never built (no render, no image read). Otherwise the full
sequence is iterated and other shards' problems are dropped after being built: correct,
only slower. Shards of one config sum to exactly the unsharded run; ``objm report``
merges them (:mod:`objm.reports.collect`).
"""

from __future__ import annotations

import re
from typing import Any, Iterator

from objm.errors import ConfigError, DataError
from objm.protocols import IndexedDataset, accepts_keyword

__all__ = ["parse_shard", "numbered_ids", "shard_problems"]


def parse_shard(value: Any) -> tuple[int, int] | None:
    """The ``shard`` knob (``"i/n"``: job ``i`` of ``n``) as ``(i, n)``; None for null.

    Raises:
        ConfigError: not of the form ``i/n`` with ``0 <= i < n``, in one line.
    """
    if value is None:
        return None
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", value) if isinstance(value, str) else None
    if match is None:
        raise ConfigError(f"shard must be 'i/n' (job i of n jobs), got {value!r}",
                          hint="e.g. shard=0/4 … shard=3/4, or shard=null for all problems")
    index, count = int(match[1]), int(match[2])
    if not 0 <= index < count:
        raise ConfigError(f"shard={value} is out of range: need 0 <= i < n",
                          hint=f"the {count} shards are 0/{count} … {count - 1}/{count}" if count else "n must be >= 1")
    return index, count


def numbered_ids(dataset: Any) -> list[str] | None:
    """Every problem id in order, where the dataset numbers its problems without building them.

    Returns:
        ``[problem_id(0), …, problem_id(n_problems - 1)]``, or None when the dataset has no
        ``problem_id`` or no integer ``n_problems``.
    """
    if not isinstance(dataset, IndexedDataset) or isinstance(dataset.n_problems, bool) \
            or not isinstance(dataset.n_problems, int):
        return None
    try:
        return [str(dataset.problem_id(k)) for k in range(dataset.n_problems)]
    except Exception:  # an id that needs more than the index: fall back to positions
        return None


def _only(problems: Iterator[Any], mine: set[str], known: set[str], dataset: Any) -> Iterator[Any]:
    for problem in problems:
        if problem.id not in known:
            raise DataError(f"dataset {type(dataset).__name__} yielded problem {problem.id!r}, which its "
                            f"problem_id(k) does not give: it cannot be sharded by index")
        if problem.id in mine:
            yield problem


def shard_problems(dataset: Any, seed: int, done: set[str], shard: tuple[int, int] | None = None
                   ) -> tuple[Iterator[Any], int | None]:
    """The problems still to score, and how many problems the shard holds where that is known.

    Args:
        dataset: the dataset plugin.
        seed: the seed.
        done: ids already scored (a resume); not built again where the dataset takes ``skip=``.
        shard: ``(i, n)``, or None for every problem.

    Returns:
        ``(problems, count)``: an iterator of problems (and :class:`ProblemFailure` s) and the
        shard's problem count, or None when the dataset does not number its problems.
    """
    can_skip = accepts_keyword(dataset.problems, "skip")
    if shard is None:
        # The dataset can avoid building finished problems at all.
        return (dataset.problems(seed, skip=set(done)) if can_skip else dataset.problems(seed)), None
    index, count = shard
    ids = numbered_ids(dataset)
    if ids is not None and can_skip:
        mine = {pid for k, pid in enumerate(ids) if k % count == index}
        others = set(ids) - mine
        return _only(dataset.problems(seed, skip=set(done) | others), mine, set(ids), dataset), len(mine)
    # Positions in the full sequence: nothing may be skipped, or later positions would shift.
    return (p for k, p in enumerate(dataset.problems(seed)) if k % count == index), None
