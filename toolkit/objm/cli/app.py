"""The Typer application and its one-line error handling."""

from __future__ import annotations

import sys
from functools import lru_cache
from importlib import metadata
from typing import Any

import click
import typer
from typer.core import TyperGroup

from objm import __version__
from objm.errors import ObjmError, PluginLoadError

#: Entry-point group of command plugins: ``name = "module:register"``, where
#: ``register(app: typer.Typer)`` adds the command ``name`` to ``app`` (e.g. ``rearrange``
#: from ``objm_robots.cli``). Loaded only when the command is looked up.
COMMANDS_GROUP = "objm.commands"


def command_entry_points() -> dict[str, metadata.EntryPoint]:
    """The installed command plugins by name (first distribution wins on a duplicate name)."""
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=COMMANDS_GROUP):
        found.setdefault(ep.name, ep)
    return found


def _unavailable(name: str, ep: metadata.EntryPoint, exc: BaseException) -> click.Command:
    """A stand-in for a command plugin that fails to load: listed, and reported when run."""
    dist = getattr(getattr(ep, "dist", None), "name", None) or "?"
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
    message = f"command {name!r} ({ep.value}, from distribution {dist}) cannot be loaded: {reason}"

    def run(**_: Any) -> None:
        raise PluginLoadError(message, hint=f"reinstall {dist}, or uninstall it to drop the command")

    return click.Command(name, callback=run, help=f"(unavailable) {message}", short_help="(unavailable: see --help)",
                         context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                                           "help_option_names": []},
                         params=[click.Argument(["args"], nargs=-1, type=click.UNPROCESSED)])


@lru_cache(maxsize=None)
def _plugin_command(name: str, value: str) -> click.Command:
    ep = command_entry_points()[name]
    try:
        register = ep.load()
        sub = typer.Typer(rich_markup_mode="rich", add_completion=False, pretty_exceptions_show_locals=False)
        register(sub)
        command = typer.main.get_group(sub).commands.get(name)
        if command is None:
            raise LookupError(f"{value} registered no command named {name!r}")
        return command
    except Exception as exc:  # a broken plugin must not break the CLI
        return _unavailable(name, ep, exc)


class _Listed(click.Command):
    """A command plugin as ``objm --help`` lists it: from entry-point metadata, nothing imported."""


#: One-line summaries of the command plugins objm itself ships (listed without importing them).
BUILTIN_SUMMARIES = {
    "rearrange": "Simulated rearrangement (the paper's Table III): segment, match, pick and place with a Panda.",
}


def _listed(name: str, ep: metadata.EntryPoint) -> click.Command:
    dist = getattr(getattr(ep, "dist", None), "name", None) or "a plugin"
    summary = BUILTIN_SUMMARIES.get(name) if dist == "objm" else None
    text = summary or f"From {dist}: see objm {name} --help."
    return _Listed(name, help=text, short_help=text)


class _Commands(TyperGroup):
    """objm's commands: the built-in ones, then each ``objm.commands`` plugin.

    A plugin is listed from its entry point alone; its module is imported only when the
    command is resolved to run (or show its own help), and a plugin that fails to load
    becomes a command that reports the failure (exit 2) instead of breaking the CLI.
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        names = super().list_commands(ctx)
        return names + sorted(n for n in command_entry_points() if n not in names)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        command = super().get_command(ctx, cmd_name)  # a built-in command wins over a plugin
        if command is not None:
            return command
        ep = command_entry_points().get(cmd_name)
        return None if ep is None else _listed(cmd_name, ep)

    def _main_shell_completion(self, ctx_args: Any, prog_name: str, complete_var: str | None = None) -> None:
        # A completion request (_OBJM_COMPLETE=complete_bash …): objm's bash completion joins the
        # words bash splits at "=" (matcher=cl…), registered over the one Typer has just registered.
        from objm.cli.completion import register_shells

        register_shells()
        super()._main_shell_completion(ctx_args, prog_name, complete_var)

    def resolve_command(self, ctx: click.Context, args: list[str]) -> tuple[str | None, click.Command | None, list[str]]:
        name, command, rest = super().resolve_command(ctx, args)
        if isinstance(command, _Listed) and name is not None:
            command = _plugin_command(name, command_entry_points()[name].value)
        return name, command, rest


app = typer.Typer(
    name="objm",
    help="Semantically grounded object matching: benchmark, tune and deploy object matchers "
    "for robotic scene rearrangement (Goodwin et al., ICRA 2022).",
    no_args_is_help=True,
    # --install-completion / --show-completion (Typer's); overrides complete through objm.cli.completion.
    add_completion=True,
    pretty_exceptions_show_locals=False,
    rich_markup_mode="rich",
    cls=_Commands,
    # -h as --help everywhere: click's sub-command contexts inherit help_option_names.
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"objm {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print objm's version and exit."),
) -> None:
    """objm: semantically grounded object matching."""


def _register_commands() -> None:
    from objm.cli import config_cmd, data_cmd, models_cmd, plugins_cmd, report_cmd, run_cmd
    from objm.cli import classify_cmd, prompts_cmd

    run_cmd.register(app)
    classify_cmd.register(app)
    __import__("objm.cli.calibrate_cmd", fromlist=["register"]).register(app)  # `objm calibrate` (a fitted no-match)
    __import__("objm.cli.match_cmd", fromlist=["register"]).register(app)  # `objm match` (one goal/current pair)
    __import__("objm.cli.serve_cmd", fromlist=["register"]).register(app)  # `objm serve` (the matching service)
    # `rearrange` comes from the robots package through the objm.commands entry points (_Commands).
    report_cmd.register(app)
    __import__("objm.cli.runs_cmd", fromlist=["register"]).register(app)  # `objm runs` (past runs)
    app.add_typer(config_cmd.app, name="config")
    app.add_typer(plugins_cmd.app, name="plugins")
    app.add_typer(models_cmd.app, name="models")
    app.add_typer(data_cmd.app, name="data")
    app.add_typer(prompts_cmd.app, name="prompts")


_register_commands()


def report_error(exc: ObjmError) -> int:
    """Print an objm error as one line on stderr; return its exit code."""

    # Plain text: a message may contain [brackets] that rich would take for markup.
    sys.stderr.write(f"error: {exc}\n")
    sys.stderr.flush()
    return exc.exit_code


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the CLI, turning objm errors into one line and an exit code.

    Usage errors are Typer's own (printed by it, exit code 2); an :class:`ObjmError`
    raised by a command is printed as ``error: …`` without a traceback.
    """
    try:
        app(args=argv, prog_name="objm")  # standalone mode: ends in SystemExit
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except ObjmError as exc:
        return report_error(exc)
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return 0
