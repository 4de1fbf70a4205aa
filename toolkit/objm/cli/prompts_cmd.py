"""``objm prompts``: prompt sets for the semantic matchers; ``tune`` chooses descriptions per class."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, List, Optional

import typer

from objm.cli.completion import overrides_completion

app = typer.Typer(help="Prompt sets: tune text descriptions for your own objects.", no_args_is_help=True)

_TUNE_HELP = (
    "Choose each class's descriptions from a few reference crops; measure on held-out crops.\n\n"
    "Crops: the configured dataset's (dataset=…, n_problems=…) or crops=DIR (DIR/<label>/*.png, as objm "
    "classify crops=DIR; --crops DIR is an alias). "
    "Candidates: --candidates FILE (a prompt file, or a plain 'label: \\[descriptions]' mapping), "
    "the current prompt set (prompts=…), LVIS synonyms (dataset=lvis), --interactive. "
    "Writes the prompt file (--out) for prompts=file prompts.path=FILE, and beside it a JSON report and the "
    "tuning's log (<out stem>.log, appended: the command, each stage's counts and time, warnings, how it ended).\n\n"
    "Example: objm prompts tune dataset=sim --candidates pkg://objm_datasets/sim_descriptions.yaml --shots 3 "
    "--keep 2 --out tuned.yaml"
)


@app.command("tune", context_settings={"allow_extra_args": True, "ignore_unknown_options": True}, help=_TUNE_HELP)
def tune(
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides: dataset=…, matcher.model=…, "
                                                    "prompts=…, seed=…", show_default=False,
                                                    autocompletion=overrides_completion("prompts_tune")),
    shots: int = typer.Option(3, "--shots", help="Reference (tuning) crops per class; the rest are held out."),
    keep: int = typer.Option(2, "--keep", help="The most descriptions kept per class."),
    candidates: Optional[List[str]] = typer.Option(None, "--candidates", help="A file of candidate descriptions "
                                                   "(repeatable; pkg://package/file allowed)."),
    current: bool = typer.Option(True, "--current/--no-current", help="The current prompt set's descriptions "
                                 "are candidates too."),
    lvis: Optional[bool] = typer.Option(None, "--lvis-synonyms/--no-lvis-synonyms",
                                        help="LVIS synonyms and definitions as candidates "
                                        "\\[default: on for dataset=lvis]", show_default=False),
    interactive: bool = typer.Option(False, "--interactive", help="Type candidate descriptions per class "
                                     "(';'-separated)."),
    crops: Optional[Path] = typer.Option(None, "--crops", help="Alias of the override crops=DIR: a folder of "
                                         "crops per class (DIR/<label>/*.png) instead of the dataset."),
    template: Optional[List[str]] = typer.Option(None, "--template", help="Templates of the new descriptions "
                                                 "(repeatable) \\[default: the first candidate file's, else "
                                                 "'A picture of a {}']", show_default=False),
    selection: str = typer.Option("auto", "--selection", help="auto (the better on the tuning crops), cosine "
                                  "or accuracy."),
    out: Path = typer.Option(Path("prompts_tuned.yaml"), "--out", help="The prompt file to write (the report "
                             "goes to <out stem>.report.json, the log to <out stem>.log)."),
    cfg_part: Optional[str] = typer.Option(None, "--cfg", "-c", help="Print the composed config and stop: job, "
                                           "hydra or all (as Hydra's --cfg).", show_default=False),
    package: Optional[str] = typer.Option(None, "--package", "-p", help="With --cfg: only this node."),
    resolve: bool = typer.Option(False, "--resolve", help="With --cfg: resolve interpolations."),
    info: bool = typer.Option(False, "--info", help="Print the config search path, defaults list and chosen "
                              "options, and stop."),
) -> None:
    from objm.cli.config_cmd import print_config, print_info
    from objm.config.compose import compose
    from objm.commands.tune import run_tuning

    overrides = crops_alias(list(overrides or []), crops)
    if info:
        print_info("prompts_tune", overrides)
        return
    if cfg_part is not None:
        print_config("prompts_tune", overrides, part=cfg_part, package=package, resolve=resolve)
        return
    import logging
    import sys
    import time
    from contextlib import nullcontext

    from objm.runs.runlog import FILE_ONLY, command_line, console_logging, file_logging, log_job_end

    cfg = compose("prompts_tune", overrides)
    ask = _ask if interactive else None
    # No run directory: the tuning's log (run.log's content) goes beside the prompt file, appended.
    log_path = Path(out).expanduser().with_suffix(".log")
    typed = sys.argv[3:] if sys.argv[1:3] == ["prompts", "tune"] else [*overrides, "--out", str(out)]
    started = time.perf_counter()
    target = Path(out).expanduser()
    # Kept where the prompt file exists (written now, or by an earlier tuning this log belongs to).
    logged = nullcontext() if target.is_dir() else file_logging(log_path, keep=target.is_file)  # --out DIR: an error
    with logged, console_logging():  # warnings as `objm run` prints them (no Hydra job here)
        log = logging.getLogger("objm.job")
        log.info("command: %s", command_line("prompts tune", typed), extra=FILE_ONLY)
        try:
            result, paths = run_tuning(cfg, shots=shots, keep=keep, candidate_files=list(candidates or []),
                                       use_current=current, use_lvis=lvis, ask=ask, crops_dir=None,
                                       templates=list(template or []) or None, selection=selection, out=out)
        except BaseException as exc:
            log_job_end(time.perf_counter() - started, exc)
            raise
        log_job_end(time.perf_counter() - started)
    paths["log"] = log_path
    print_tuning(result.report, paths)


def crops_alias(overrides: list[str], crops: Optional[Path]) -> list[str]:
    """The overrides with ``--crops DIR`` as the override ``crops=DIR`` (the spelling ``objm classify`` takes).

    Raises:
        ConfigError: both spellings, naming different folders.
    """
    if crops is None:
        return overrides
    from objm.errors import ConfigError

    keys = ("crops", "+crops", "++crops")
    given = [o.split("=", 1)[1].strip("'\"") for o in overrides if o.split("=", 1)[0] in keys]
    if given and any(Path(g).expanduser() != crops.expanduser() for g in given):
        raise ConfigError(f"--crops {crops} and crops={given[-1]} name different folders",
                          hint=f"give one of them: crops={crops}")
    # A quoted Hydra value, so a path with spaces, commas or '=' stays one string: a quote is
    # escaped, and so are the backslashes just before a quote or the end (Hydra's quoting rule).
    text = re.sub(r"(\\*)('|$)", lambda m: m.group(1) * 2 + ("\\'" if m.group(2) else ""), str(crops))
    return [o for o in overrides if o.split("=", 1)[0] not in keys] + [f"crops='{text}'"]


def _ask(label: str, existing: list[str]) -> str:
    shown = "; ".join(existing[:4]) + (" …" if len(existing) > 4 else "")
    return typer.prompt(f"{label} [now: {shown or '-'}] descriptions (';'-separated, empty: none)",
                        default="", show_default=False, err=True)


def _pct(v: Any) -> str:
    return "—" if v is None else f"{100 * v:.1f}"


def _arrow(before: Any, after: Any) -> str:
    if before is None or after is None:
        return "—"
    colour = "green" if after > before else "red" if after < before else "default"
    return f"{_pct(before)} → [{colour}]{_pct(after)}[/]"


def print_tuning(report: dict[str, Any], paths: dict[str, Path]) -> None:
    """The per-class before/after table (held-out crops), the overall change, and the files written."""
    from rich.table import Table

    from objm.console import out

    table = Table(title="objm prompts tune: held-out crops, before → after [%]", header_style="bold")
    for col in ("class", "tune", "held out", "top-1", "top-5", "kept descriptions"):
        table.add_column(col, justify="right" if col in ("tune", "held out") else "left",
                         overflow="fold", max_width=60 if col == "kept descriptions" else None)
    for label, row in report["per_class"].items():
        table.add_row(label, str(row["n_tune"]), str(row["n_held_out"]),
                      _arrow(row["before"]["top1"], row["after"]["top1"]),
                      _arrow(row["before"]["top5"], row["after"]["top5"]),
                      "; ".join(row["kept"]) if row["tuned"] else "[dim](unchanged)[/]")
    held = report["held_out"]
    table.add_section()
    table.add_row("[bold]all[/]", str(report["n_tune"]), str(report["n_held_out"]),
                  _arrow(held["before"]["top1"], held["after"]["top1"]),
                  _arrow(held["before"]["top5"], held["after"]["top5"]), "")
    out.print(table)
    change = held["change"]
    tuning = report["tuning"]
    out.print(f"held-out top-1 {_pct(held['before']['top1'])}% → {_pct(held['after']['top1'])}% "
              f"({100 * change['top1']:+.1f}), "
              f"top-5 {_pct(held['before']['top5'])}% → {_pct(held['after']['top5'])}% "
              f"({100 * change['top5']:+.1f}) on {held['n']} crops", highlight=False)
    out.print(f"selection: {report['selection']} (tuning top-1: cosine {_pct(tuning['cosine']['top1'])}%, "
              f"accuracy {_pct(tuning['accuracy']['top1'])}%)", highlight=False)
    if report["meta"].get("weights") == "random":
        out.print("[yellow]warning:[/] random weights — not a pretrained result")
    for warning in report.get("warnings", []):
        out.print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
    out.print(f"prompt file: {paths['prompts']}", highlight=False, soft_wrap=True)
    out.print(f"report: {paths['report']}" + (f", log: {paths['log']}" if paths.get("log") else ""),
              highlight=False, soft_wrap=True)
    out.print(f"use it: objm run prompts=file prompts.path={paths['prompts']}", highlight=False, soft_wrap=True)
