"""``objm config``: show composed configs and list config groups."""

from __future__ import annotations

from typing import List, Optional

import typer

app = typer.Typer(help="Inspect configuration: the composed config and every group's options.",
                  no_args_is_help=True)

COMMANDS = ("run", "classify", "rearrange", "prompts_tune")


@app.command("show", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def show(
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides, as for the command.",
                                                    show_default=False),
    command: str = typer.Option("run", "--command", "-c", help=f"Whose config: {', '.join(COMMANDS)}."),
    resolve: bool = typer.Option(False, "--resolve", help="Resolve ${…} interpolations."),
) -> None:
    """Print the config a command would run with (YAML)."""
    from omegaconf import OmegaConf

    from objm.console import out
    from objm.errors import ConfigError
    from objm.config.compose import compose

    if command not in COMMANDS:
        raise ConfigError(f"unknown command {command!r} for config show", hint=f"choose one of {', '.join(COMMANDS)}")
    cfg = compose(command, list(overrides or []), job_name=command)
    _validate(cfg)
    try:
        text = OmegaConf.to_yaml(cfg, resolve=resolve)
    except Exception as exc:
        raise ConfigError(f"cannot resolve the config: {' '.join(str(exc).split())}") from exc
    out.print(text.rstrip(), highlight=False, markup=False)


def _validate(cfg: object) -> None:
    """Check the top-level knobs as the command itself would (``n_way=abc`` is an error, exit 2)."""
    from omegaconf.errors import OmegaConfBaseException

    from objm.errors import ConfigError
    from objm.config.knobs import validate_knobs

    try:
        validate_knobs(cfg)  # type: ignore[arg-type]
    except OmegaConfBaseException as exc:  # an unresolvable interpolation in a knob
        raise ConfigError(f"cannot resolve the config: {' '.join(str(exc).split())}") from exc


@app.command("groups")
def groups() -> None:
    """List every config group and its options (plugins without YAML included, marked *)."""
    from rich.table import Table

    from objm.console import out
    from objm.config.compose import list_groups
    from objm.paths import config_dir

    root = config_dir()
    table = Table(title="config groups", header_style="bold")
    table.add_column("group")
    table.add_column("options (select with group=option)", overflow="fold")
    any_ep = False
    for group, options in list_groups().items():
        shown = []
        for opt in options:
            if (root / group / f"{opt}.yaml").exists() or group.startswith("hydra"):
                shown.append(opt)
            else:
                shown.append(f"{opt}*")
                any_ep = True
        table.add_row(group, ", ".join(shown) or "[dim](none installed)[/]")
    out.print(table)
    if any_ep:
        out.print("* an installed plugin that ships no YAML: its constructor defaults are its config")
