"""Checking a plugin's config values against its constructor's signature, before building it.

A config value of the wrong type (``matcher.power=abc`` for ``power: float``) would
otherwise reach the constructor and fail deep inside it with a traceback. Here every
value is compared with the parameter's annotation (``int``, ``float``, ``bool``, ``str``,
``X | None`` / ``Optional``, ``list``/``Sequence``/``tuple`` of those, ``dict``,
``Literal[…]``), or, for an unannotated parameter, with the type of its default
(``bool``, ``int``, ``float``, ``str``), and a mismatch is one line naming the plugin,
the parameter, the expected type and the value. Annotations objm cannot evaluate or
does not know (a class of the plugin's own, ``Any``) are not checked; ``None`` is left
to the constructor (many take it for "automatic").
"""

from __future__ import annotations

import collections.abc as cabc
import inspect
import os
import sys
import types
import typing
from typing import Any, Literal, Union

__all__ = ["check_arguments", "expected_type", "accepts"]

_SEQUENCES = (list, tuple, cabc.Sequence, cabc.MutableSequence, typing.Sequence, typing.List, typing.Tuple)
_MAPPINGS = (dict, cabc.Mapping, cabc.MutableMapping, typing.Mapping, typing.Dict)
_UNCHECKED = object()  # an annotation that could not be evaluated


def accepts(value: Any, tp: Any) -> bool:
    """Whether ``value`` (plain config data) fits the type ``tp`` (unknown types accept anything)."""
    if tp is Any or tp is _UNCHECKED or tp is inspect.Parameter.empty:
        return True
    if tp is None or tp is type(None):
        return value is None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is Union or origin is types.UnionType:
        return any(accepts(value, a) for a in args)
    if origin is Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if tp is os.PathLike or origin is os.PathLike:
        return isinstance(value, os.PathLike)
    if tp in _SEQUENCES or origin in _SEQUENCES:
        if not isinstance(value, (list, tuple)):
            return False
        if (origin is tuple or tp is tuple) and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(accepts(v, a) for v, a in zip(value, args))
        return not args or all(accepts(v, args[0]) for v in value)
    if tp in _MAPPINGS or origin in _MAPPINGS:
        return isinstance(value, dict)
    return True  # a type of the plugin's own: its constructor checks it


def _annotations(cls: Any) -> dict[str, Any]:
    """Evaluated annotations of ``cls``'s constructor; one that cannot be evaluated is unchecked."""
    target = cls.__init__ if inspect.isclass(cls) else cls
    try:
        return typing.get_type_hints(target)
    except Exception:  # a name imported only for type checking, a typo in a third-party plugin …
        pass
    raw = getattr(target, "__annotations__", {}) or {}
    module = sys.modules.get(getattr(target, "__module__", ""), None)
    scope = {**vars(typing), **(vars(module) if module else {})}
    out: dict[str, Any] = {}
    for name, ann in raw.items():
        if isinstance(ann, str):
            try:
                ann = eval(ann, scope)  # noqa: S307 - the plugin's own annotation text
            except Exception:
                ann = _UNCHECKED
        out[name] = ann
    return out


def expected_type(param: inspect.Parameter, hints: dict[str, Any]) -> tuple[Any, str] | None:
    """The type a parameter expects and how to write it, or None when it is not checked."""
    if param.annotation is not inspect.Parameter.empty:
        tp = hints.get(param.name, _UNCHECKED)
        text = param.annotation if isinstance(param.annotation, str) else inspect.formatannotation(param.annotation)
        return (tp, text) if tp is not _UNCHECKED and tp is not Any else None
    default = param.default
    for t in (bool, int, float, str):  # bool first: True is an int too
        if type(default) is t:
            return t, t.__name__
    return None


def check_arguments(kind: str, name: str, cls: Any, config: dict[str, Any]) -> None:
    """Refuse config values that do not fit the constructor's parameter types.

    Args:
        kind: the plugin kind (``matcher``…), for the message.
        name: the plugin's name.
        cls: the plugin class (or factory).
        config: the keyword arguments it is about to be built with.

    Raises:
        ConfigError: one line, e.g. ``matcher 'mask_area': parameter power expects float,
            got 'abc' (default matcher.power=1.0)``.
    """
    from objm.errors import ConfigError

    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        return
    hints = _annotations(cls)
    for key, value in config.items():
        param = params.get(key)
        if param is None or value is None:
            continue
        expected = expected_type(param, hints)
        if expected is None or accepts(value, expected[0]):
            continue
        default = "" if param.default is inspect.Parameter.empty or param.default is None \
            else f" (default {kind}.{key}={_plain(param.default)})"
        raise ConfigError(f"{kind} {name!r}: parameter {key} expects {expected[1]}, got {value!r}{default}")


def _plain(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_plain(v) for v in value) + "]"
    return str(value)
