"""Building a plugin from the config group node that selects it (``matcher: {_name_: …, …}``)."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from objm.config.compose import plugin_config, plugin_name
from objm.errors import ConfigError

__all__ = ["build_plugin"]


def build_plugin(kind: str, node: DictConfig) -> Any:
    """Construct the plugin a config group node selects.

    Args:
        kind: plugin kind (``matcher``, ``dataset``, …).
        node: its config node; ``_name_`` names the plugin, the rest are keyword arguments.

    Raises:
        ConfigError: a value does not fit the constructor's parameter types (one line
            naming the plugin, the parameter, the expected type and the value).
        PluginError: the constructor rejected its config with a TypeError/ValueError.
    """
    from objm.registry import build_plugin_checked
    from objm.weights.network import requested_by

    try:
        kwargs = plugin_config(node)
    except Exception as exc:  # unresolvable interpolation and similar
        raise ConfigError(f"invalid {kind} config: {' '.join(str(exc).split())}") from exc
    name = plugin_name(node, kind)
    with requested_by(f"{kind} {name}"):  # named in "contacting HOST to fetch the weights … for matcher X"
        return build_plugin_checked(kind, name, **kwargs)
