"""``objm config``: show composed configs and list config groups."""

from __future__ import annotations

from typing import List, Optional

import typer

app = typer.Typer(help="Inspect configuration: the composed config and every group's options.",
                  no_args_is_help=True)

COMMANDS = ("run", "classify", "rearrange", "prompts_tune", "calibrate")


@app.command("show", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def show(
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides, as for the command.",
                                                    show_default=False),
    command: str = typer.Option("run", "--command", "-c", help=f"Whose config: {', '.join(COMMANDS)}."),
    resolve: bool = typer.Option(False, "--resolve", help="Resolve ${…} interpolations."),
    part: str = typer.Option("job", "--cfg", help="Which part: job (the command's config), hydra (the hydra "
                             "node) or all (both)."),
    package: Optional[str] = typer.Option(None, "--package", "-p", help="Print only this node (e.g. matcher)."),
    comments: bool = typer.Option(True, "--comments/--no-comments",
                                  help="Print each key's documented comment (from the shipped YAML files)."),
) -> None:
    """Print the config a command would run with (YAML, each key with its documented comment)."""
    from objm.errors import ConfigError

    if command not in COMMANDS:
        raise ConfigError(f"unknown command {command!r} for config show", hint=f"choose one of {', '.join(COMMANDS)}")
    print_config(command, list(overrides or []), part=part, package=package, resolve=resolve, comments=comments)


def print_config(command: str, overrides: list[str], *, part: str = "job", package: str | None = None,
                 resolve: bool = False, comments: bool = True) -> None:
    """Print a command's composed config (``objm config show``, ``objm run --cfg job``).

    Args:
        command: the primary config (``run``, ``classify``, …).
        overrides: Hydra overrides.
        part: ``job`` (without the hydra node), ``hydra`` (only it) or ``all``.
        package: print only this node (dotted path).
        resolve: resolve interpolations.
        comments: attach each key's comment from the shipped YAML files.

    Raises:
        ConfigError: an unknown part or package, or an unresolvable config (one line).
    """
    from omegaconf import DictConfig, OmegaConf

    from objm.console import out
    from objm.errors import ConfigError
    from objm.config.compose import compose

    if part not in ("job", "hydra", "all"):
        raise ConfigError(f"unknown --cfg {part!r}", hint="choose job, hydra or all")
    cfg = compose(command, overrides, job_name=command, with_hydra=True)
    job = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    _validate(job)
    shown = {"job": job, "hydra": OmegaConf.masked_copy(cfg, ["hydra"]), "all": cfg}[part]
    prefix: tuple[str, ...] = ()
    if package:
        node = OmegaConf.select(shown, package)
        if node is None:
            keys = ", ".join(str(k) for k in shown)
            raise ConfigError(f"--package {package!r}: no such node in the {part} config", hint=f"top-level keys: {keys}")
        shown, prefix = node, tuple(package.split("."))
    try:
        if not comments or not isinstance(shown, DictConfig):
            text = OmegaConf.to_yaml(shown, resolve=resolve)
        else:
            from objm.config.comments import composed_comments, to_commented_yaml
            from objm.config.compose import defaults_list
            from objm.paths import config_dir

            data = OmegaConf.to_container(shown, resolve=resolve)
            found = composed_comments([(p, pkg) for p, pkg, _ in defaults_list(command, overrides)], config_dir())
            text = to_commented_yaml(data, found, prefix)  # type: ignore[arg-type]
    except Exception as exc:
        raise ConfigError(f"cannot resolve the config: {' '.join(str(exc).split())}") from exc
    if package:
        text = f"# @package {package}\n{text}"
    out.print(text.rstrip(), highlight=False, markup=False, soft_wrap=True)


def print_info(command: str, overrides: list[str]) -> None:
    """What Hydra's ``--info`` shows: the config search path, the defaults list, the chosen options."""
    from objm.console import out
    from objm.config.compose import compose, defaults_list

    cfg = compose(command, overrides, job_name=command, with_hydra=True)
    lines = [f"objm {command}: config {command}.yaml, overrides: {' '.join(overrides) or '(none)'}", "",
             "Config search path (provider: path):"]
    for source in cfg.hydra.runtime.config_sources:
        lines.append(f"  {source.provider}: {source.schema}://{source.path}")
    lines += ["", "Defaults list (config path  package  parent), in composition order:"]
    rows = [(p, pkg or "<root>", parent) for p, pkg, parent in defaults_list(command, overrides)]
    width = [max(len(r[i]) for r in rows) for i in range(2)]
    lines += [f"  {p.ljust(width[0])}  {pkg.ljust(width[1])}  {parent}" for p, pkg, parent in rows]
    lines += ["", "Chosen options (group=option):"]
    lines += [f"  {group}={option}" for group, option in cfg.hydra.runtime.choices.items()
              if option is not None and not str(group).startswith("hydra")]
    lines += ["", f"The config itself: objm config show --command {command} {' '.join(overrides)}".rstrip()]
    out.print("\n".join(lines), highlight=False, markup=False, soft_wrap=True)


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
