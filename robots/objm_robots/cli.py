"""``objm rearrange``: the simulated robot rearranges a table to match a goal image (Hydra-configured).

A command plugin: objm's pyproject registers :func:`register` in the ``objm.commands``
entry-point group, and ``objm.cli.app`` imports this module only when the command is
looked up (its help, or a run); the robot itself (:mod:`objm_robots.runner`) only when
a job runs. The core CLI imports nothing from ``objm_robots``.
"""

from __future__ import annotations

from typing import Any, Callable

import typer

from objm.cli.hydra_command import hydra_command, print_sweep_table, sweep_job_count as _count
from objm.console import percent

OVERRIDES_HELP = ("Hydra overrides, e.g. matcher=colour_hist segmenter=depth_tabletop scene.n_objects=6 "
                  "scene.setting=cross_instance episodes=3 hydra.run.dir=DIR.")


def _task() -> Callable[..., dict[str, Any]]:
    """The task each ``objm rearrange`` job runs, imported only then (start-up stays light)."""
    from objm_robots.runner import run_rearrangement

    return run_rearrangement


def register(app: typer.Typer) -> None:
    """Add the ``rearrange`` command to ``app``."""
    hydra_command(
        app, "rearrange",
        help="Rearrange a simulated table to match a goal image with a Panda: segment, match, plan, "
        "pick and place, and measure success.\n\n"
        "Example: objm rearrange matcher=ground_truth segmenter=sim_ground_truth scene.n_objects=4 seed=0",
        overrides_help=OVERRIDES_HELP,
        runner=_task,
        print_results=print_results,
        print_sweep_summary=print_sweep_summary,
    )


def print_results(results: dict[str, Any]) -> None:
    """One run: matching accuracy beside the paper's, rearrangement success, what failed, results.json."""
    from rich.table import Table

    from objm.console import emit_table, note

    m = results["metrics"]
    paper = results.get("paper")
    # scene.distractors / scene.missing: the objects counted are the achievable ones (in both scenes).
    open_world = bool(m.get("distractors") or m.get("missing"))
    table = Table(title="objm rearrange", header_style="bold", show_header=False)
    table.add_column("", style="bold", overflow="fold")
    table.add_column("", overflow="fold")
    rows = [
        ("matcher", str(results.get("choices", {}).get("matcher", results["matcher"]))),
        ("segmenter", str(results["segmenter"])),
        ("setting", f"{results['setting']}, {results['n_objects']} objects, {results['episodes']} episode(s)"),
        ("matching accuracy", f"{percent(m['accuracy'])} ({m['correct']}/{m['valid']})"),
        ("paper (Table III)", f"{paper['accuracy']:.1f}% ({paper['row']}, real robot)" if paper else "-"),
        ("achievable objects in place" if open_world else "objects in place",
         f"{percent(m['object_success'])} ({m['objects_in_place']}/{m['objects']}, within {results['success_cm']:g} cm)"),
        ("episode success", f"{percent(m['episode_success'])} ({m['episodes_succeeded']}/{results['episodes']})"),
        ("position error", "n/a" if m["mean_error_cm"] is None else
         f"mean {m['mean_error_cm']:.2f} cm, median {m['median_error_cm']:.2f} cm"),
    ]
    if m.get("occluded_objects") is not None:  # results of runs before scene.occlusion have none
        rows.append(("occluded objects", "none" if not m["occluded_objects"] else
                     f"{m['occluded_objects']} in {m['episodes_with_occlusion']} episode(s), "
                     f"{m['occluded_in_place']} of them in place"))
    rows.extend(_open_world_rows(m))
    for key, value in rows:
        table.add_row(key, value)
    emit_table(table)
    t = results["timings_s"]
    split = ", ".join(f"{k} {t.get(k, 0):.1f}s" for k in ("physics", "rendering", "perception", "matching",
                                                         "planning"))
    note(f"grasps: {results['grasp_attempts']} attempted, {results['grasp_failures']} failed; "
              f"moves: {results['moves']} ({results['buffer_moves']} to buffers); "
              f"time: {t['total']:.1f}s ({split})", highlight=False)
    if results.get("failures"):
        note("what failed (objects out of place, by reason):", highlight=False)
        for reason, count in results["failures"].items():
            note(f"  {count} × {reason}", highlight=False, markup=False)
    if results.get("weights") == "random":
        note("[yellow]warning:[/] random weights — not a pretrained result")
    note(f"results: {results['run_dir']}/results.json", highlight=False, soft_wrap=True)


def _open_world_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """The summary's rows for distractors, missing goal objects and the no-match figures (none without them)."""
    rows = []
    if m.get("distractors"):
        cleared = m.get("distractors_cleared")
        rows.append(("distractors", f"{m['distractors_left_in_place']} of {m['distractors']} left in place, "
                     f"{m['distractors_moved_wrongly']} moved onto a goal (wrongly), "
                     f"{m['distractors_moved_aside']} moved aside"
                     + (f", {cleared} cleared to the bin" if cleared is not None else "")))
    if m.get("missing"):
        wrong = m.get("goals_wrongly_reported_missing") or 0
        rows.append(("missing goal objects", f"{m['missing_reported']} of {m['missing']} reported missing "
                     "(not attempted)" + (f"; {wrong} achievable goal(s) wrongly reported missing" if wrong else "")))
    if m.get("distractors") or m.get("missing"):
        rows.append(("matching (open world)", f"no-match {percent(m.get('no_match_rate'))} "
                     f"({m.get('left_unmatched')}/{m.get('unpartnered')}), precision {percent(m.get('precision'))}, "
                     f"recall {percent(m.get('recall'))}, F1 {percent(m.get('f1'))}"))
    return rows


def print_sweep_summary(job_returns: Any) -> list[Any]:
    """Every job's directory, then Table III over the sweep's finished jobs.

    Returns:
        The :class:`~objm.config.compose.JobFailure` of every failed job.
    """
    from rich.table import Table

    from objm.console import emit_table
    from objm_robots.table3 import table3

    failures, finished = print_sweep_table(
        job_returns, f"objm rearrange sweep: {_count(job_returns)} job(s)", ["outcome"],
        lambda results: [f"matching {percent(results['metrics']['accuracy'])}, "
                         f"in place {percent(results['metrics']['object_success'])}"])
    if finished:
        header, rows = table3(finished)
        t3 = Table(title="Table III (simulated): matching accuracy beside the paper's, and rearrangement success",
                   header_style="bold")
        for col in header:
            t3.add_column(col, overflow="fold")
        for row in rows:
            t3.add_row(*row)
        emit_table(t3)
    return failures
