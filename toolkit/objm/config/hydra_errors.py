"""Hydra's and OmegaConf's multi-line errors as objm's one-line ConfigError."""

from __future__ import annotations

import re
from typing import Any

from objm.errors import ConfigError
from objm.registry import unknown_message

__all__ = ["translate_hydra_error", "overridden_key", "unknown_key_error"]

_COULD_NOT_OVERRIDE = re.compile(r"Could not override '([^']+)'")


def overridden_key(exc: BaseException) -> str | None:
    """The key of Hydra's "Could not override 'KEY'" error (a key the config lacks), else None."""
    match = _COULD_NOT_OVERRIDE.search(str(exc))
    return match.group(1) if match else None


def _constructor_parameters(kind: str, name: str) -> set[str]:
    """The keyword parameters of a plugin's constructor (empty when it cannot be loaded)."""
    import inspect

    try:
        from objm.registry import default_registry

        cls = default_registry().load(kind, name)
        params = inspect.signature(cls).parameters.values()
    except Exception:  # noqa: BLE001 - an unloadable plugin: its config node still lists its keys
        return set()
    return {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def unknown_key_error(cfg: Any, key: str) -> ConfigError:
    """One line for an override of a key the composed config ``cfg`` lacks (``n_wya=8``).

    Names the closest keys (difflib) and, for a plugin's node (``matcher.powr=2``), every
    parameter of the chosen plugin: its config node's keys and its constructor's parameters.
    """
    import difflib

    from omegaconf import DictConfig, OmegaConf

    from objm.registry import KINDS

    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(cfg, parent) if parent else cfg
    if not isinstance(node, DictConfig):
        return ConfigError(f"unknown key {key!r}: {parent!r} is not a config node",
                           hint=f"to add a new key write +{key}=VALUE")
    keys = sorted(str(k) for k in node if not str(k).startswith("_"))
    plugin = node.get("_name_") if parent in KINDS else None
    if plugin:
        keys = sorted(set(keys) | _constructor_parameters(parent, str(plugin)))
    close = difflib.get_close_matches(leaf, keys, n=3, cutoff=0.6)
    prefix = f"{parent}." if parent else ""
    mean = f" (did you mean {' or '.join(prefix + c for c in close)}?)" if close else ""
    if plugin:
        return ConfigError(f"unknown key {key!r}: {parent} {str(plugin)!r} has no parameter {leaf!r}{mean}",
                           hint=f"its parameters are: {', '.join(keys) or '(none)'}")
    return ConfigError(f"unknown key {key!r}{mean}",
                       hint=f"see `objm config show` for every key; to add a new one write +{key}=VALUE")


def translate_hydra_error(exc: BaseException) -> ConfigError:
    """Hydra's / OmegaConf's multi-line error as one ConfigError line."""
    from hydra.errors import MissingConfigException, OverrideParseException

    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file:
        group, _, name = str(exc.missing_cfg_file).rpartition("/")
        if group and exc.options is not None:
            return ConfigError(unknown_message(group, name, sorted(exc.options)))
    if isinstance(exc, OverrideParseException):
        # Hydra's parser message often omits the override itself ("no viable alternative
        # at input '['"): name it, and keep the grammar link as the hint.
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        link = [line for line in lines if line.startswith("See https://")]
        detail = " ".join(line for line in lines if line not in link and line != "^")
        detail = detail.replace(f"Error parsing override '{exc.override}' ", "")
        return ConfigError(f"invalid override {exc.override!r}: {detail}",
                           hint=link[0][0].lower() + link[0][1:] if link else None)
    parts = [str(exc)]
    cause = exc.__cause__
    if cause is not None and str(cause) and str(cause) not in parts[0]:
        parts.append(str(cause))
    text = " ".join(" ".join(p.split()) for p in parts)
    # OmegaConf appends "full_key: ... object_type=..." context: keep the first sentence block.
    text = text.split("    full_key:")[0].split(" full_key:")[0].strip()
    return ConfigError(text)
