"""One way to declare a Hydra-configured command (``run``, ``classify``, ``rearrange``).

Each such command takes Hydra overrides as extra arguments and ``-m/--multirun``,
runs its task through :func:`objm.config.compose.launch`, prints each job's results and,
for a sweep, a table over the jobs, exiting non-zero when a job failed.
"""

from __future__ import annotations

from typing import Any, Callable, List, Optional

import typer

from objm.cli.completion import overrides_completion
from objm.console import FORMAT_HELP, FORMATS

CFG_HELP = "Print the composed config and run nothing: job, hydra (the hydra node) or all (as objm config show)."
INFO_HELP = "Print the config search path, the defaults list and the chosen options, and run nothing."
MULTIRUN_HELP = "Sweep comma lists and range(): one job, and one directory, per combination."
FAIL_FAST_HELP = ("In a sweep (-m), skip the jobs after the first failed one. Works with Hydra's basic "
                  "launcher (the default, jobs one after another); with hydra/launcher=joblib or submitit "
                  "the jobs already dispatched run on.")


class SkippedJob:
    """What a sweep's job returns when ``--fail-fast`` skipped it after job ``after`` failed."""

    def __init__(self, after: Any) -> None:
        self.after = after

    def __repr__(self) -> str:
        return f"skipped (--fail-fast: job {self.after} failed)"


#: A command's task, as a zero-argument function that imports and returns the task function
#: (``function(cfg, run_dir, overrides, choices)``), so that start-up stays light and a reader can
#: follow the call.
Runner = Callable[[], Callable[..., dict[str, Any]]]


def hydra_command(app: typer.Typer, name: str, *, help: str, overrides_help: str, runner: Runner,
                  print_results: Callable[[dict[str, Any]], None],
                  print_sweep_summary: Callable[[Any], list[Any]],
                  aliases: dict[str, str] | None = None) -> Callable[..., None]:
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
        aliases: options that stand for a config key, e.g. ``{"--out": "calibrate.out"}``:
            ``--out FILE`` (or ``--out=FILE``) becomes the override ``calibrate.out=FILE``.

    Returns:
        The command function.
    """

    state: dict[str, Any] = {"multirun": False, "fail_fast": False, "failed": None, "format": "table", "typed": []}

    def task(cfg: Any) -> Any:
        import time

        from hydra.core.hydra_config import HydraConfig

        from objm.runs.runlog import log_job, log_job_end

        hc = HydraConfig.get()
        if state["failed"] is not None:  # --fail-fast: an earlier job of this sweep failed
            return SkippedJob(state["failed"])
        choices = {k: v for k, v in hc.runtime.choices.items() if not k.startswith("hydra") and v is not None}
        started = time.perf_counter()
        log_job(name, state["typed"], list(hc.overrides.task), hc.runtime.output_dir, choices)  # run.log's head
        try:
            results = runner()(cfg, hc.runtime.output_dir, list(hc.overrides.task), choices)
        except BaseException as exc:
            log_job_end(time.perf_counter() - started, exc)
            if state["fail_fast"] and isinstance(exc, Exception):
                state["failed"] = hc.job.get("num", 0)
            raise
        log_job_end(time.perf_counter() - started)
        print_job(results, print_results, fmt=state["format"], multirun=state["multirun"])
        return results

    @app.command(name, context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                                         "help_option_names": ["-h", "--help"]}, help=help)
    def command(
        overrides: Optional[List[str]] = typer.Argument(None, help=overrides_help, show_default=False,
                                                        autocompletion=overrides_completion(name)),
        multirun: bool = typer.Option(False, "-m", "--multirun", help=MULTIRUN_HELP),
        fmt: str = typer.Option("table", "--format", help=FORMAT_HELP, metavar="table|markdown|csv|json",
                                autocompletion=lambda: list(FORMATS)),
        fail_fast: bool = typer.Option(False, "--fail-fast", help=FAIL_FAST_HELP),
        cfg_part: Optional[str] = typer.Option(None, "--cfg", "-c", help=CFG_HELP, metavar="job|hydra|all",
                                               autocompletion=lambda: ["job", "hydra", "all"]),
        package: Optional[str] = typer.Option(None, "--package", "-p", help="With --cfg: print only this node."),
        resolve: bool = typer.Option(False, "--resolve", help="With --cfg: resolve ${…} interpolations."),
        info: bool = typer.Option(False, "--info", help=INFO_HELP),
    ) -> None:
        overrides = aliased(list(overrides or []), aliases or {})
        if cfg_part is not None or info:  # Hydra's --cfg / --info: show, run nothing (objm config show)
            from objm.cli.config_cmd import print_config, print_info

            if info:
                return print_info(name, list(overrides or []))
            return print_config(name, list(overrides or []), part=cfg_part or "job", package=package,
                                resolve=resolve)
        from objm.config.compose import launch
        from objm.console import formatted

        typed = (["-m"] if multirun else []) + ([f"--format={fmt}"] if fmt != "table" else []) \
            + (["--fail-fast"] if fail_fast else []) + list(overrides or [])
        state.update(multirun=multirun, fail_fast=fail_fast, failed=None, format=fmt, typed=typed)
        with formatted(fmt):
            try:
                returned = launch(name, task, list(overrides or []) + _log_to_stderr(fmt), multirun=multirun)
            finally:
                from objm.runs.runlog import release_job_logging

                release_job_logging()  # run.log closed; nothing logged later lands in it
            if multirun:
                failures = print_sweep_summary(returned)
                if failures:
                    raise typer.Exit(code=failures[0].exit_code)

    return command


def aliased(args: list[str], aliases: dict[str, str]) -> list[str]:
    """``args`` with each alias option (``--out FILE``, ``--out=FILE``) turned into its override (``key=FILE``).

    Raises:
        ConfigError: an alias option without a value.
    """
    from objm.errors import ConfigError

    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        flag, eq, value = arg.partition("=")
        if flag in aliases and eq:
            out.append(f"{aliases[flag]}={value}")
        elif arg in aliases:
            if i + 1 >= len(args):
                raise ConfigError(f"{arg} needs a value", hint=f"e.g. {arg} FILE")
            out.append(f"{aliases[arg]}={args[i + 1]}")
            i += 1
        else:
            out.append(arg)
        i += 1
    return out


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
    from rich.markup import escape
    from rich.table import Table

    from objm.console import emit_json, emit_table, note, output_format
    from objm.config.compose import JobFailure

    flat = [jr for batch in (job_returns or []) for jr in (batch if isinstance(batch, list) else [batch])]
    table = Table(title=title, header_style="bold")
    for col in ("job", "overrides", *columns, "directory"):
        table.add_column(col, overflow="fold")
    failures: list[Any] = []
    finished: list[dict[str, Any]] = []
    errors: dict[str, list[int]] = {}  # one error text → the jobs that failed with it
    records: list[dict[str, Any]] = []
    for num, jr in enumerate(flat):
        value = jr._return_value  # read directly: the property re-raises a failed job's error
        where = str(jr.hydra_cfg.hydra.runtime.output_dir) if jr.hydra_cfg is not None else ""
        record: dict[str, Any] = {"job": num, "overrides": list(jr.overrides or [])}
        if isinstance(value, dict):
            finished.append(value)
            row, where = cells(value), value["run_dir"]
            record.update(status="finished", results=_results_record(value))
        elif isinstance(value, SkippedJob):
            row = [f"[dim]skipped[/] (--fail-fast, job {value.after} failed)"] + ["-"] * (len(columns) - 1)
            record.update(status="skipped")
        else:
            if isinstance(value, JobFailure):
                failures.append(value)
                why = str(value.error)
            elif isinstance(value, BaseException):
                why = f"{type(value).__name__}: {value}"
            else:
                why = repr(value)
            errors.setdefault(why, []).append(num)
            row = [f"[red]failed[/] (error {list(errors).index(why) + 1})"] + ["[red]failed[/]"] * (len(columns) - 1)
            record.update(status="failed", error=why)
        record["directory"] = where
        records.append(record)
        table.add_row(str(num), escape(" ".join(jr.overrides or [])), *row, escape(where))
    if output_format() == "json":
        emit_json(records)
    else:
        emit_table(table)
    for ref, (why, jobs) in enumerate(errors.items(), 1):
        note(f"[red]error {ref}[/] ({_job_list(jobs)}): {escape(why)}", highlight=False)
    return failures, finished


def _log_to_stderr(fmt: str) -> list[str]:
    """Hydra's overrides that send its console logs to stderr where stdout holds a machine format."""
    if fmt == "table":
        return []
    # Hydra's own log (a StreamHandler); objm's job log (conf/hydra/job_logging/objm.yaml)
    # is on objm's stderr console already.
    return ["hydra.hydra_logging.handlers.console.stream=ext://sys.stderr"]


def _job_list(jobs: list[int]) -> str:
    """``job 3``, or ``28 jobs: 0–27``, or ``3 jobs: 0, 2, 5``."""
    if len(jobs) == 1:
        return f"job {jobs[0]}"
    spans: list[list[int]] = []
    for j in jobs:
        if spans and j == spans[-1][1] + 1:
            spans[-1][1] = j
        else:
            spans.append([j, j])
    text = ", ".join(str(a) if a == b else f"{a}–{b}" for a, b in spans)
    return f"{len(jobs)} jobs: {text}"


def _results_record(results: dict[str, Any]) -> dict[str, Any]:
    """The record a job's ``results.json`` holds (what the task returned, where that file is missing)."""
    import json
    from pathlib import Path

    path = Path(str(results.get("run_dir", ""))) / "results.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return results


def print_job(results: dict[str, Any], print_results: Callable[[dict[str, Any]], None], *, fmt: str,
              multirun: bool) -> None:
    """Print one job's results in format ``fmt``: JSON prints its results.json record; in a sweep
    the machine formats print only the sweep's table (one parseable document)."""
    from objm.console import emit_json, formatted, note

    with formatted(fmt):
        if multirun and fmt != "table":
            return
        if fmt == "json":
            emit_json(_results_record(results))
            note(f"results: {results.get('run_dir')}/results.json", highlight=False, soft_wrap=True)
        else:
            print_results(results)


def sweep_job_count(job_returns: Any) -> int:
    """How many jobs a multirun's return holds (Hydra nests them in batches)."""
    return sum(len(b) if isinstance(b, list) else 1 for b in (job_returns or []))
