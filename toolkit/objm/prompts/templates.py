"""Prompt templates: format strings with one ``{}`` where a label's description goes.

Part of the prompt-file format (:mod:`objm.prompts.file_format`) that the core's prompt
tuning and the built-in prompt sets (``objm_plugins.prompts``) share: cleaning a class
name into words, checking templates, and filling them without doubling an article.
"""

from __future__ import annotations

import re
import string
from collections.abc import Iterable, Sequence
from typing import Any, Protocol, runtime_checkable

from objm.errors import ConfigError, DataError

__all__ = ["clean_label", "check_template", "check_templates", "fill_template", "fill_templates",
           "DEFAULT_TEMPLATES", "TemplatedPromptSet"]

#: Templates of a label when neither the file nor the config gives any: the paper's prompt.
DEFAULT_TEMPLATES = ("A picture of a {}",)

# A trailing LVIS qualifier: "bow_(weapon)", "bat_(animal)", "cap (headwear)".
_QUALIFIER = re.compile(r"[_\s]*\([^()]*\)\s*$")


def clean_label(name: str) -> str:
    """Turn a dataset class name into plain words for a text prompt.

    LVIS names disambiguate homonyms with a trailing qualifier and join words with
    underscores ("bow_(weapon)", "teddy_bear"); CLIP was trained on captions, so
    the prompt reads better as "bow", "teddy bear". Case is kept.

    Args:
        name: the class name.

    Returns:
        The name without a trailing ``_(...)`` qualifier, underscores turned into
        spaces, runs of whitespace collapsed to one space, ends stripped.

    Raises:
        DataError: if nothing is left (an empty name).
    """
    text = str(name).strip()
    stripped = _QUALIFIER.sub("", text)
    # A name that is only a qualifier ("(misc)") keeps its text rather than vanish.
    if stripped.strip("_ \t"):
        text = stripped
    words = " ".join(text.replace("_", " ").split())
    if not words:
        raise DataError(f"label {name!r} is empty after cleaning: a prompt needs a class name")
    return words


def check_template(template: str) -> str:
    """Validate one template: a string with exactly one ``{}`` (else a one-line ConfigError)."""
    if not isinstance(template, str):
        raise ConfigError(f"prompt template must be a string containing '{{}}', got {template!r}")
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]
    except ValueError as err:
        raise ConfigError(f"prompt template {template!r} is not a valid format string ({err}); write braces as {{{{ }}}}")
    if fields != [""]:
        raise ConfigError(
            f"prompt template {template!r} must contain exactly one '{{}}' where the label goes "
            f"(found {len(fields)} replacement field(s)); e.g. 'A picture of a {{}}'"
        )
    return template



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
            out.append(check_template(template))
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


@runtime_checkable
class TemplatedPromptSet(Protocol):
    """Prompt-set capability: one ``template`` filled with the (optionally cleaned) label.

    What prompt tuning needs to turn such a set (``prompts=template``) into candidates
    without importing the built-in plugin.
    """

    template: str
    clean_labels: bool

    def prompts(self, label: str) -> list[str]: ...
