"""Plugin registry: entry-point discovery (metadata only) and lazy loading.

Finding plugins reads installed distributions' entry-point metadata and imports
nothing, so ``objm --help`` never pays for torch. A plugin's module is imported only
when the plugin is used. Built-in plugins register through the same groups as
third-party ones (see ``[project.entry-points."objm.*"]`` in objm's pyproject).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from typing import Any, Iterable

from objm.errors import DuplicatePluginError, PluginLoadError, UnknownPluginError

__all__ = [
    "KINDS",
    "PluginInfo",
    "Registry",
    "default_registry",
    "list_plugins",
    "load_plugin",
    "create_plugin",
    "build_plugin_checked",
    "create_matcher",
    "plugin_defaults",
]

#: Plugin kind → entry-point group. The kind is also the Hydra config group name.
KINDS: dict[str, str] = {
    "dataset": "objm.datasets",
    "segmenter": "objm.segmenters",
    "extractor": "objm.extractors",
    "prompts": "objm.prompts",
    "matcher": "objm.matchers",
    "assigner": "objm.assigners",
    "robot": "objm.robots",
}


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin, as its distribution's metadata declares it.

    Attributes:
        kind: plugin kind (a key of :data:`KINDS`).
        name: entry-point name = config file name = command-line choice.
        value: ``"module:attr"`` the entry point names.
        distribution: name of the distribution that registers it.
        version: that distribution's version.
    """

    kind: str
    name: str
    value: str
    distribution: str
    version: str

    @property
    def group(self) -> str:
        return KINDS[self.kind]

    @property
    def module(self) -> str:
        return self.value.partition(":")[0].strip()

    @property
    def origin(self) -> str:
        """``distribution==version``, as tables and error messages show it."""
        return f"{self.distribution}=={self.version}"


def _check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise UnknownPluginError(
            f"unknown plugin kind {kind!r}", hint=f"kinds are: {', '.join(KINDS)}"
        )
    return kind


def _installed_plugins() -> list[PluginInfo]:
    """Every objm entry point of every installed distribution (metadata only).

    One pass over the installed distributions for every group (``entry_points(group=...)``
    walks them all each time), and each distribution's metadata read once, not once an
    entry point: a warm ``objm run`` spent a fifth of a second here.
    """
    installed = metadata.entry_points()  # every distribution's entry points, read once
    origins: dict[int, tuple[str, str]] = {}
    found: set[PluginInfo] = set()
    for kind, group in KINDS.items():
        for ep in installed.select(group=group):
            dist = getattr(ep, "dist", None)
            if dist is None:
                origin = ("unknown", "unknown")
            elif id(dist) in origins:
                origin = origins[id(dist)]
            else:
                origin = origins[id(dist)] = (dist.metadata["Name"], dist.version)
            found.add(PluginInfo(kind=kind, name=ep.name, value=ep.value, distribution=origin[0], version=origin[1]))
    return sorted(found, key=lambda p: (p.kind, p.name, p.distribution))


class Registry:
    """A set of plugins: by default the installed ones; tests pass fake ones.

    Args:
        plugins: explicit plugin records (skips metadata discovery).
    """

    def __init__(self, plugins: Iterable[PluginInfo] | None = None) -> None:
        self._plugins = sorted(plugins, key=lambda p: (p.kind, p.name, p.distribution)) if plugins is not None else None
        self._loaded: dict[tuple[str, str], Any] = {}

    @property
    def plugins(self) -> list[PluginInfo]:
        """All plugin records, sorted by kind, name and distribution."""
        if self._plugins is None:
            self._plugins = _installed_plugins()
        return self._plugins

    def names(self, kind: str) -> list[str]:
        """Sorted, distinct plugin names of one kind."""
        _check_kind(kind)
        return sorted({p.name for p in self.plugins if p.kind == kind})

    def infos(self, kind: str | None = None) -> list[PluginInfo]:
        """Plugin records, of one kind or all."""
        if kind is not None:
            _check_kind(kind)
        return [p for p in self.plugins if kind is None or p.kind == kind]

    def info(self, kind: str, name: str) -> PluginInfo:
        """The record of one plugin.

        Raises:
            UnknownPluginError: no such plugin; the message lists close names and all names.
            DuplicatePluginError: two distributions claim the name.
        """
        _check_kind(kind)
        claims = [p for p in self.plugins if p.kind == kind and p.name == name]
        if not claims:
            raise UnknownPluginError(unknown_message(kind, name, self.names(kind)))
        if len({p.distribution for p in claims}) > 1:
            owners = " and ".join(f"{p.origin} ({p.value})" for p in claims)
            raise DuplicatePluginError(
                f"{kind} plugin {name!r} is registered by more than one distribution: {owners}",
                hint="uninstall one of them, or ask its author to rename the entry point",
            )
        return claims[0]

    def load(self, kind: str, name: str) -> Any:
        """Import a plugin and return its class (cached).

        Raises:
            PluginLoadError: the module or attribute cannot be imported; names the
                distribution and wraps the cause.
        """
        key = (kind, name)
        if key not in self._loaded:
            info = self.info(kind, name)
            module_name, _, attr = info.value.partition(":")
            try:
                obj: Any = importlib.import_module(module_name.strip())
                for part in attr.strip().split(".") if attr.strip() else []:
                    obj = getattr(obj, part)
            except Exception as exc:  # any failure inside third-party code is the plugin's
                raise PluginLoadError(
                    f"{kind} plugin {name!r} from {info.origin} failed to load "
                    f"({info.value}): {type(exc).__name__}: {exc}",
                    hint=f"reinstall or fix the package {info.distribution!r}",
                ) from exc
            self._loaded[key] = obj
        return self._loaded[key]

    def check(self, kind: str | None = None) -> list[tuple[PluginInfo, str | None]]:
        """Import every plugin; return each record with its error message (None = ok)."""
        results: list[tuple[PluginInfo, str | None]] = []
        for p in self.infos(kind):
            try:
                self.info(p.kind, p.name)
                self.load(p.kind, p.name)
                results.append((p, None))
            except (PluginLoadError, DuplicatePluginError) as exc:
                results.append((p, str(exc)))
        return results

    def create(self, kind: str, name: str, /, **config: Any) -> Any:
        """Construct a plugin with its config as keyword arguments.

        Keys starting with ``_`` (``_name_``) are config metadata and are not passed.
        """
        cls = self.load(kind, name)
        kwargs = {k: v for k, v in config.items() if not str(k).startswith("_")}
        try:
            signature = inspect.signature(cls)
        except (TypeError, ValueError):
            signature = None
        if signature is not None and not any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()
        ):
            accepted = set(signature.parameters)
            unknown = sorted(set(kwargs) - accepted)
            if unknown:
                from objm.errors import ConfigError

                raise ConfigError(
                    f"{kind} {name!r} has no parameter(s) {', '.join(unknown)}",
                    hint=f"its parameters are: {', '.join(sorted(accepted)) or '(none)'}",
                )
        return cls(**kwargs)

    def build(self, kind: str, name: str, /, **config: Any) -> Any:
        """Construct a plugin from user config: values checked against its signature first.

        Unlike :meth:`create` (for code that passes its own objects), a value whose type does
        not fit the constructor's annotation (or default) is refused before construction, and
        a ``TypeError``/``ValueError`` the constructor raises becomes one line naming the
        plugin (and the parameter, when its name is in the message).

        Raises:
            ConfigError: an unknown parameter or a value of the wrong type (exit code 2).
            PluginError: the constructor failed on the values (exit code 2).
        """
        from objm.errors import ObjmError, PluginError
        from objm.plugin_args import check_arguments

        cls = self.load(kind, name)
        kwargs = {k: v for k, v in config.items() if not str(k).startswith("_")}
        check_arguments(kind, name, cls, kwargs)
        try:
            return self.create(kind, name, **config)
        except ObjmError:
            raise
        except (TypeError, ValueError) as exc:
            text = " ".join(str(exc).split())[:300]
            named = [k for k in kwargs if k in text]
            where = f" ({', '.join(f'{kind}.{k}={kwargs[k]!r}' for k in named)})" if named else ""
            raise PluginError(f"{kind} {name!r} cannot be built from its config{where}: "
                              f"{type(exc).__name__}: {text}",
                              hint=f"check the {kind}.* values (objm config show {kind}={name})") from None

    def defaults(self, kind: str, name: str) -> dict[str, Any]:
        """A plugin's constructor keyword defaults: its config when it ships no YAML.

        Parameters without a default are returned as None (``???``-like: the user
        must set them); ``*args``/``**kwargs`` are skipped.
        """
        cls = self.load(kind, name)
        out: dict[str, Any] = {}
        for p in inspect.signature(cls).parameters.values():
            if p.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD):
                continue
            out[p.name] = None if p.default is inspect.Parameter.empty else p.default
        return out


def unknown_message(kind: str, name: str, available: list[str]) -> str:
    """One line: the unknown name, the closest names and all available names."""
    close = difflib.get_close_matches(name, available, n=3, cutoff=0.5)
    msg = f"unknown {kind} {name!r}"
    if close:
        msg += f"; did you mean {' or '.join(repr(c) for c in close)}?"
    return msg + f" Available: {', '.join(available) if available else '(none installed)'}"


@lru_cache(maxsize=1)
def default_registry() -> Registry:
    """The registry of installed plugins (discovered once per process)."""
    return Registry()


def list_plugins(kind: str | None = None) -> list[str] | dict[str, list[str]]:
    """Names of installed plugins: of one kind, or a dict of every kind."""
    reg = default_registry()
    if kind is not None:
        return reg.names(kind)
    return {k: reg.names(k) for k in KINDS}


def load_plugin(kind: str, name: str) -> Any:
    """Import an installed plugin and return its class."""
    return default_registry().load(kind, name)


def create_plugin(kind: str, name: str, /, **config: Any) -> Any:
    """Construct an installed plugin with its config as keyword arguments."""
    return default_registry().create(kind, name, **config)


def build_plugin_checked(kind: str, name: str, /, **config: Any) -> Any:
    """Construct an installed plugin from user config (see :meth:`Registry.build`)."""
    return default_registry().build(kind, name, **config)


def create_matcher(name: str, /, **config: Any) -> Any:
    """Construct an installed matcher, e.g. ``create_matcher("colour_hist", hue_bins=16)``."""
    return create_plugin("matcher", name, **config)


def plugin_defaults(kind: str, name: str) -> dict[str, Any]:
    """An installed plugin's constructor keyword defaults."""
    return default_registry().defaults(kind, name)
