"""Open vocabularies: label sets that come with the method, not from the dataset's ground truth.

CLIP-SemFeat-N is told which labels are present (an oracle). With ``labels=vocabulary`` the
semantic directions are instead the labels of a large :class:`Vocabulary` (objm ships LVIS v1's
1,203 categories with their synonyms, plus the sim and APC classes; ``matcher.vocabulary=FILE``
reads any other), and with ``labels=auto`` the few vocabulary labels a problem's own crops score
highest (:func:`auto_label_indices`: each crop's k best labels pooled, the pool ranked by the best
score a choosing crop gave each, the m best kept; no ground truth is read).

Names are compared by :func:`vocabulary_key`: case-folded, underscores as spaces, runs of
whitespace as one space (``"Teddy_Bear"`` and ``"teddy bear"`` are one name; ``"bow_(weapon)"``
keeps its qualifier). An entry *names* a label when the label's key is its name's key or one of
its synonyms' keys (:meth:`Vocabulary.naming`); that is the open-vocabulary correctness rule of
``objm classify``.

A vocabulary file (:func:`read_vocabulary`) is either

- YAML (``.yaml``/``.yml``, read with objm's strict loader): a list whose items are a name
  (``- mug``) or a mapping ``{name: mug, synonyms: [coffee_mug], id: 344}`` (``id`` optional,
  kept for reference); or
- text (any other suffix): one entry per line, ``name`` or ``name, synonym, synonym``; blank
  lines and ``#`` comments are skipped.

It is refused in one line when it holds no entry, when an entry has an empty name, or when two
entries share a name or synonym (after :func:`vocabulary_key`): which of the two a crop's class
means would be a guess. (One entry may list its own name among its synonyms, as LVIS does.)
"""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from objm.errors import ConfigError, DataError

__all__ = ["VocabularyEntry", "Vocabulary", "vocabulary_key", "parse_vocabulary", "parse_vocabulary_text",
           "read_vocabulary", "auto_label_scores", "top_auto_labels", "auto_label_indices"]

_HINT = "give each label once (a second spelling is a synonym: {name: mug, synonyms: [coffee_mug]})"
_ENTRY_KEYS = {"name", "synonyms", "id"}


def vocabulary_key(text: str) -> str:
    """The form names are compared in: case-folded, ``_`` as a space, whitespace collapsed, ends stripped."""
    return " ".join(str(text).replace("_", " ").split()).casefold()


@dataclass(frozen=True)
class VocabularyEntry:
    """One label of a vocabulary.

    Attributes:
        name: the label (what the prompt set turns into text, and what predictions name).
        synonyms: other names of the same thing (LVIS's ``synonyms``); they count for correctness.
        source: where it comes from (``lvis_v1``, ``sim``, ``apc`` or the file's name).
    """

    name: str
    synonyms: tuple[str, ...] = ()
    source: str = "file"

    def keys(self) -> set[str]:
        """The :func:`vocabulary_key` of its name and of each synonym."""
        return {vocabulary_key(self.name), *(vocabulary_key(s) for s in self.synonyms)}


class Vocabulary:
    """An ordered list of :class:`VocabularyEntry`, no name or synonym shared by two entries.

    Args:
        entries: the entries, in order (the order breaks ties).
        origin: what it was read from, for messages and ``results.json``.
        places: where each entry is written (``line 3``), for messages; default ``entry i``.

    Raises:
        DataError: no entries, an empty name, or two entries sharing a name or synonym.
    """

    def __init__(self, entries: Sequence[VocabularyEntry], origin: str = "vocabulary",
                 places: Sequence[str] | None = None) -> None:
        self.entries = tuple(entries)
        self.origin = str(origin)
        if not self.entries:
            raise DataError(f"vocabulary {self.origin} holds no entries",
                            hint="list one label per line (text) or a YAML list of names or {name, synonyms}")
        places = list(places) if places is not None else [f"entry {i + 1}" for i in range(len(self.entries))]
        owner: dict[str, int] = {}
        for i, entry in enumerate(self.entries):
            if not vocabulary_key(entry.name):
                raise DataError(f"vocabulary {self.origin}: {places[i]} has an empty name", hint=_HINT)
            for key in sorted(entry.keys()):
                j = owner.setdefault(key, i)
                if j != i:
                    raise DataError(f"vocabulary {self.origin}: {places[i]} ({entry.name!r}) repeats {key!r} of "
                                    f"{places[j]} ({self.entries[j].name!r})", hint=_HINT)
        self._owner = owner
        self.names = [e.name for e in self.entries]

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[VocabularyEntry]:
        return iter(self.entries)

    def naming(self, label: str) -> int | None:
        """The index of the entry that names ``label`` (as its name or a synonym), or None."""
        return self._owner.get(vocabulary_key(label))

    @property
    def sha256(self) -> str:
        """A digest of the names and synonyms, in order (recorded in ``results.json``)."""
        text = json.dumps([[e.name, list(e.synonyms)] for e in self.entries], separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def describe(self) -> dict[str, Any]:
        """``{origin, size, sources: {source: entries}, sha256}`` for ``results.json``."""
        return {"origin": self.origin, "size": len(self), "sources": dict(Counter(e.source for e in self.entries)),
                "sha256": self.sha256}

    @classmethod
    def merged(cls, parts: Sequence["Vocabulary"], origin: str) -> "Vocabulary":
        """The parts one after another; an entry whose name an earlier entry already names is left out.

        A later entry's synonyms that an earlier entry already has are dropped from it (so the
        result stays unambiguous); its name, when new, is kept.
        """
        out: list[VocabularyEntry] = []
        taken: set[str] = set()
        for part in parts:
            for entry in part:
                if vocabulary_key(entry.name) in taken:
                    continue
                synonyms = tuple(s for s in entry.synonyms if vocabulary_key(s) not in taken
                                 or vocabulary_key(s) == vocabulary_key(entry.name))
                entry = VocabularyEntry(entry.name, synonyms, entry.source)
                taken |= entry.keys()
                out.append(entry)
        return cls(out, origin)


def _text_list(value: Any, what: str, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(f"vocabulary {where}: {what} must be a list of names, got {value!r}", hint=_HINT)
    return tuple(value)


def parse_vocabulary(data: Any, where: str, source: str | None = None) -> Vocabulary:
    """A vocabulary from YAML data: a list of names or ``{name, synonyms, id}`` mappings.

    Args:
        data: the loaded YAML.
        where: the file (for messages).
        source: each entry's ``source`` (default: the file's name).

    Raises:
        DataError: not a list, an item of another shape, or what :class:`Vocabulary` refuses.
    """
    source = source or Path(str(where)).name
    if data is None:
        data = []
    if not isinstance(data, list):
        raise DataError(f"vocabulary {where} must be a YAML list of names or {{name, synonyms}} entries, "
                        f"got a {type(data).__name__}", hint="e.g.  - mug\n  - {name: teddy_bear, synonyms: [teddy]}")
    entries = []
    for i, item in enumerate(data):
        place = f"entry {i + 1}"
        if isinstance(item, str):
            entries.append(VocabularyEntry(item, (), source))
            continue
        if not isinstance(item, dict):
            raise DataError(f"vocabulary {where}: {place} must be a name or a {{name, synonyms}} mapping, got {item!r}",
                            hint=_HINT)
        unknown = sorted(set(map(str, item)) - _ENTRY_KEYS)
        if unknown:
            raise DataError(f"vocabulary {where}: {place} has unknown key(s) {', '.join(unknown)} "
                            f"(known: id, name, synonyms)", hint=_HINT)
        name = item.get("name")
        if not isinstance(name, str):
            raise DataError(f"vocabulary {where}: {place} needs a name (a string), got {name!r}", hint=_HINT)
        entries.append(VocabularyEntry(name, _text_list(item.get("synonyms"), f"{place}'s synonyms", where), source))
    return Vocabulary(entries, str(where))


def parse_vocabulary_text(text: str, where: str, source: str | None = None) -> Vocabulary:
    """A vocabulary from text: one entry per line, ``name`` or ``name, synonym, …``; ``#`` comments.

    Raises:
        DataError: what :class:`Vocabulary` refuses (no entries, duplicates), with line numbers.
    """
    source = source or Path(str(where)).name
    entries, places = [], []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        name, *synonyms = [part.strip() for part in line.split(",")]
        entries.append(VocabularyEntry(name, tuple(s for s in synonyms if s), source))
        places.append(f"line {n}")
    return Vocabulary(entries, str(where), places)


def read_vocabulary(path: str | os.PathLike, source: str | None = None) -> Vocabulary:
    """Read a vocabulary file (YAML list for ``.yaml``/``.yml``, else text; see the module docstring).

    Args:
        path: the file.
        source: each entry's ``source`` (default: the file's name).

    Raises:
        ConfigError: the file does not exist.
        DataError: it cannot be read or parsed, or holds a duplicate or no entry.
    """
    from objm.io.strict_yaml import load_yaml

    file = Path(os.path.expanduser(str(path)))
    if not file.is_file():
        raise ConfigError(f"vocabulary file {file} not found",
                          hint="give an existing YAML list or text file: matcher.vocabulary=/path/to/labels.yaml")
    if file.suffix.lower() in (".yaml", ".yml"):
        return parse_vocabulary(load_yaml(file), str(file), source)
    try:
        text = file.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"vocabulary file {file} cannot be read as UTF-8 text ({exc})",
                        hint="save it as UTF-8 text, one label per line") from None
    return parse_vocabulary_text(text, str(file), source)


def auto_label_scores(scores: np.ndarray, per_crop: int) -> np.ndarray:
    """The pool of ``labels=auto``: each crop's ``per_crop`` best labels, scored by the best crop that chose them.

    Args:
        scores: ``(n_crops, V)`` crop-to-label scores ``C`` over the whole vocabulary.
        per_crop: labels each crop contributes (``k``, at least 1); ties go to the lower index.

    Returns:
        float64 ``(V,)``: for a pooled label, the highest ``C[x, y]`` among the crops ``x`` that have it
        among their ``k`` best; ``-inf`` for a label no crop chose. Pools of disjoint groups of crops
        combine exactly with ``np.maximum`` (how ``objm classify`` pools crops chunk by chunk).
    """
    c = np.asarray(scores, dtype=np.float64)
    if c.ndim != 2:
        raise DataError(f"scores must be (crops x labels), got shape {c.shape}")
    pooled = np.full(c.shape[1], -np.inf)
    if c.shape[0] == 0 or c.shape[1] == 0:
        return pooled
    best = np.argsort(-c, axis=1, kind="stable")[:, :min(int(per_crop), c.shape[1])]
    np.maximum.at(pooled, best.ravel(), np.take_along_axis(c, best, axis=1).ravel())
    return pooled


def top_auto_labels(pooled: np.ndarray, top: int) -> np.ndarray:
    """The ``top`` best labels of a pool (:func:`auto_label_scores`), best first; ties: the lower index."""
    pooled = np.asarray(pooled, dtype=np.float64)
    order = np.argsort(-pooled, kind="stable")
    return order[:min(int(top), int(np.isfinite(pooled).sum()))].astype(np.int64)


def auto_label_indices(scores: np.ndarray, per_crop: int, top: int) -> np.ndarray:
    """``labels=auto``'s label set of one problem from its crops' scores against a vocabulary.

    Each crop's ``per_crop`` (k) highest-scoring labels are pooled (their union); each pooled label
    is scored by the highest ``C`` among the crops that chose it, and the ``top`` (m) best are kept.
    Ties go to the lower vocabulary index, at both steps.

    Args:
        scores: ``(n_crops, V)`` crop-to-label scores ``C`` over the whole vocabulary.
        per_crop: labels each crop contributes (k, at least 1).
        top: labels kept (m, at least 1).

    Returns:
        int64 vocabulary indices, best first, ``min(m, |pool|)`` of them (none for no crops).
    """
    return top_auto_labels(auto_label_scores(scores, per_crop), top)
