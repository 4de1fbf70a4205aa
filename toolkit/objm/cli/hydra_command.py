"""One way to declare a Hydra-configured command (``run``, ``classify``, ``rearrange``).

Each such command takes Hydra overrides as extra arguments and ``-m/--multirun``,
runs its task through :func:`objm.config.compose.launch`, prints each job's results and,
for a sweep, a table over the jobs, exiting non-zero when a job failed.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, List, Optional, Union

import typer

MULTIRUN_HELP = "Sweep comma lists and range(): one job, and one directory, per combination."


#: A command's task, as a zero-argument function that imports and returns the task function
#: (``function(cfg, run_dir, overrides, choices)``), so that start-up stays light and a reader can
#: follow the call; or, the older form, its ``"module:function"`` path.
Runner = Union[Callable[[], Callable[..., dict[str, Any]]], str]


def _runner(runner: Runner) -> Callable[..., dict[str, Any]]:
    if not isinstance(runner, str):
        return runner()
    module, _, attr = runner.partition(":")  # the "module:function" form (objm rearrange, for now)
    return getattr(importlib.import_module(module), attr)


def hydra_command(app: typer.Typer, name: str, *, help: str, overrides_help: str, runner: Runner,
                  print_results: Callable[[dict[str, Any]], None],
                  print_sweep_summary: Callable[[Any], list[Any]]) -> Callable[..., None]:
    """Add a Hydra-configured command to ``app``.

    Args:
        app: the Typer application.
        name: the command's name, also its primary config (``conf/<name>.yaml``) and job name.
        help: the command's help text.
        overrides_help: help for its overrides argument (with examples).
        runner: a zero-argument function that imports and returns the task function, run as
            ``function(cfg, run_dir, overrides, choices)`` in each job; called only when a job runs,
            so start-up stays light. A ``"module:function"`` string is accepted too.
        print_results: prints one job's results.
        print_sweep_summary: prints a table over a sweep's jobs; returns the failures.

    Returns:
        The command function.
    """

    def task(cfg: Any) -> dict[str, Any]:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        choices = {k: v for k, v in hc.runtime.choices.items() if not k.startswith("hydra") and v is not None}
        results = _runner(runner)(cfg, hc.runtime.output_dir, list(hc.overrides.task), choices)
        print_results(results)
        return results

    @app.command(name, context_settings={"allow_extra_args": True, "ignore_unknown_options": True}, help=help)
    def command(
        overrides: Optional[List[str]] = typer.Argument(None, help=overrides_help, show_default=False),
        multirun: bool = typer.Option(False, "-m", "--multirun", help=MULTIRUN_HELP),
    ) -> None:
        from objm.config.compose import launch

        returned = launch(name, task, list(overrides or []), multirun=multirun)
        if multirun:
            failures = print_sweep_summary(returned)
            if failures:
                raise typer.Exit(code=failures[0].exit_code)

    return command


def print_sweep_table(job_returns: Any, title: str, columns: list[str],
                      cells: Callable[[dict[str, Any]], list[str]]) -> tuple[list[Any], list[dict[str, Any]]]:
    """Print a table over every job of a multirun: number, overrides, result columns, directory.

    Args:
        job_returns: what :func:`objm.config.compose.launch` returned for the sweep.
        title: the table's title.
        columns: the result columns' headers.
        cells: a finished job's ``results.json`` content → one cell per column.

    Returns:
        ``(failures, finished)``: the :class:`~objm.config.compose.JobFailure` of every failed
        job, and the results of every finished one.
    """
    from rich.table import Table

    from objm.console import out
    from objm.config.compose import JobFailure

    flat = [jr for batch in (job_returns or []) for jr in (batch if isinstance(batch, list) else [batch])]
    table = Table(title=title, header_style="bold")
    for col in ("job", "overrides", *columns, "directory"):
        table.add_column(col, overflow="fold")
    failures: list[Any] = []
    finished: list[dict[str, Any]] = []
    for num, jr in enumerate(flat):
        value = jr._return_value  # read directly: the property re-raises a failed job's error
        where = str(jr.hydra_cfg.hydra.runtime.output_dir) if jr.hydra_cfg is not None else ""
        if isinstance(value, dict):
            finished.append(value)
            row, where = cells(value), value["run_dir"]
        else:
            if isinstance(value, JobFailure):
                failures.append(value)
                why = str(value.error)
            elif isinstance(value, BaseException):
                why = f"{type(value).__name__}: {value}"
            else:
                why = repr(value)
            row = [f"[red]failed[/]: {why}"] + ["[red]failed[/]"] * (len(columns) - 1)
        table.add_row(str(num), " ".join(jr.overrides or []), *row, where)
    out.print(table)
    return failures, finished


def sweep_job_count(job_returns: Any) -> int:
    """How many jobs a multirun's return holds (Hydra nests them in batches)."""
    return sum(len(b) if isinstance(b, list) else 1 for b in (job_returns or []))
