"""The composed config as YAML with each key's documented comment (``objm config show``).

Hydra composes plain values and drops the comments of the shipped YAML files. This module
reads the files a composition used (its defaults list: ``base.yaml``, ``matcher/colour_hist.yaml``,
…) round-trip with ruamel.yaml, takes each key's comment (the comment lines right above it
and the comment at the end of its line), and attaches it to the same key of the composed
config, at the package the file was composed into. A later file's comment wins, as its
value does. The output stays valid YAML: every comment follows ``#``.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Iterable

__all__ = ["Comment", "file_comments", "composed_comments", "to_commented_yaml"]

#: A key's comment: (the lines above it, the comment at the end of its line), without ``#``.
Comment = tuple[list[str], str | None]


def _eol_comment(line: str) -> str | None:
    """The ``# …`` at the end of a YAML line (outside quotes), without the ``#``."""
    quote: str | None = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"" and (i == 0 or line[i - 1] in " :[{,-"):
            quote = ch
        elif ch == "#" and i > 0 and line[i - 1] in " \t":
            return line[i + 1:].strip() or None
    return None


def _strip_hash(line: str) -> str:
    text = line.strip()[1:]
    return text[1:] if text.startswith(" ") else text


def file_comments(text: str) -> dict[tuple[str, ...], Comment]:
    """Every commented key of one YAML text, by its key path.

    Args:
        text: a YAML document (a mapping).

    Returns:
        ``{("fidelity", "colour_hist_pixels"): (lines above, end-of-line comment)}``; keys
        without a comment are left out. A scalar item of a list with a comment at the end of
        its line is found under ``(*list's path, "[]", str(item))`` (by value, so it stays
        with its item wherever the composed list puts it: ``- plate  # 14``); mappings inside
        lists are not looked at.
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    data = YAML(typ="rt").load(text)
    lines = text.splitlines()
    found: dict[tuple[str, ...], Comment] = {}

    def walk(node: Any, path: tuple[str, ...]) -> None:
        for key in node:
            line_no, _ = node.lc.key(key)
            above: list[str] = []
            i = line_no - 1
            while i >= 0 and lines[i].strip().startswith("#"):
                if not lines[i].strip().startswith("# @package"):
                    above.insert(0, _strip_hash(lines[i]))
                i -= 1
            eol = _eol_comment(lines[line_no]) if line_no < len(lines) else None
            if above or eol:
                found[(*path, str(key))] = (above, eol)
            if isinstance(node[key], CommentedMap):
                walk(node[key], (*path, str(key)))
            elif isinstance(node[key], CommentedSeq) and not node[key].fa.flow_style():
                for index, item in enumerate(node[key]):
                    if isinstance(item, (CommentedMap, CommentedSeq)):
                        continue
                    item_line, _ = node[key].lc.item(index)
                    item_eol = _eol_comment(lines[item_line]) if item_line < len(lines) else None
                    if item_eol:
                        found[(*path, str(key), "[]", str(item))] = ([], item_eol)

    if isinstance(data, CommentedMap):
        walk(data, ())
    return found


def composed_comments(defaults: Iterable[tuple[str, str]], root: Path) -> dict[tuple[str, ...], Comment]:
    """The comments of every shipped file a composition used, at their packages.

    Args:
        defaults: ``(config_path, package)`` of each entry of the defaults list, in order
            (``("matcher/colour_hist", "matcher")``, ``("run", "")``).
        root: the config directory (``conf/``); files not in it (Hydra's own, entry-point
            plugins without YAML) have no comments.
    """
    merged: dict[tuple[str, ...], Comment] = {}
    for config_path, package in defaults:
        path = root / f"{config_path}.yaml"
        if not path.is_file():
            continue
        prefix = tuple(p for p in (package or "").split(".") if p)
        for key, comment in file_comments(path.read_text(encoding="utf-8")).items():
            merged[(*prefix, *key)] = comment
    return merged


def _commented(value: Any, path: tuple[str, ...], comments: dict[tuple[str, ...], Comment], indent: int) -> Any:
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(value, dict):
        node = CommentedMap()
        for key, item in value.items():
            node[key] = _commented(item, (*path, str(key)), comments, indent + 2)
            above, eol = comments.get((*path, str(key)), ([], None))
            if above:
                node.yaml_set_comment_before_after_key(key, before="\n".join(above), indent=indent)
            if eol:
                node.yaml_add_eol_comment(f"# {eol}", key)
        return node
    if isinstance(value, list):
        seq = CommentedSeq(_commented(v, (*path, "[]"), comments, indent + 2) for v in value)
        for index, item in enumerate(value):
            if not isinstance(item, (dict, list)):
                _, eol = comments.get((*path, "[]", str(item)), ([], None))
                if eol:
                    seq.yaml_add_eol_comment(f"# {eol}", index)
        return seq
    return value


def to_commented_yaml(data: dict[str, Any], comments: dict[tuple[str, ...], Comment],
                      prefix: tuple[str, ...] = ()) -> str:
    """Plain config data (``OmegaConf.to_container``) as YAML with the comments attached.

    Args:
        data: the config (or the sub-node at ``prefix``) as plain containers.
        comments: from :func:`composed_comments`.
        prefix: the key path of ``data`` in the full config (``("matcher",)`` for ``--package matcher``).
    """
    from ruamel.yaml import YAML

    yaml = YAML(typ="rt")
    yaml.default_flow_style = False
    yaml.width = 4096  # one comment, one line
    yaml.representer.add_representer(
        type(None), lambda rep, _: rep.represent_scalar("tag:yaml.org,2002:null", "null"))
    buf = io.StringIO()
    yaml.dump(_commented(data, prefix, comments, 0), buf)
    return buf.getvalue()
