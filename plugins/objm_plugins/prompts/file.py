"""Prompts from a YAML prompt file: each label's descriptions, filled into templates.

The prompt file is what ``objm prompts tune`` writes and ``prompts=file prompts.path=FILE``
reads. Full form::

    # every key but `labels` is optional
    templates: ["A picture of a {}"]        # default templates of every label ("A picture of a {}")
    labels:
      mug:
        descriptions: [a white coffee mug, a mug with a handle]
        templates: ["{}"]                   # this label only: replaces the top-level templates
      teddy_bear: [a brown teddy bear]      # shorthand: descriptions only
    meta:                                   # where the file came from; never used for prompts
      model: ViT-B-32/openai
      weights: open_clip:ViT-B-32/openai
      shots: 3
      seed: 0
      date: "2024-05-01T12:00:00+0000"

Simple form (e.g. ``objm_datasets/apc_descriptions.yaml``): a plain mapping
``label: [description, ...]`` (a single string counts as one description).

A label's prompts are every template filled with every description (descriptions
outer, templates inner, duplicates dropped; a template's article before ``{}`` gives way
to a description's own: "A picture of a {}" + "a box of crayons" → "A picture of a box
of crayons"); a matcher embeds them and uses the normalised mean as the label's text
feature. Descriptions are used as written; only label names that stand in for a missing
entry (``missing: label``) are cleaned. A label is looked up by its exact name, then by
its cleaned name (``teddy_bear`` finds an entry ``teddy bear``).

Paths may be ``pkg://<package>/<file>``: a file shipped inside an installed Python
package, e.g. ``pkg://objm_datasets/apc_descriptions.yaml``.
"""

from __future__ import annotations

import os
import re
import string
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from objm.errors import ConfigError, DataError
from objm.io.strict_yaml import load_yaml_text
from objm_plugins.prompts.template import _check_template, clean_label

__all__ = ["FilePrompts", "PromptFile", "LabelEntry", "read_prompt_file", "parse_prompt_data",
           "write_prompt_file", "resolve_path", "fill_template", "fill_templates", "check_templates",
           "DEFAULT_TEMPLATES", "MISSING_CHOICES"]

#: Templates of a label when neither the file nor the config gives any: the paper's prompt.
DEFAULT_TEMPLATES = ("A picture of a {}",)
#: What a prompt set does with a label it has no entry for.
MISSING_CHOICES = ("error", "label")
_PKG = "pkg://"
_RESERVED = ("templates", "labels", "meta")


@dataclass(frozen=True)
class LabelEntry:
    """One label of a prompt file.

    Attributes:
        descriptions: what goes into the templates' ``{}``, in order.
        templates: this label's own templates, or None for the file's.
    """

    descriptions: tuple[str, ...]
    templates: tuple[str, ...] | None = None


@dataclass
class PromptFile:
    """A prompt file's content.

    Attributes:
        labels: label → :class:`LabelEntry`, in file order.
        templates: the file's default templates, or None (:data:`DEFAULT_TEMPLATES`).
        meta: provenance (model, weights, shots, seed, date, …); not used for prompts.
    """

    labels: dict[str, LabelEntry]
    templates: tuple[str, ...] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def to_data(self) -> dict[str, Any]:
        """The full-form YAML content (what :func:`write_prompt_file` writes)."""
        data: dict[str, Any] = {}
        if self.templates is not None:
            data["templates"] = list(self.templates)
        labels: dict[str, Any] = {}
        for label, entry in self.labels.items():
            node: dict[str, Any] = {"descriptions": list(entry.descriptions)}
            if entry.templates is not None:
                node["templates"] = list(entry.templates)
            labels[label] = node
        data["labels"] = labels
        if self.meta:
            data["meta"] = dict(self.meta)
        return data


def resolve_path(value: str | os.PathLike, option: str = "prompts.path") -> Path:
    """A file path from config: ``~`` expanded, ``pkg://package/file`` resolved inside the package.

    Args:
        value: the path.
        option: the config key, for messages.

    Returns:
        The path (not checked for existence).

    Raises:
        ConfigError: a ``pkg://`` path whose package is not installed or that has no file part.
    """
    text = os.fspath(value)
    if not text.startswith(_PKG):
        return Path(text).expanduser()
    package, _, rel = text[len(_PKG):].partition("/")
    if not package or not rel:
        raise ConfigError(f"{option}={text!r}: a package path is pkg://<package>/<file>",
                          hint="e.g. pkg://objm_datasets/apc_descriptions.yaml")
    import importlib.resources

    try:
        base = importlib.resources.files(package)
    except ModuleNotFoundError:
        raise ConfigError(f"{option}={text!r}: no installed Python package {package!r}") from None
    return Path(str(base.joinpath(rel)))


def check_templates(templates: Any, where: str) -> tuple[str, ...]:
    """Validate a template list (each with exactly one ``{}``).

    Args:
        templates: a list of format strings (a single string counts as one).
        where: what to name in an error, e.g. ``"prompts.templates"``.

    Returns:
        The templates as a tuple.

    Raises:
        ConfigError: not a non-empty list of valid templates.
    """
    if isinstance(templates, str):
        templates = [templates]
    if not isinstance(templates, (list, tuple)) or not templates:
        raise ConfigError(f"{where} must be a non-empty list of templates with one '{{}}', got {templates!r}",
                          hint="e.g. ['A picture of a {}']")
    out = []
    for i, template in enumerate(templates):
        try:
            out.append(_check_template(template))
        except ConfigError as exc:
            raise ConfigError(f"{where}[{i}]: {exc.message}") from None
    return tuple(out)


_ARTICLE_BEFORE = re.compile(r"(?:^|(?<=\s))(a|an)\s+$", re.IGNORECASE)
_ARTICLE_START = re.compile(r"^(a|an|the)\s+\S", re.IGNORECASE)


def fill_template(template: str, description: str) -> str:
    """One template filled with one description, without doubling an article.

    Descriptions are noun phrases that often bring their own article ("a box of
    crayons"); where the template has an article right before ``{}`` ("A picture of a
    {}"), the template's article is dropped: "A picture of a box of crayons", and
    "A {}, a product" gives "A box of crayons, a product". Anything else is plain
    ``template.format(description)``.

    Args:
        template: a format string with one ``{}``.
        description: the text for ``{}``.

    Returns:
        The prompt.
    """
    parts = list(string.Formatter().parse(template))
    at = next((i for i, p in enumerate(parts) if p[1] is not None), None)
    if at is None or parts[at][2] or parts[at][3] or not _ARTICLE_START.match(description):
        return template.format(description)
    prefix = "".join(p[0] for p in parts[:at + 1])
    match = _ARTICLE_BEFORE.search(prefix)
    if match is None:
        return template.format(description)
    suffix = "".join(p[0] for p in parts[at + 1:])
    head = prefix[:match.start()]
    if not head and match.group(1)[0].isupper():  # the template's article began the sentence
        description = description[0].upper() + description[1:]
    return head + description + suffix


def fill_templates(descriptions: Iterable[str], templates: Sequence[str]) -> list[str]:
    """Every template filled with every description (descriptions outer), duplicates dropped.

    Args:
        descriptions: the texts for ``{}``.
        templates: format strings with one ``{}``.

    Returns:
        The prompts, in order (see :func:`fill_template` for articles).
    """
    # dict keeps first-seen order; a repeated prompt would weigh twice in the label's mean.
    return list(dict.fromkeys(fill_template(t, d) for d in descriptions for t in templates))


def _strings(value: Any, where: str, source: Path) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value \
            or not all(isinstance(v, str) and v.strip() for v in value):
        raise DataError(f"prompt file {source}: {where} must be a non-empty list of non-empty strings, "
                        f"got {value!r}")
    return tuple(v.strip() for v in value)


def _templates(value: Any, where: str, source: Path) -> tuple[str, ...]:
    try:
        return check_templates(value, where)
    except ConfigError as exc:
        raise DataError(f"prompt file {source}: {exc.message}") from None


def parse_prompt_data(data: Any, source: str | os.PathLike) -> PromptFile:
    """Validate a prompt file's parsed YAML (full or simple form).

    Args:
        data: the parsed YAML.
        source: the file, named in errors.

    Returns:
        The :class:`PromptFile`.

    Raises:
        DataError: one line naming the file and the key at fault.
    """
    source = Path(source)
    if not isinstance(data, dict) or not data:
        raise DataError(f"prompt file {source} must be a mapping: 'labels: {{label: {{descriptions: [...]}}}}' "
                        f"or 'label: [descriptions]', got {type(data).__name__}")
    full = isinstance(data.get("labels"), dict)
    if not full:  # simple form: label -> descriptions
        labels = {str(k): LabelEntry(_strings(v, str(k), source)) for k, v in data.items()}
        return PromptFile(labels=labels)
    unknown = [k for k in data if k not in _RESERVED]
    if unknown:
        raise DataError(f"prompt file {source}: unknown top-level key {unknown[0]!r}; "
                        f"a prompt file has {', '.join(_RESERVED)} (labels go under 'labels:')")
    templates = _templates(data["templates"], "templates", source) if data.get("templates") is not None else None
    meta = data.get("meta") or {}
    if not isinstance(meta, dict):
        raise DataError(f"prompt file {source}: meta must be a mapping, got {meta!r}")
    if not data["labels"]:
        raise DataError(f"prompt file {source}: labels is empty")
    entries: dict[str, LabelEntry] = {}
    for label, node in data["labels"].items():
        where = f"labels.{label}"
        if isinstance(node, (list, str)):
            entries[str(label)] = LabelEntry(_strings(node, where, source))
            continue
        if not isinstance(node, dict) or "descriptions" not in node:
            raise DataError(f"prompt file {source}: {where} must be a list of descriptions or a mapping "
                            f"with 'descriptions' (and optionally 'templates'), got {node!r}")
        extra = [k for k in node if k not in ("descriptions", "templates")]
        if extra:
            raise DataError(f"prompt file {source}: {where} has unknown key {extra[0]!r} "
                            "(a label has descriptions and templates)")
        own = node.get("templates")
        entries[str(label)] = LabelEntry(
            _strings(node["descriptions"], f"{where}.descriptions", source),
            _templates(own, f"{where}.templates", source) if own is not None else None)
    return PromptFile(labels=entries, templates=templates, meta=dict(meta))


def read_prompt_file(path: str | os.PathLike) -> PromptFile:
    """Read and validate a prompt file.

    Args:
        path: the YAML file (``pkg://`` paths allowed).

    Returns:
        The :class:`PromptFile`.

    Raises:
        DataError: the file is missing, not YAML, or malformed (one line naming file and key).
    """
    import yaml

    file = resolve_path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"prompt file {file} not found",
                        hint="write one with `objm prompts tune … --out FILE`, or check prompts.path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read prompt file {file}: {exc}") from None
    try:
        yaml.safe_load(text)  # syntax errors first, reported with their line
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        detail = getattr(exc, "problem", None) or exc
        raise DataError(f"prompt file {file} is not valid YAML{where}: {detail}") from None
    data = load_yaml_text(text, f"prompt file {file}")  # a duplicate key is an error, never "last one wins"
    return parse_prompt_data(data, file)


def write_prompt_file(path: str | os.PathLike, prompt_file: PromptFile) -> Path:
    """Write a prompt file (full form) atomically.

    Args:
        path: the destination.
        prompt_file: the content.

    Returns:
        The path written.
    """
    import yaml

    from objm.io.atomic import atomic_write_text

    path = Path(path).expanduser()
    header = ("# objm prompt file: each label's descriptions (and templates); used with\n"
              f"#   objm run prompts=file prompts.path={path}\n")
    body = yaml.safe_dump(prompt_file.to_data(), sort_keys=False, allow_unicode=True, width=100)
    atomic_write_text(path, header + body)
    return path


class FilePrompts:
    """Prompts from a prompt file (see the module docstring for the format).

    Args:
        path: the prompt file; ``pkg://package/file`` for a file inside a package. Required
            before any prompt is asked for (constructing without one is allowed so that
            ``prompts=file`` composes).
        templates: templates that replace the file's top-level ones (labels with their
            own templates keep them); None = the file's, else "A picture of a {}".
        missing: a label the file has no entry for: ``error``, or ``label`` (its cleaned
            name in the templates).
        clean_labels: clean label names that stand in for a missing entry.
        max_descriptions: use only each label's first this many descriptions (e.g. 1: the
            APC file's CLIP+ description); None = all.

    Raises:
        DataError: the file is missing or malformed.
        ConfigError: invalid templates, ``missing`` or ``max_descriptions``.
    """

    def __init__(self, path: str | None = None, templates: Sequence[str] | None = None, missing: str = "error",
                 clean_labels: bool = True, max_descriptions: int | None = None) -> None:
        if missing not in MISSING_CHOICES:
            raise ConfigError(f"prompts.missing must be one of {', '.join(MISSING_CHOICES)}, got {missing!r}")
        if max_descriptions is not None and (isinstance(max_descriptions, bool) or not isinstance(max_descriptions, int)
                                             or max_descriptions < 1):
            raise ConfigError(f"prompts.max_descriptions={max_descriptions!r} must be an integer >= 1, or null for all")
        self.max_descriptions = max_descriptions
        self.missing, self.clean_labels = missing, bool(clean_labels)
        self.override = check_templates(templates, "prompts.templates") if templates is not None else None
        self.path = None if path in (None, "") else resolve_path(path)
        self.file = read_prompt_file(self.path) if self.path is not None else None
        self._by_clean: dict[str, str] = {}
        if self.file is not None:
            for label in self.file.labels:
                self._by_clean.setdefault(clean_label(label).lower(), label)

    @classmethod
    def from_prompt_file(cls, prompt_file: PromptFile, missing: str = "error") -> "FilePrompts":
        """The prompt set of an in-memory :class:`PromptFile` (what reading it back would give)."""
        self = cls(missing=missing)
        self.file = prompt_file
        self._by_clean = {}
        for label in prompt_file.labels:
            self._by_clean.setdefault(clean_label(label).lower(), label)
        return self

    def _lookup(self, label: str) -> LabelEntry | None:
        if self.file is None:
            raise ConfigError("prompts=file needs the prompt file: set prompts.path=FILE",
                              hint="e.g. prompts.path=tuned.yaml (written by objm prompts tune)")
        entry = self.file.labels.get(label)
        if entry is None:
            key = self._by_clean.get(clean_label(label).lower())
            entry = self.file.labels.get(key) if key is not None else None
        return entry

    def _entry(self, label: str) -> LabelEntry | None:
        entry = self._lookup(label)
        if entry is None and self.missing == "error":
            raise DataError(f"prompt file {self.path or '(in memory)'} has no entry for label {label!r}",
                            hint="add it under labels:, or set prompts.missing=label to use the label's name")
        return entry

    def covers(self, label: str) -> bool:
        """True if the file has an entry for ``label`` (by exact or cleaned name)."""
        return self._lookup(label) is not None

    def descriptions(self, label: str) -> list[str]:
        """The label's descriptions (its cleaned name where the file has no entry and ``missing=label``)."""
        entry = self._entry(label)
        if entry is None:
            return [clean_label(label) if self.clean_labels else str(label)]
        return list(entry.descriptions)[:self.max_descriptions]

    def templates_for(self, label: str) -> list[str]:
        """The templates the label's descriptions go into."""
        entry = self._entry(label)
        if entry is not None and entry.templates is not None:
            return list(entry.templates)
        return list(self.override or (self.file.templates if self.file else None) or DEFAULT_TEMPLATES)

    def prompts(self, label: str) -> list[str]:
        """Every template filled with every description of ``label``.

        Args:
            label: a class name.

        Returns:
            The prompts (at least one).

        Raises:
            DataError: the file has no entry for the label (with ``missing=error``).
            ConfigError: no path was configured.
        """
        return fill_templates(self.descriptions(label), self.templates_for(label))
