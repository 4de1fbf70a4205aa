"""The two knobs that make a dataset's problems unbalanced: ``distractors`` and ``missing``.

- ``distractors=k``: k more source objects whose class (and so instance) no target has;
- ``missing=k``: k target objects whose partner is left out of the source.

Each is an integer, or ``[low, high]``: a count drawn per problem, uniformly from
``low … high`` (both included), by the problem's own generator. ``0`` (the default) leaves
problems exactly as the paper's protocol builds them. ``sim`` and ``lvis`` take them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from objm.errors import ConfigError

__all__ = ["CountRange", "count_range", "draw_count", "unbalanced_meta"]

#: ``(low, high)``, both included.
CountRange = tuple[int, int]


def _int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def count_range(name: str, value: int | Sequence[int], *, dataset: str) -> CountRange:
    """Parse a ``distractors``/``missing`` knob into ``(low, high)``.

    Raises:
        ConfigError: one line naming the knob, the value and what is allowed.
    """
    if _int(value) and value >= 0:
        return int(value), int(value)
    if isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2 \
            and all(_int(v) for v in value) and 0 <= value[0] <= value[1]:
        return int(value[0]), int(value[1])
    raise ConfigError(f"{name}={value!r} is not valid for dataset {dataset!r}: use an integer >= 0 or "
                      f"[low, high] with 0 <= low <= high (a count drawn per problem)",
                      hint=f"e.g. dataset.{name}=2 or dataset.{name}=[0,2]")


def draw_count(rng: np.random.Generator, span: CountRange) -> int:
    """A count from ``span`` (one draw from ``rng``, also when low == high)."""
    return int(rng.integers(span[0], span[1] + 1))


def unbalanced_meta(distractors: Sequence[Any], missing: Sequence[Any]) -> dict[str, Any]:
    """What a problem's ``meta`` records: the two counts and which objects they are."""
    return {"distractors": len(distractors), "missing": len(missing),
            "distractor_objects": list(distractors), "missing_objects": list(missing)}
