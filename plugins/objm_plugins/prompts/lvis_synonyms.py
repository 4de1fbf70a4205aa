"""Prompts from LVIS's own words for its categories: synonyms and definitions.

Every LVIS v1 category carries ``synonyms`` (``["mug", "coffee_mug"]``) and a WordNet
definition ``def`` ("a cup (usually without a saucer) for serving hot drinks"). A
label's descriptions are its cleaned name, its cleaned synonyms and, with
``definition``, "<name>, <def>"; each goes into every template, and the matcher averages
the prompts' embeddings (normalised mean)::

    objm run dataset=lvis dataset.root=DIR prompts=lvis_synonyms

The annotation file is the dataset's (``dataset.annotations`` or
``<dataset.root>/lvis_v1_<split>.json``). Its categories are read once (the file is
~1 GB: the tail holding ``categories`` is decoded first, the whole file streamed only if
that fails) and kept as a small JSON in the objm cache, keyed by the file's path, size
and modification time.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from objm.errors import ConfigError, DataError
from objm_plugins.prompts.file import DEFAULT_TEMPLATES, MISSING_CHOICES, check_templates, fill_templates, \
    resolve_path
from objm_plugins.prompts.template import clean_label

__all__ = ["LvisSynonymPrompts", "lvis_categories", "locate_annotations"]

_TAIL = 64 << 20  # decode at most this many bytes after the last '"categories"' key
_CATEGORIES_VERSION = 1


def locate_annotations(annotations: str | None, root: str | None, split: str = "train") -> Path:
    """The LVIS annotation file a config names (as ``dataset=lvis`` finds it).

    Args:
        annotations: an explicit JSON path, or None.
        root: the LVIS data folder (``<root>/lvis_v1_<split>.json``), or None.
        split: ``train`` or ``val``.

    Returns:
        The file.

    Raises:
        ConfigError: neither is set.
        DataError: the file does not exist.
    """
    if annotations not in (None, ""):
        path = resolve_path(annotations, "prompts.annotations")
        if not path.is_file():
            raise DataError(f"LVIS annotation file {path} not found", hint="check prompts.annotations")
        return path
    if root in (None, ""):
        raise ConfigError("prompts=lvis_synonyms needs LVIS's annotation file: use it with dataset=lvis "
                          "dataset.root=DIR, or set prompts.annotations=FILE")
    name = f"lvis_v1_{split}.json"
    base = Path(root).expanduser()
    for path in (base / name, base / "annotations" / name):
        if path.is_file():
            return path
    raise DataError(f"LVIS annotation file {base / name} not found",
                    hint=f"run: objm data fetch lvis --root {base}")


def _tail_categories(path: Path) -> list[Any] | None:
    """``categories`` decoded from the last occurrence of its key, or None if that fails."""
    import mmap

    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        at = mm.rfind(b'"categories"')
        if at < 0:
            return None
        raw = mm[at + len(b'"categories"'):at + len(b'"categories"') + _TAIL]
    text = raw.decode("utf-8", errors="replace").lstrip()
    if not text.startswith(":"):
        return None
    try:
        value, _ = json.JSONDecoder().raw_decode(text[1:].lstrip())
    except json.JSONDecodeError:
        return None
    ok = isinstance(value, list) and value and all(isinstance(c, dict) and "name" in c for c in value)
    return value if ok else None


def _streamed_categories(path: Path) -> list[Any]:
    from objm_datasets.lvis.json import fix_text, stream_top_level

    found: list[Any] = []

    def keep(key: str, element: Any, start: int, end: int) -> None:
        if key == "categories" and isinstance(element, dict):
            found.append({k: (fix_text(v) if isinstance(v, str) else
                              [fix_text(s) for s in v] if k == "synonyms" and isinstance(v, list) else v)
                          for k, v in element.items()})

    stream_top_level(path, {"annotations", "images", "categories"}, keep)
    return found


def lvis_categories(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Every category of an LVIS annotation file: name → ``{"synonyms": [...], "def": str}``.

    Args:
        path: ``lvis_v1_<split>.json``.

    Returns:
        The categories by name, in file order.

    Raises:
        DataError: the file has no readable ``categories``.
    """
    from objm.io.atomic import atomic_write_json
    from objm.paths import cache_dir

    path = Path(path)
    st = path.stat()
    tag = hashlib.sha256(f"{_CATEGORIES_VERSION}|{path.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
    cached = cache_dir("lvis", "categories") / f"{tag.hexdigest()[:20]}.json"
    if cached.is_file():
        try:
            return json.loads(cached.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            pass  # a damaged cache entry: read the file again
    raw = _tail_categories(path)
    if raw is None:
        raw = _streamed_categories(path)
    out: dict[str, dict[str, Any]] = {}
    for cat in raw:
        syn = cat.get("synonyms") or []
        out[str(cat["name"])] = {"synonyms": [str(s) for s in syn if isinstance(s, str)],
                                 "def": str(cat.get("def") or "").strip()}
    if not out:
        raise DataError(f"{path} has no LVIS categories (no 'categories' list with names)",
                        hint="is it an LVIS v1 annotation file?")
    atomic_write_json(cached, out)
    return out


class LvisSynonymPrompts:
    """Descriptions from LVIS synonyms and definitions, in templates.

    Args:
        annotations: the LVIS annotation JSON; default the dataset's (``${dataset.annotations}``).
        root: the LVIS data folder, used when ``annotations`` is null (``${dataset.root}``).
        split: ``train`` or ``val`` (which ``lvis_v1_<split>.json`` under ``root``).
        templates: format strings with one ``{}``; default "A picture of a {}".
        synonyms: use the category's synonyms as descriptions.
        definition: add "<name>, <definition>" as a description.
        max_synonyms: use at most this many synonyms besides the name (None = all).
        missing: a label that is no LVIS category: ``label`` (its cleaned name) or ``error``.

    The file is read when the first prompt is asked for, so the prompt set composes and
    constructs without LVIS data.
    """

    def __init__(self, annotations: str | None = None, root: str | None = None, split: str = "train",
                 templates: Sequence[str] = DEFAULT_TEMPLATES, synonyms: bool = True, definition: bool = True,
                 max_synonyms: int | None = None, missing: str = "label") -> None:
        if missing not in MISSING_CHOICES:
            raise ConfigError(f"prompts.missing must be one of {', '.join(MISSING_CHOICES)}, got {missing!r}")
        if max_synonyms is not None and (isinstance(max_synonyms, bool) or not isinstance(max_synonyms, int)
                                         or max_synonyms < 0):
            raise ConfigError(f"prompts.max_synonyms must be an integer >= 0 or null, got {max_synonyms!r}")
        self.templates = check_templates(list(templates) if templates is not None else None, "prompts.templates")
        self.annotations, self.root, self.split = annotations, root, split
        self.synonyms, self.definition = bool(synonyms), bool(definition)
        self.max_synonyms, self.missing = max_synonyms, missing
        self._categories: dict[str, dict[str, Any]] | None = None
        self._by_synonym: dict[str, str] = {}

    @property
    def categories(self) -> dict[str, dict[str, Any]]:
        """The file's categories (read on first use)."""
        if self._categories is None:
            self._categories = lvis_categories(locate_annotations(self.annotations, self.root, self.split))
            for name, cat in self._categories.items():
                for alias in (name, *cat["synonyms"]):
                    self._by_synonym.setdefault(clean_label(alias).lower(), name)
        return self._categories

    def _category(self, label: str) -> tuple[str, dict[str, Any]] | None:
        cats = self.categories
        name = label if label in cats else self._by_synonym.get(clean_label(label).lower())
        if name is None:
            if self.missing == "error":
                raise DataError(f"label {label!r} is not an LVIS category (nor a synonym of one)",
                                hint="set prompts.missing=label to use the label's name")
            return None
        return name, cats[name]

    def descriptions(self, label: str) -> list[str]:
        """The label's descriptions: name, synonyms, "<name>, <definition>" (cleaned, duplicates dropped)."""
        found = self._category(label)
        if found is None:
            return [clean_label(label)]
        name, cat = found
        head = clean_label(name)
        out = [head]
        if self.synonyms:
            # LVIS lists the name among its synonyms: count only the other words.
            syn = [s for s in dict.fromkeys(clean_label(s) for s in cat["synonyms"] if str(s).strip()) if s != head]
            out.extend(syn if self.max_synonyms is None else syn[:self.max_synonyms])
        if self.definition and cat["def"]:
            out.append(f"{head}, {cat['def']}")
        return list(dict.fromkeys(out))

    def templates_for(self, label: str) -> list[str]:
        """The templates (the same for every label)."""
        return list(self.templates)

    def prompts(self, label: str) -> list[str]:
        """Every template filled with every description of ``label``.

        Args:
            label: an LVIS category name (or a synonym of one).

        Returns:
            The prompts.
        """
        return fill_templates(self.descriptions(label), self.templates)
