"""Hydra plugins that let entry-point-only objm plugins be config options.

:class:`EntryPointConfigSource` serves ``<kind>/<name>`` for every installed plugin
from its constructor keyword defaults, so ``matcher=<name>`` and ``matcher.<param>=…``
work for a plugin that ships no YAML; :class:`ObjmSearchPathPlugin` puts that source
in the search path after the YAML trees. Both classes are built on first use (they
need Hydra imported) and are importable by their qualified names, so launchers that
pickle Hydra's state into worker processes get the same classes back.
"""

from __future__ import annotations

from typing import Any

from omegaconf import OmegaConf

from objm.registry import KINDS, default_registry

__all__ = ["ENTRY_POINT_SCHEME", "TOP_LEVEL_KNOBS", "EntryPointConfigSource", "ObjmSearchPathPlugin",
           "register_with_hydra"]

#: The scheme of :class:`EntryPointConfigSource` in Hydra's config search path.
ENTRY_POINT_SCHEME = "objm-plugins"
#: Constructor parameters with these names default to the top-level knob of the same name.
TOP_LEVEL_KNOBS = ("n_way", "n_problems", "seed", "device")


def _yaml_safe(value: Any) -> Any:
    """A constructor default as a value OmegaConf can hold (tuples → lists, others → str)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_yaml_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _yaml_safe(v) for k, v in value.items()}
    return str(value)


def _make_entry_point_source() -> type:
    # Hydra's plugin base classes are imported here, not at module import, so that
    # `import objm` stays light.
    from hydra.core.object_type import ObjectType
    from hydra.plugins.config_source import ConfigLoadError, ConfigResult, ConfigSource

    class EntryPointConfigSource(ConfigSource):
        """Config options for plugins that ship only an entry point (no YAML).

        It sits last in the search path, so a shipped YAML always wins. Listing reads
        entry-point metadata only; loading an option imports that one plugin to read
        its constructor defaults.
        """

        def __init__(self, provider: str, path: str) -> None:
            super().__init__(provider=provider, path=path)

        @staticmethod
        def scheme() -> str:
            return ENTRY_POINT_SCHEME

        def available(self) -> bool:
            return True

        def _split(self, config_path: str) -> tuple[str, str]:
            path = config_path.strip("/")
            if path.endswith(".yaml"):
                path = path[: -len(".yaml")]
            kind, _, name = path.partition("/")
            return kind, name

        def is_group(self, config_path: str) -> bool:
            kind, name = self._split(config_path)
            return (kind in KINDS and not name) or config_path.strip("/") == ""

        def is_config(self, config_path: str) -> bool:
            kind, name = self._split(config_path)
            return kind in KINDS and "/" not in name and name in default_registry().names(kind)

        def load_config(self, config_path: str) -> ConfigResult:
            kind, name = self._split(config_path)
            if not self.is_config(config_path):
                raise ConfigLoadError(f"no {kind} plugin named {name!r}")
            import inspect

            registry = default_registry()
            defaults = registry.defaults(kind, name)
            # A parameter without a default must be set by the user: OmegaConf's "???"
            # makes a run that leaves it unset fail, instead of passing None.
            params = inspect.signature(registry.load(kind, name)).parameters
            node: dict[str, Any] = {"_name_": name}
            for key, value in defaults.items():
                if key in TOP_LEVEL_KNOBS:
                    node[key] = f"${{{key}}}"
                elif params[key].default is inspect.Parameter.empty:
                    node[key] = "???"
                else:
                    node[key] = _yaml_safe(value)
            return ConfigResult(
                config=OmegaConf.create(node),
                path=f"{self.scheme()}://{self.path}",
                provider=self.provider,
                header={"package": None},
            )

        def list(self, config_path: str, results_filter: Any) -> list[str]:
            kind, name = self._split(config_path)
            if not kind:  # the root: every plugin kind is a group
                return [] if results_filter == ObjectType.CONFIG else sorted(KINDS)
            if kind not in KINDS or name or results_filter == ObjectType.GROUP:
                return []
            return sorted(default_registry().names(kind))

    return EntryPointConfigSource


_SOURCE_CLASS: type | None = None


def __getattr__(name: str) -> Any:  # lazy: the plugin classes need Hydra imported
    if name == "EntryPointConfigSource":
        return _entry_point_source_class()
    if name == "ObjmSearchPathPlugin":
        return _search_path_plugin_class()
    raise AttributeError(name)


def _entry_point_source_class() -> type:
    global _SOURCE_CLASS
    if _SOURCE_CLASS is None:
        _SOURCE_CLASS = _make_entry_point_source()
        # Make the class importable by its qualified name (pickling for launchers).
        _SOURCE_CLASS.__module__ = __name__
        _SOURCE_CLASS.__qualname__ = "EntryPointConfigSource"
    return _SOURCE_CLASS


def _make_search_path_plugin() -> type:
    from hydra.plugins.search_path_plugin import SearchPathPlugin

    class ObjmSearchPathPlugin(SearchPathPlugin):
        """Puts the entry-point source in every objm search path, after the YAML trees."""

        def manipulate_search_path(self, search_path: Any) -> None:
            search_path.append(provider="objm-entry-points", path=f"{ENTRY_POINT_SCHEME}://")

    return ObjmSearchPathPlugin


_SEARCH_PATH_PLUGIN: type | None = None


def _search_path_plugin_class() -> type:
    global _SEARCH_PATH_PLUGIN
    if _SEARCH_PATH_PLUGIN is None:
        _SEARCH_PATH_PLUGIN = _make_search_path_plugin()
        # Importable by its qualified name, like the config source: launchers pickle Hydra's
        # plugin registry into their workers, and a worker must get this same class back
        # (by reference), so registering it there again does not add a second one.
        _SEARCH_PATH_PLUGIN.__module__ = __name__
        _SEARCH_PATH_PLUGIN.__qualname__ = "ObjmSearchPathPlugin"
    return _SEARCH_PATH_PLUGIN


def register_with_hydra() -> None:
    """Register objm's config source and search-path plugin with Hydra (idempotent).

    Done explicitly, not through the ``hydra_plugins`` namespace, so that it costs
    nothing until a command composes a config. The search path is deep-copied by
    Hydra when ``hydra.searchpath`` is overridden, so the source survives that too.
    """
    from hydra.core.plugins import Plugins

    plugins = Plugins.instance()
    plugins.register(_entry_point_source_class())  # also registers its scheme
    plugins.register(_search_path_plugin_class())  # the same class each time: Hydra keeps it once
