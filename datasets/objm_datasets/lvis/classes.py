"""LVIS splits and class lists: the shipped 40 graspable classes, or a list from config."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from objm.errors import ConfigError
from objm.io.strict_yaml import load_yaml, load_yaml_text

__all__ = ["SPLITS", "default_classes", "read_class_list"]

SPLITS = ("train", "val")


def default_classes() -> list[str]:
    """The shipped class list (``classes`` of ``conf/dataset/lvis.yaml``: the 40 graspable classes)."""
    from objm.paths import config_dir

    return [str(c) for c in load_yaml(config_dir() / "dataset" / "lvis.yaml")["classes"]]


def read_class_list(value: str | os.PathLike | Sequence[str] | None) -> list[str]:
    """A class list from config: None (the default list), a list of names, or a file of names.

    Args:
        value: None; a list of exact LVIS names; or the path of a YAML list / a text file with
            one name per line (``#`` starts a comment).

    Returns:
        The names.

    Raises:
        ConfigError: on an empty list, a non-string entry or an unreadable file.
    """
    if value is None:
        return default_classes()
    if isinstance(value, (str, os.PathLike)):
        path = Path(value).expanduser()
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"dataset.classes: cannot read class list file {path} ({exc.strerror or exc})") from None
        if path.suffix in (".yaml", ".yml"):
            loaded = load_yaml_text(text, str(path))  # duplicate keys are an error
            names = loaded.get("classes") if isinstance(loaded, dict) else loaded
        else:
            names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
            names = [n for n in names if n]
        if not isinstance(names, list):
            raise ConfigError(f"dataset.classes: {path} holds no list of class names")
        value = names
    names = list(value)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"dataset.classes must be a non-empty list of LVIS category names, got {value!r}")
    return names
