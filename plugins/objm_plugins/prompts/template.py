"""One text prompt per label from a template, e.g. ``"A picture of a {}"``."""

from __future__ import annotations

# clean_label and template checks live in the core (objm.prompts.templates); re-exported here.
from objm.prompts.templates import check_template as _check_template
from objm.prompts.templates import clean_label

__all__ = ["TemplatePrompts", "clean_label"]


class TemplatePrompts:
    """Fills one template with each label.

    Args:
        template: a format string with exactly one ``{}`` for the label. The
            default, "A picture of a {}", is the paper's prompt.
        clean_labels: if True (default), pass labels through :func:`clean_label`
            first ("bow_(weapon)" → "A picture of a bow").

    Raises:
        ConfigError: if the template has no ``{}`` (or more than one field).
    """

    def __init__(self, template: str = "A picture of a {}", clean_labels: bool = True) -> None:
        self.template = _check_template(template)
        self.clean_labels = bool(clean_labels)

    def prompts(self, label: str) -> list[str]:
        """The prompts of one label.

        Args:
            label: a class name.

        Returns:
            A one-element list, the filled template.

        Raises:
            DataError: if the label is empty after cleaning.
        """
        text = clean_label(label) if self.clean_labels else str(label)
        return [self.template.format(text)]
