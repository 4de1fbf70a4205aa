"""The bridge between objm's commands and Hydra (hydra-core 1.3, ``version_base="1.3"``).

Typer owns the command tree; Hydra owns configuration. This module:

* composes configs from the shipped tree (``conf/``) plus every installed plugin that
  ships no YAML (served by :mod:`objm.config.hydra_plugins`), so ``matcher=<name>`` and
  ``matcher.<param>=…`` work for entry-point-only plugins;
* runs a command's task function through Hydra's run / multirun machinery (sweeper,
  launcher, one directory per job);
* turns Hydra's and OmegaConf's multi-line errors into one clear line.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

from omegaconf import DictConfig, OmegaConf

from objm.errors import ConfigError, OutputError
from objm.config.hydra_plugins import ENTRY_POINT_SCHEME, TOP_LEVEL_KNOBS, register_with_hydra
from objm.config.hydra_errors import translate_hydra_error
from objm.config.paths import check_paths, fill_in_paths
from objm.paths import config_dir
from objm.registry import KINDS, unknown_message

__all__ = [
    "ENTRY_POINT_SCHEME",
    "TOP_LEVEL_KNOBS",
    "EntryPointConfigSource",
    "hydra_context",
    "compose",
    "composition_error",
    "defaults_list",
    "launch",
    "group_options",
    "option_config",
    "plugin_name",
    "plugin_config",
    "translate_hydra_error",
]

def __getattr__(name: str) -> Any:  # the Hydra plugin classes live in objm.config.hydra_plugins
    if name in ("EntryPointConfigSource", "ObjmSearchPathPlugin"):
        from objm.config import hydra_plugins as hydra_sources

        return getattr(hydra_sources, name)
    raise AttributeError(name)


@contextmanager
def hydra_context(job_name: str = "objm") -> Iterator[Any]:
    """Initialise Hydra on objm's config tree plus the entry-point source.

    Args:
        job_name: Hydra's ``hydra.job.name`` (objm uses the command's name).

    Yields:
        The ``hydra._internal.hydra.Hydra`` object (its ``run``/``multirun``/``compose_config``).
    """
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_with_hydra()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir()), job_name=job_name, version_base="1.3"):
        hydra = GlobalHydra.instance().hydra
        assert hydra is not None
        try:
            yield hydra
        finally:
            GlobalHydra.instance().clear()


def compose(config_name: str, overrides: list[str] | None = None, *, job_name: str = "objm",
            with_hydra: bool = False) -> DictConfig:
    """Compose a config the way the command ``config_name`` would.

    Args:
        config_name: the primary config (``run`` for ``objm run``).
        overrides: Hydra overrides, e.g. ``["matcher=colour_hist", "n_way=20"]``.
        job_name: ``hydra.job.name``.
        with_hydra: keep the ``hydra`` node (run directory, choices).

    Returns:
        The composed, unresolved config.

    Raises:
        ConfigError: an unknown option or an invalid override, in one line.
    """
    from hydra.types import RunMode

    overrides = list(overrides or [])
    with hydra_context(job_name) as hydra:
        validate_group_choices(hydra, config_name, overrides)
        try:
            cfg = hydra.compose_config(config_name, overrides, run_mode=RunMode.RUN, with_log_configuration=False)
        except Exception as exc:
            raise composition_error(hydra, config_name, overrides, exc) from exc
    if not with_hydra:
        cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    return cfg


def composition_error(hydra: Any, config_name: str, overrides: list[str], exc: BaseException) -> ConfigError:
    """Hydra's composition error as one line; an override of a key the config lacks
    (``n_wya=8``, ``matcher.powr=2``) names the closest keys and the plugin's parameters."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.types import RunMode

    from objm.config.hydra_errors import overridden_key, unknown_key_error

    key = overridden_key(exc)
    if key is None:
        return translate_hydra_error(exc)
    try:  # compose again without that key's overrides, to see the keys it could have meant
        parsed = OverridesParser.create().parse_overrides(overrides)
        rest = [ov.input_line for ov in parsed if ov.key_or_group != key]
        cfg = hydra.compose_config(config_name, rest, run_mode=RunMode.RUN, with_log_configuration=False)
    except Exception:  # noqa: BLE001 - another override is wrong too: Hydra's message for this one
        return translate_hydra_error(exc)
    return unknown_key_error(cfg, key)


def defaults_list(config_name: str, overrides: list[str] | None = None) -> list[tuple[str, str, str]]:
    """The defaults list a composition uses: ``(config_path, package, parent)`` per config, in order."""
    from hydra.types import RunMode

    overrides = list(overrides or [])
    with hydra_context(config_name) as hydra:
        validate_group_choices(hydra, config_name, overrides)
        try:
            found = hydra.config_loader.compute_defaults_list(config_name=config_name, overrides=overrides,
                                                              run_mode=RunMode.RUN)
        except Exception as exc:
            raise translate_hydra_error(exc) from exc
    return [(d.config_path or "", d.package or "", d.parent or "") for d in found.defaults]


def group_options(group: str) -> list[str]:
    """Every option of a config group: shipped YAMLs and entry-point-only plugins."""
    from hydra.core.object_type import ObjectType

    with hydra_context() as hydra:
        return sorted(set(hydra.config_loader.get_group_options(group, results_filter=ObjectType.CONFIG)))


def option_config(group: str, option: str) -> DictConfig:
    """One option of a group composed alone, its defaults list applied (unresolved).

    The shipped YAML of a model-backed plugin holds only its own keys; the shared ones
    come from ``conf/_model_options/`` through its defaults list, so read an option this
    way, never as a raw file.

    Raises:
        ConfigError: no such option (one line, the closest ones named).
    """
    from hydra.types import RunMode

    with hydra_context() as hydra:
        try:
            cfg = hydra.compose_config(None, [f"+{group}={option}"], run_mode=RunMode.RUN,
                                       with_log_configuration=False)
        except Exception as exc:
            raise translate_hydra_error(exc) from exc
    node = OmegaConf.select(cfg, group.replace("/", "."))
    assert isinstance(node, DictConfig)
    return node


def list_groups() -> dict[str, list[str]]:
    """Every config group (nested ones as ``a/b``) and its options, excluding Hydra's own."""
    from hydra.core.object_type import ObjectType

    out: dict[str, list[str]] = {}
    with hydra_context() as hydra:
        loader = hydra.config_loader

        def walk(prefix: str) -> None:
            for name in loader.list_groups(prefix):
                group = f"{prefix}/{name}" if prefix else name
                if group == "hydra":  # not listed itself, but its launchers are (basic, joblib, submitit)
                    walk(group)
                    continue
                if group.startswith("hydra/") and not group.startswith("hydra/launcher"):
                    continue
                if name.startswith("_"):  # shared pieces of options (conf/_model_options/), not choices
                    continue
                opts = loader.get_group_options(group, results_filter=ObjectType.CONFIG)
                if opts:
                    out[group] = sorted(set(opts))
                walk(group)

        walk("")
    for kind in KINDS:  # plugin kinds exist as groups even with no option installed
        out.setdefault(kind, [])
    return dict(sorted(out.items()))


def validate_group_choices(hydra: Any, config_name: str, overrides: list[str]) -> None:
    """Reject ``group=option`` overrides naming an option that does not exist.

    Hydra's own message spans several lines and lists nothing close; this one names
    the closest options. Sweeps (``matcher=a,b``) check every value.
    """
    from hydra.core.object_type import ObjectType
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as exc:
        raise translate_hydra_error(exc) from exc
    loader = hydra.config_loader
    for ov in parsed:
        group = ov.key_or_group
        if ov.package or ov.is_delete() or not loader.repository.group_exists(group):
            continue
        options = sorted(set(loader.get_group_options(group, results_filter=ObjectType.CONFIG)))
        if ov.is_sweep_override():
            values = [str(v) for v in ov.sweep_string_iterator()]
        else:
            value = ov.value()
            if isinstance(value, list):  # a list of options (multi-select groups): Hydra checks it
                continue
            if not isinstance(value, str):
                # Hydra's own message ("Config group override must be a string or a list.
                # Got NoneType") does not say which override it means.
                if not group:
                    raise ConfigError(f"invalid override {ov.input_line!r}: no key before '='",
                                      hint="write key=value, e.g. n_way=8")
                shown = "null" if value is None else repr(value)
                raise ConfigError(f"invalid override {ov.input_line!r}: {group} takes an option name, not {shown} "
                                  f"(to leave the group out use ~{group})",
                                  hint=f"options are: {', '.join(options) if options else '(none)'}")
            values = [value]
        for value in values:
            if value not in options:
                kind = group if group in KINDS else f"{group} option"
                raise ConfigError(unknown_message(kind, value, options))


def plugin_name(node: DictConfig | dict, kind: str) -> str:
    """The plugin a config group node selects (its ``_name_``)."""
    name = node.get("_name_") if node is not None else None
    if not name:
        raise ConfigError(f"the {kind} config has no '_name_' naming its plugin",
                          hint=f"add '_name_: <plugin>' to conf/{kind}/<option>.yaml")
    return str(name)


def plugin_config(node: DictConfig) -> dict[str, Any]:
    """A group node as plain constructor keyword arguments (resolved, ``_…`` keys dropped).

    Raises:
        ConfigError: a required value (``???``) is unset; names its key.
    """
    from omegaconf.errors import MissingMandatoryValue

    try:
        # throw_on_missing: a "???" must never reach a constructor as the string "???".
        data = OmegaConf.to_container(node, resolve=True, throw_on_missing=True)
    except MissingMandatoryValue as exc:
        key = exc.full_key or "a required value"
        raise ConfigError(f"{key} is required and has no value", hint=f"set it, e.g. {key}=VALUE") from exc
    assert isinstance(data, dict)
    return {k: v for k, v in data.items() if not str(k).startswith("_")}


def check_writable(path: str | os.PathLike) -> Path:
    """Create the output directory ``path`` and prove it writable, before any work.

    Returns:
        The directory's absolute path.

    Raises:
        OutputError: it cannot be created or written, naming the directory and the fix.
    """
    p = Path(path).expanduser().absolute()
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".objm-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(
            f"cannot write the output directory {p}: {exc.strerror or exc}",
            hint="choose another with hydra.run.dir=DIR (or hydra.sweep.dir=DIR for -m)",
        ) from exc
    return p


class JobFailure:
    """What a task returns when it failed with an objm error: the sweep goes on.

    Hydra's basic launcher would otherwise stop a sweep at the first failed job and
    print a multi-line report; objm logs the one-line error in the job's directory,
    shows it in the sweep table, and exits non-zero at the end.
    """

    def __init__(self, error: BaseException) -> None:
        self.error = error
        self.exit_code = getattr(error, "exit_code", 1)

    def __repr__(self) -> str:
        return f"JobFailure({self.error})"

    def __getitem__(self, key: str) -> Any:  # a failed job has no metrics
        raise KeyError(key)


def guarded(task: Callable[[DictConfig], Any]) -> Callable[[DictConfig], Any]:
    """Wrap a task so that an :class:`ObjmError` becomes a :class:`JobFailure` return value."""
    import functools
    import logging

    from objm.errors import ObjmError

    @functools.wraps(task)
    def wrapper(cfg: DictConfig) -> Any:
        from omegaconf.errors import OmegaConfBaseException

        # Process-based launchers run this in a worker (joblib's loky processes, a submitit
        # job unpickled on a SLURM node) that starts from Hydra's pickled singletons, not from
        # objm's CLI. Registering again (idempotent) makes sure the entry-point config source
        # and search-path plugin are there for anything the task composes.
        register_with_hydra()
        try:
            try:
                return task(fill_in_paths(cfg))
            except OmegaConfBaseException as exc:
                # A task reading a key the config lacks (e.g. after `~matcher`) is a config
                # error: one line, and no "Error executing job" report from Hydra.
                raise translate_hydra_error(exc) from exc
        except ObjmError as exc:
            from hydra.core.hydra_config import HydraConfig
            from hydra.types import RunMode

            if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
                # In a sweep the CLI only sees the table at the end: report the job now.
                logging.getLogger("objm").error("job failed: %s", exc)
            return JobFailure(exc)

    return wrapper


def _run_composed(hydra: Any, config_name: str, cfg: DictConfig, task_function: Callable[[DictConfig], Any]) -> Any:
    """``Hydra.run`` on the config :func:`launch` composed and checked already.

    ``Hydra.run`` composes the config again from the same overrides (the same config: a
    fifth of a second, a tenth of a warm run); this is the rest of it, step for step: Hydra's
    logging, the run mode, the callbacks around :func:`hydra.core.utils.run_job` (which makes
    the run directory, writes ``.hydra/`` and runs the task in it).
    """
    from hydra._internal.callbacks import Callbacks
    from hydra.core.utils import configure_log, run_job
    from hydra.types import HydraContext, RunMode
    from omegaconf import read_write

    configure_log(cfg.hydra.hydra_logging, cfg.hydra.verbose)
    if cfg.hydra.mode is None:
        with read_write(cfg.hydra):
            cfg.hydra.mode = RunMode.RUN
    callbacks = Callbacks(cfg)
    callbacks.on_run_start(config=cfg, config_name=config_name)
    ret = run_job(hydra_context=HydraContext(config_loader=hydra.config_loader, callbacks=callbacks),
                  task_function=task_function, config=cfg, job_dir_key="hydra.run.dir", job_subdir_key=None,
                  configure_logging=True)
    callbacks.on_run_end(config=cfg, config_name=config_name, job_return=ret)
    _ = ret.return_value  # a failed job raises here, as in Hydra.run
    return ret


def launch(config_name: str, task: Callable[[DictConfig], Any], overrides: list[str], *,
           multirun: bool = False, job_name: str | None = None) -> Any:
    """Run ``task`` on the composed config through Hydra (run or multirun).

    Overrides are validated, and the output directory checked, before any work.

    Args:
        config_name: primary config (the command's name).
        task: the task function; it receives the job's config.
        overrides: Hydra overrides from the command line.
        multirun: sweep comma lists / ranges through Hydra's sweeper and launcher.
        job_name: ``hydra.job.name`` (default: ``config_name``).

    Returns:
        The task's return value (run), or a list of ``JobReturn`` (multirun).
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    with hydra_context(job_name or config_name) as hydra:
        validate_group_choices(hydra, config_name, overrides)
        try:
            cfg = hydra.compose_config(
                config_name, overrides, run_mode=RunMode.MULTIRUN if multirun else RunMode.RUN,
                with_log_configuration=False,
            )
            HydraConfig.instance().set_config(cfg)
            out_dir = cfg.hydra.sweep.dir if multirun else cfg.hydra.run.dir
        except Exception as exc:
            raise composition_error(hydra, config_name, overrides, exc) from exc
        check_paths(cfg)
        if not multirun:  # a user's own folder is refused before Hydra writes .hydra/ into it
            from objm.runs.rundir import refuse_foreign_dir

            refuse_foreign_dir(out_dir)
        check_writable(out_dir)
        try:
            if multirun:
                return hydra.multirun(config_name=config_name, task_function=guarded(task), overrides=overrides)
            ret = _run_composed(hydra, config_name, cfg, guarded(task))
        except Exception as exc:
            from hydra.errors import HydraException
            from omegaconf.errors import OmegaConfBaseException

            if isinstance(exc, (HydraException, OmegaConfBaseException)):
                raise translate_hydra_error(exc) from exc
            raise
        value = ret.return_value
        if isinstance(value, JobFailure):
            raise value.error
        return value
