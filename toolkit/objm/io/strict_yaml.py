"""YAML that refuses to guess: duplicate keys are an error, never "last one wins".

PyYAML's ``safe_load`` keeps the last of two equal keys silently, so a copy-pasted
``objects.yaml`` entry changes a dataset's ground truth without a word. Every YAML file
objm reads from a user (datasets, catalogues, prompt files, calibration files, run
directories) goes through :func:`load_yaml` / :func:`load_yaml_text`, which raise
:class:`~objm.errors.ObjmError` naming the file, the key and both line numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from objm.errors import DataError, ObjmError

__all__ = ["DuplicateKey", "DuplicateKeyError", "StrictSafeLoader", "load_yaml", "load_yaml_text"]


class DuplicateKeyError(DataError):
    """A mapping in a YAML file names the same key twice."""


class StrictSafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that raises on duplicate mapping keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue  # SafeLoader reports unhashable keys itself
                line = key_node.start_mark.line + 1
                if key in seen:
                    raise DuplicateKey(key, seen[key], line)
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


class DuplicateKey(Exception):
    """What :class:`StrictSafeLoader` raises: the repeated key and both lines (not yet the file)."""

    def __init__(self, key: Any, first: int, second: int) -> None:
        super().__init__(key, first, second)
        self.key, self.first, self.second = key, first, second

    def error(self, source: str) -> DuplicateKeyError:
        """The one-line error for a user, naming ``source``."""
        return DuplicateKeyError(f"{source}: duplicate key {self.key!r} (lines {self.first} and {self.second}); "
                                 "keep one of them")


def load_yaml_text(text: str, source: str = "<string>") -> Any:
    """Parse YAML text, rejecting duplicate keys.

    Args:
        text: the YAML document.
        source: what to call it in an error (a path or a description).

    Raises:
        DuplicateKeyError: a mapping repeats a key (message names source, key, lines).
        ObjmError: the text is not valid YAML.
    """
    try:
        return yaml.load(text, Loader=StrictSafeLoader)  # noqa: S506 - a SafeLoader subclass
    except DuplicateKey as dup:
        raise dup.error(source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise DataError(f"{source}:{where} is not valid YAML: {problem}") from None


def load_yaml(path: str | os.PathLike) -> Any:
    """Read and parse a YAML file, rejecting duplicate keys (see :func:`load_yaml_text`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not UTF-8 text; save it as UTF-8 YAML") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    return load_yaml_text(text, str(path))
