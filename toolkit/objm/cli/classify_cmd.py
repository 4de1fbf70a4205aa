"""``objm classify``: zero-shot classification of crops by a prompt set (Hydra-configured)."""

from __future__ import annotations

from typing import Any, Callable

import typer

from objm.cli.hydra_command import hydra_command, print_sweep_table, sweep_job_count as _count
from objm.console import percent


OVERRIDES_HELP = "Hydra overrides, e.g. dataset=sim prompts=ensemble matcher.model=ViT-B-32 hydra.run.dir=DIR."


def register(app: typer.Typer) -> None:
    """Add the ``classify`` command to ``app``."""
    hydra_command(
        app, "classify",
        help="Zero-shot classification of a dataset's crops with a prompt set: top-1 and top-5 "
        "accuracy, per class and overall, beside random guessing (the paper's Table II). Crops: the "
        "dataset's, or crops=DIR (DIR/<label>/*.png; objm data crops writes one). The run directory holds "
        "predictions.jsonl, results.json and plots/confusion.png.\n\n"
        "Example: objm classify dataset=sim prompts=ensemble",
        overrides_help=OVERRIDES_HELP,
        runner=_task,
        print_results=print_results,
        print_sweep_summary=print_sweep_summary,
    )


def _task() -> Callable[..., dict[str, Any]]:
    """The task each ``objm classify`` job runs, imported only then (start-up stays light)."""
    from objm.commands.classify import run_classify

    return run_classify


def print_results(results: dict[str, Any]) -> None:
    """One classify run: per-class and overall top-1/top-5 beside random guessing, and where results.json is."""
    from rich.table import Table

    from objm.console import emit_table, output_format

    m = results["metrics"]
    per_class = Table(title=f"per class ({results['dataset']})", header_style="bold")
    for col in ("class", "crops", "top-1", "top-5"):
        per_class.add_column(col, justify="left" if col == "class" else "right", overflow="fold")
    for label, row in m["per_class"].items():
        per_class.add_row(label, str(row["n"]), percent(row["top1"]), percent(row["top5"]))
    if output_format() == "csv":  # one document that parses: the classes, then the whole set and chance
        per_class.add_row("(all)", str(m["n_crops"]), percent(m["top1"]), percent(m["top5"]))
        per_class.add_row("(random guess)", "", percent(m["random_top1"]), percent(m["random_top5"]))
        emit_table(per_class)
        _notes(results, m)
        return
    emit_table(per_class)
    prompts = (results.get("choices") or {}).get("prompts") or results.get("prompts")
    title = f"objm classify: {m['n_crops']} crops, {m['n_classes']} classes"
    opened = results.get("open_vocabulary")  # matcher.labels=vocabulary|auto
    if opened:
        title += f", open vocabulary: {opened['candidates']} candidate labels ({opened['label_set']})"
    table = Table(title=title, header_style="bold")
    for col in ("prompts", "top-1", "top-5"):
        table.add_column(col, justify="left" if col == "prompts" else "right", overflow="fold")
    table.add_row(str(prompts), f"{percent(m['top1'])}  ({m['correct_top1']}/{m['n_crops']})",
                  f"{percent(m['top5'])}  ({m['correct_top5']}/{m['n_crops']})")
    table.add_row("random guess", percent(m["random_top1"]), percent(m["random_top5"]), style="dim")
    emit_table(table)
    _notes(results, m)


def _notes(results: dict[str, Any], m: dict[str, Any]) -> None:
    """The lines beside a classify run's table: unnamed classes, random weights, where results.json is."""
    from objm.console import note

    opened = results.get("open_vocabulary")
    if opened and m.get("unnamed_classes"):
        note(f"[yellow]note:[/] no candidate names {', '.join(m['unnamed_classes'])}: those crops count wrong",
             highlight=False, soft_wrap=True)
    if results.get("weights") == "random":
        note("[yellow]warning:[/] random weights — not a pretrained result")
    note(f"results: {results['run_dir']}/results.json", highlight=False, soft_wrap=True)


def print_sweep_summary(job_returns: Any) -> list[Any]:
    """A table over every job of a classify multirun; returns the failed jobs' :class:`JobFailure`."""
    failures, _ = print_sweep_table(
        job_returns, f"objm classify sweep: {_count(job_returns)} job(s)", ["top-1", "top-5"],
        lambda results: [percent(results["metrics"]["top1"]), percent(results["metrics"]["top5"])])
    return failures
