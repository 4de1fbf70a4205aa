"""The prompt-file format: each label's descriptions (and templates), read, validated, written.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from objm.errors import ConfigError, DataError
from objm.io.strict_yaml import DuplicateKey, StrictSafeLoader
from objm.prompts.templates import DEFAULT_TEMPLATES, check_templates, clean_label, fill_templates

__all__ = ["PromptFile", "LabelEntry", "read_prompt_file", "parse_prompt_data", "write_prompt_file",
           "resolve_path", "DEFAULT_TEMPLATES"]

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

    def entry(self, label: str) -> LabelEntry | None:
        """The label's entry: by exact name, then by cleaned name (``teddy_bear`` finds ``teddy bear``)."""
        if label in self.labels:
            return self.labels[label]
        key = clean_label(label).lower()
        return next((e for name, e in self.labels.items() if clean_label(name).lower() == key), None)

    def covers(self, label: str) -> bool:
        """True if the file has an entry for ``label`` (by exact or cleaned name)."""
        return self.entry(label) is not None

    def _required(self, label: str) -> LabelEntry:
        found = self.entry(label)
        if found is None:
            raise DataError(f"prompt file has no entry for label {label!r}", hint="add it under labels:")
        return found

    def descriptions(self, label: str) -> list[str]:
        """The label's descriptions (a :class:`~objm.protocols.DescribedPromptSet`)."""
        return list(self._required(label).descriptions)

    def templates_for(self, label: str) -> list[str]:
        """The label's templates: its own, else the file's, else :data:`DEFAULT_TEMPLATES`."""
        own = self._required(label).templates
        return list(own if own is not None else self.templates or DEFAULT_TEMPLATES)

    def prompts(self, label: str) -> list[str]:
        """Every template filled with every description of ``label`` (a prompt set over the file)."""
        return fill_templates(self.descriptions(label), self.templates_for(label))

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
    try:  # one parse; a duplicate key is an error, never "last one wins"
        data = yaml.load(text, Loader=StrictSafeLoader)  # noqa: S506 - a SafeLoader subclass
    except DuplicateKey as dup:
        raise dup.error(f"prompt file {file}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        detail = getattr(exc, "problem", None) or exc
        raise DataError(f"prompt file {file} is not valid YAML{where}: {detail}") from None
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


