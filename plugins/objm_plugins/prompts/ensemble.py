"""Prompt ensembles: several templates × several descriptions per label (the paper's CLIP++).

A label's prompts are every template filled with every description of it; the matcher
embeds them all and uses their normalised mean as the label's text feature
(:func:`objm.method.similarity.label_text_features`), as CLIP's prompt ensembling does.

Descriptions: the label's own (cleaned) name, plus those of a descriptions file — a
prompt file in either form of :mod:`objm_plugins.prompts.file`, e.g. the APC one::

    objm classify dataset=apc prompts=ensemble prompts.descriptions=pkg://objm_datasets/apc_descriptions.yaml
"""

from __future__ import annotations

from collections.abc import Sequence

from objm.errors import DataError
from objm_plugins.prompts.file import FilePrompts, check_templates, fill_templates
from objm_plugins.prompts.template import clean_label

__all__ = ["EnsemblePrompts", "PAPER_TEMPLATES"]

#: The four templates of the paper's CLIP++ ensemble (Table II).
PAPER_TEMPLATES = ("A picture of a {}", "A picture of a {}, a product", "A {}, a product", "{}")


class EnsemblePrompts:
    """Templates × descriptions for each label.

    Args:
        templates: format strings with one ``{}`` each; default the paper's four.
        descriptions: a prompt file (either form; ``pkg://`` allowed) giving each label's
            descriptions; its templates, if any, are not used (``templates`` are). None:
            the label's name is its only description.
        include_label: use the label's (cleaned) name as a description too.
        clean_labels: clean label names first ("bow_(weapon)" → "bow").

    Raises:
        ConfigError: invalid templates.
        DataError: the descriptions file is missing or malformed.
    """

    def __init__(self, templates: Sequence[str] = PAPER_TEMPLATES, descriptions: str | None = None,
                 include_label: bool = True, clean_labels: bool = True) -> None:
        self.templates = check_templates(list(templates) if templates is not None else None, "prompts.templates")
        self.include_label = bool(include_label)
        self.clean_labels = bool(clean_labels)
        # missing=label: the file may cover only some labels; the rest fall back to their name.
        self._file = FilePrompts(descriptions, missing="label", clean_labels=clean_labels) \
            if descriptions not in (None, "") else None

    def _name(self, label: str) -> str:
        return clean_label(label) if self.clean_labels else str(label)

    def descriptions(self, label: str) -> list[str]:
        """The label's descriptions: its name (if ``include_label``), then the file's.

        Raises:
            DataError: no description at all (``include_label=false`` and no file entry).
        """
        out = [self._name(label)] if self.include_label else []
        if self._file is not None and self._file.covers(label):
            out.extend(self._file.descriptions(label))
        if not out:
            raise DataError(f"the ensemble has no description for label {label!r}: its descriptions file "
                            f"{self._file.path if self._file else '(none)'} has no entry and include_label is false",
                            hint="add the label to the file, or set prompts.include_label=true")
        return list(dict.fromkeys(out))

    def templates_for(self, label: str) -> list[str]:
        """The ensemble's templates (the same for every label)."""
        return list(self.templates)

    def prompts(self, label: str) -> list[str]:
        """Every template filled with every description of ``label`` (descriptions outer).

        Args:
            label: a class name.

        Returns:
            ``len(descriptions) × len(templates)`` prompts, duplicates dropped.
        """
        return fill_templates(self.descriptions(label), self.templates)
