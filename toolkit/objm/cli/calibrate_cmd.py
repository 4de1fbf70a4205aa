"""``objm calibrate``: fit a matcher's "no match" (normalisation, temperature, threshold) for unbalanced problems."""

from __future__ import annotations

from typing import Any, Callable

import typer

from objm.cli.hydra_command import hydra_command, print_sweep_table, sweep_job_count as _count

OVERRIDES_HELP = ("Hydra overrides, e.g. matcher=colour_hist dataset.distractors=2 dataset.missing=1 "
                  "calibrate.heldout_seed=1; --out FILE stands for calibrate.out=FILE.")


def register(app: typer.Typer) -> None:
    """Add the ``calibrate`` command to ``app``."""
    hydra_command(
        app, "calibrate",
        help="Fit the assigner's score normalisation, temperature and threshold that maximise F1 of the "
        "predicted pairs on unbalanced problems (fit on one seed's problems), report it on held-out problems, "
        "and write a calibration file for assigner.calibration=FILE, with its precision-recall curve beside it "
        "(<stem>.pr.png).\n\n"
        "Example: objm calibrate matcher=colour_hist dataset.distractors=2 dataset.missing=1 --out cal.yaml",
        overrides_help=OVERRIDES_HELP,
        runner=_task,
        print_results=print_results,
        print_sweep_summary=print_sweep_summary,
        aliases={"--out": "calibrate.out"},
    )


def _task() -> Callable[..., dict[str, Any]]:
    from objm.commands.calibrate import run_calibration

    return run_calibration


def _pct(value: Any) -> str:
    return "n/a" if value is None else f"{100 * value:.1f}%"


def print_results(results: dict[str, Any]) -> None:
    """The fitted setting, its F1 on the fit and held-out problems beside no threshold, and the files."""
    from rich.table import Table

    from objm.console import emit_table, note

    cal = results["calibration"]
    fit, held = cal["fit"], cal["held_out"]
    threshold = cal["threshold"]
    setting = f"normalise={cal['normalise']}" + (f" temperature={cal['temperature']:g}"
                                                  if cal["normalise"] == "softmax" else "")
    table = Table(title=f"objm calibrate: {cal['matcher']['name']}, {setting}, threshold="
                        f"{'none' if threshold is None else f'{threshold:.6g}'}", header_style="bold")
    for col in ("problems", "n", "F1 calibrated", "F1 no threshold", "precision", "recall", "no-match"):
        table.add_column(col, overflow="fold", justify="left" if col == "problems" else "right")
    table.add_row(f"fit (seed {fit['seed']})", str(fit["n_problems"]), _pct(fit["f1"]), _pct(fit["f1_uncalibrated"]),
                  _pct(fit["precision"]), _pct(fit["recall"]), _pct(fit["no_match_rate"]))
    table.add_row(f"held out (seed {held['seed']})", str(held["n_problems"]), _pct(held["f1"]),
                  _pct(held["f1_uncalibrated"]), _pct(held["precision"]), _pct(held["recall"]),
                  _pct(held["no_match_rate"]))
    emit_table(table)
    if results.get("weights") == "random":
        note("[yellow]warning:[/] random weights — not a pretrained result")
    note(f"calibration: {results['calibration_file']}", highlight=False, soft_wrap=True)
    note(f"precision-recall curve: {results['pr_curve']}", highlight=False, soft_wrap=True)
    note(f"use it: objm run matcher={cal['matcher']['name']} assigner.calibration={results['calibration_file']}",
         highlight=False, soft_wrap=True)
    note(f"results: {results['run_dir']}/results.json", highlight=False, soft_wrap=True)


def print_sweep_summary(job_returns: Any) -> list[Any]:
    """A table over every job of a sweep: held-out F1 calibrated and without a threshold."""
    failures, _ = print_sweep_table(
        job_returns, f"objm calibrate sweep: {_count(job_returns)} job(s)", ["held-out F1", "no threshold"],
        lambda r: [_pct(r["calibration"]["held_out"]["f1"]), _pct(r["calibration"]["held_out"]["f1_uncalibrated"])])
    return failures
