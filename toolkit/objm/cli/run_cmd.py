"""``objm run``: benchmark a matcher on a dataset (Hydra-configured)."""

from __future__ import annotations

from typing import Any, Callable

import typer

from objm.cli.hydra_command import hydra_command, print_sweep_table, sweep_job_count as _count

OVERRIDES_HELP = "Hydra overrides, e.g. matcher=colour_hist dataset=sim n_way=8 hydra.run.dir=DIR."


def register(app: typer.Typer) -> None:
    """Add the ``run`` command to ``app``."""
    hydra_command(
        app, "run",
        help="Benchmark a matcher on a dataset and score it with the paper's accuracy.\n\n"
        "Example: objm run matcher=colour_hist dataset=sim n_way=8",
        overrides_help=OVERRIDES_HELP,
        runner=_task,
        print_results=print_results,
        print_sweep_summary=print_sweep_summary,
    )


def _task() -> Callable[..., dict[str, Any]]:
    """The task each ``objm run`` job runs, imported only then (start-up stays light)."""
    from objm.commands.benchmark import run_benchmark

    return run_benchmark


def _fmt_acc(metrics: dict[str, Any]) -> str:
    acc = metrics.get("accuracy")
    if acc is None:
        return "n/a (no valid targets)"
    return f"{100 * acc:.1f}%  ({metrics['correct']}/{metrics['valid']})"


def _open_world(metrics: dict[str, Any]) -> bool:
    """Whether the open-world figures say more than the accuracy: some target had no partner, or
    was left unmatched (on balanced, fully matched problems F1 equals the accuracy)."""
    return bool(metrics.get("unpartnered")) or (
        isinstance(metrics.get("pairs_predicted"), int) and metrics.get("pairs_predicted") != metrics.get("targets"))


def _fmt_rate(metrics: dict[str, Any], key: str, num: str | None = None, den: str | None = None) -> str:
    value = metrics.get(key)
    if value is None:
        return "n/a"
    counts = f"  ({metrics[num]}/{metrics[den]})" if num and den and num in metrics and den in metrics else ""
    return f"{100 * value:.1f}%{counts}"


def _fmt_way(results: dict[str, Any]) -> str:
    """The objects per problem the run really had: ``8``, or ``3–6 (mean 4.2)`` for datasets whose
    problems bring their own sizes (apc, folder); older results: their sources, else ``n_way``."""
    objects = results.get("objects_per_problem")
    if isinstance(objects, dict) and {"min", "max", "mean"} <= set(objects):
        lo, hi = objects["min"], objects["max"]
        held = str(lo) if lo == hi else f"{lo}–{hi} (mean {objects['mean']:.1f})"
        way = results.get("n_way")
        # A configured n_way with distractors/missing objects: the n-way, and what the current scene held.
        return held if way is None or held == str(way) else f"{way} (current scene: {held})"
    span = results.get("sources_per_problem")
    if not span:
        return str(results.get("n_way"))
    lo, hi = span
    return str(lo) if lo == hi else f"{lo}–{hi}"


def print_results(results: dict[str, Any]) -> None:
    """One run's result: a small table and the path of its results.json."""
    from rich.table import Table

    from objm.console import emit_table, note

    table = Table(title="objm run", show_header=True, header_style="bold")
    metrics = results["metrics"]
    # Unbalanced problems (distractors, missing objects) or unmatched targets: the open-world figures too.
    wide = _open_world(metrics)
    for col in ("matcher", "dataset", "setting", "n_way", "problems", "accuracy",
                *(("no-match", "precision", "recall", "F1") if wide else ())):
        table.add_column(col, overflow="fold")  # folded in a narrow terminal, never cut
    choices = results.get("choices", {})
    table.add_row(
        str(choices.get("matcher", results.get("matcher"))),
        str(choices.get("dataset", results.get("dataset"))),
        str(results.get("setting") or "-"),
        _fmt_way(results),
        str(results.get("n_problems")),
        *_result_cells(metrics, wide),
    )
    emit_table(table)
    if results.get("weights") == "random":
        note("[yellow]warning:[/] random weights — not a pretrained result")
    note(f"results: {results['run_dir']}/results.json", highlight=False, soft_wrap=True)


def print_sweep_summary(job_returns: Any) -> list[Any]:
    """A table over every job of a multirun, with each job's directory; returns the failures."""
    flat = [jr for batch in (job_returns or []) for jr in (batch if isinstance(batch, list) else [batch])]
    # Open-world jobs (distractors, missing objects, a threshold): their F1 and no-match rate beside the accuracy.
    wide = any(isinstance(jr._return_value, dict) and _open_world(jr._return_value.get("metrics") or {})
               for jr in flat)
    columns = ["accuracy", *(("no-match", "precision", "recall", "F1") if wide else ())]
    failures, _ = print_sweep_table(job_returns, f"objm sweep: {_count(job_returns)} job(s)", columns,
                                    lambda results: _result_cells(results["metrics"], wide))
    return failures


def _result_cells(metrics: dict[str, Any], wide: bool) -> list[str]:
    """A run's result cells (its table, a sweep's row): the accuracy, and with ``wide`` the open-world
    figures (no-match, precision, recall, F1)."""
    cells = [_fmt_acc(metrics)]
    if wide:
        cells += [_fmt_rate(metrics, "no_match_rate", "left_unmatched", "unpartnered"),
                  _fmt_rate(metrics, "precision", "pairs_correct", "pairs_predicted"),
                  _fmt_rate(metrics, "recall", "pairs_correct", "partnered"), _fmt_rate(metrics, "f1")]
    return cells
