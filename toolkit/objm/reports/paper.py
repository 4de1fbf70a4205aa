"""The paper's reference figures (Tables I–III of Goodwin et al., ICRA 2022) and which
of them a report cell is compared with.

The figures ship as ``paper_tables.yaml`` beside this module, a faithful copy of the
paper's tables (tests/integration/test_report.py checks it against the project's
``paper_tables.md``). Which figure belongs beside which cell:

* ``run`` on ``apc`` with difficulty *d* → Table I, "APC *D*";
* ``run`` on ``lvis`` with ``n_way`` 8 or 20 → Table I, "LVIS 8-way" / "LVIS 20-way";
* a same-instance / cross-instance setting (``sim``, ``rearrange``) → Table III, the
  real robot, the experiment the simulator stands in for;
* ``classify`` top-1 / top-5 → Table II, by prompt set.

Rows: objm's matcher names map to the paper's models; a matcher with a ``labels``
option takes ``-N`` (``labels=present``) or ``-K`` (``labels=all``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["Reference", "paper_tables", "paper_model", "paper_prompts", "reference", "PAPER_MODELS",
           "PAPER_ROW_ORDER", "DIFFICULTIES", "TABLES_FILE"]

TABLES_FILE = Path(__file__).with_name("paper_tables.yaml")

#: objm matcher (with -N/-K where it has ``labels``) → the paper's model name.
PAPER_MODELS = {
    "random": "RandomGuess",
    "colour_hist": "ColourHist",
    "alexnet_s": "AlexNet-S",
    "resnet50_s": "ResNet50-S",
    "resnet50_g": "ResNet50-G",
    "clip_visual": "CLIPVisual",
    "clip_semfeat-N": "CLIP-SemFeat-N",
    "clip_semfeat-K": "CLIP-SemFeat-K",
    "clip_discrete-N": "CLIP-Discrete-N",
}
#: objm prompt set (``prompts=…``) → Table II's row: CLIP+ is a file of tuned short
#: descriptions (``file``, e.g. from ``objm prompts tune``, or the shipped
#: ``apc_descriptions``), CLIP++ the template × description ensemble (``ensemble``).
PAPER_PROMPTS = {
    "random": "random guess",
    "template": 'CLIP (product names, "A picture of a {}")',
    "file": "CLIP+ (tuned short descriptions)",
    "apc_descriptions": "CLIP+ (tuned short descriptions)",
    "ensemble": "CLIP++ (ensemble of ~20 prompts per class: 4 templates × descriptions)",
    "apc_ensemble": "CLIP++ (ensemble of ~20 prompts per class: 4 templates × descriptions)",
}
#: Rows in the paper's order; other matchers follow, alphabetically.
PAPER_ROW_ORDER = list(dict.fromkeys([*PAPER_MODELS.values(), *PAPER_PROMPTS.values()]))
#: Setting difficulties, easiest first (the x-axis of the deterioration curve).
DIFFICULTIES = ("easy", "medium", "hard", "hardest")
_TABLE_KEY = {"I": "table1", "II": "table2", "III": "table3"}
_INSTANCE = {"same_instance": "same-instance", "cross_instance": "cross-instance"}
_TOP = {"top1": "top-1", "top-1": "top-1", "top_1": "top-1", "accuracy": "top-1",
        "top5": "top-5", "top-5": "top-5", "top_5": "top-5"}


@dataclass(frozen=True)
class Reference:
    """One figure of the paper.

    Attributes:
        table: ``"I"``, ``"II"`` or ``"III"``.
        column: the table's column, e.g. ``"APC Hard"``.
        row: the table's row, e.g. ``"ColourHist"``.
        percent: the figure, in percent as printed.
    """

    table: str
    column: str
    row: str
    percent: float

    @property
    def source(self) -> str:
        """Where it is printed, e.g. ``Table I, APC Hard``."""
        return f"Table {self.table}, {self.column}"


@lru_cache(maxsize=1)
def paper_tables() -> dict[str, Any]:
    """The shipped tables: ``{"table1": {"title", "header", "columns", "rows": {row: [values]}}, …}``."""
    from objm.io.strict_yaml import load_yaml

    return load_yaml(TABLES_FILE)  # duplicate keys are an error


def paper_prompts(prompts: str | None) -> str | None:
    """Table II's row for an objm prompt set, or None."""
    return PAPER_PROMPTS.get(str(prompts)) if prompts is not None else None


def paper_model(matcher: str | None, labels: Any = None) -> str | None:
    """The paper's model name for an objm matcher (and its ``labels`` option), or None.

    Args:
        matcher: the matcher's config choice, e.g. ``clip_semfeat``.
        labels: its ``labels`` option (``present`` → -N, ``all`` → -K), if it has one.

    Returns:
        e.g. ``CLIP-SemFeat-K``, or None for a matcher the paper did not evaluate.
    """
    if matcher is None:
        return None
    suffix = {"present": "-N", "all": "-K"}.get(str(labels), "") if labels is not None else ""
    return PAPER_MODELS.get(f"{matcher}{suffix}") or PAPER_MODELS.get(str(matcher))


def _difficulty(setting: str | None) -> str | None:
    parts = str(setting or "").split("/")
    return next((p for p in parts if p in DIFFICULTIES), None)


def _lookup(table: str, column: str, row: str | None) -> Reference | None:
    data = paper_tables()[_TABLE_KEY[table]]
    if row is None or row not in data["rows"] or column not in data["columns"]:
        return None
    value = data["rows"][row][data["columns"].index(column)]
    return None if value is None else Reference(table=table, column=column, row=row, percent=float(value))


def reference(*, command: str, dataset: str | None, setting: str | None, n_way: int | None, metric: str,
              row: str | None) -> Reference | None:
    """The paper's figure for one report cell, or None where the paper has none.

    Args:
        command: the command that wrote the run (``run``, ``classify``, ``rearrange``).
        dataset: the dataset (``apc``, ``lvis``, ``sim``, …).
        setting: the run's setting (``hard``, ``same_instance/easy``, …).
        n_way: the run's ``n_way``.
        metric: the metric in the cell (``accuracy``, ``top1``, …).
        row: the paper's row name (:func:`paper_model` / :func:`paper_prompts`).

    Returns:
        The :class:`Reference`, or None.
    """
    if command == "classify":
        # Table II is zero-shot classification of APC crops: no figure for another dataset's crops.
        column = _TOP.get(metric) if dataset == "apc" else None
        return _lookup("II", column, row) if column else None
    if metric != "accuracy":
        return None
    if dataset == "apc" and command == "run":
        difficulty = _difficulty(setting)
        return _lookup("I", f"APC {difficulty.capitalize()}", row) if difficulty else None
    if dataset == "lvis" and command == "run":
        return _lookup("I", f"LVIS {n_way}-way", row)
    instance = next((p for p in str(setting or "").split("/") if p in _INSTANCE), None)
    return _lookup("III", _INSTANCE[instance], row) if instance else None
