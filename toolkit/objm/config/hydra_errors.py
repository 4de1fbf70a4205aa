"""Hydra's and OmegaConf's multi-line errors as objm's one-line ConfigError."""

from __future__ import annotations

from objm.errors import ConfigError
from objm.registry import unknown_message

__all__ = ["translate_hydra_error"]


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
