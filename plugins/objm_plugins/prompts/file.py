"""Prompts from a YAML prompt file: each label's descriptions, filled into templates.

``prompts=file prompts.path=FILE`` reads the file ``objm prompts tune`` writes (or a
plain ``label: [description, ...]`` mapping such as ``objm_datasets/apc_descriptions.yaml``).
The format — its full and simple forms, how a label's prompts are built from templates
and descriptions, how labels are looked up, ``pkg://`` paths — is documented, read and
written in the core: :mod:`objm.prompts.file_format`.
"""

from __future__ import annotations

from collections.abc import Sequence

from objm.errors import ConfigError, DataError
# The prompt-file format lives in the core (objm.prompts.file_format/templates); its names
# stay importable from here for third parties.
from objm.prompts.file_format import (LabelEntry, PromptFile, parse_prompt_data, read_prompt_file,
                                      resolve_path, write_prompt_file)
from objm.prompts.templates import (DEFAULT_TEMPLATES, check_templates, clean_label, fill_template,
                                    fill_templates)

__all__ = ["FilePrompts", "PromptFile", "LabelEntry", "read_prompt_file", "parse_prompt_data",
           "write_prompt_file", "resolve_path", "fill_template", "fill_templates", "check_templates",
           "DEFAULT_TEMPLATES", "MISSING_CHOICES"]

#: What a prompt set does with a label it has no entry for.
MISSING_CHOICES = ("error", "label")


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
