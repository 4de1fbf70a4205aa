"""Data the built-in plugins ship: the open vocabulary of ``labels=vocabulary|auto``.

- ``vocabulary_lvis_v1.yaml``: LVIS v1's 1,203 categories (id, name, synonyms; CC BY 4.0, credited
  in the file's header);
- :func:`shipped_vocabulary`: that list, then the sim catalogue's classes, then the 39 APC 2016
  objects, merged by :meth:`objm.method.vocabulary.Vocabulary.merged` (a class an earlier entry
  already names, as name or synonym, adds nothing: sim's ``mug`` is LVIS's ``mug``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from objm.method.vocabulary import Vocabulary, VocabularyEntry, read_vocabulary

__all__ = ["LVIS_V1_VOCABULARY", "SHIPPED_VOCABULARY_NAME", "shipped_vocabulary", "load_vocabulary"]

#: LVIS v1's categories (a YAML list of {id, name, synonyms}).
LVIS_V1_VOCABULARY = Path(__file__).parent / "vocabulary_lvis_v1.yaml"
#: How ``results.json`` names the shipped vocabulary.
SHIPPED_VOCABULARY_NAME = "objm: lvis_v1 + sim + apc"


@lru_cache(maxsize=1)
def shipped_vocabulary() -> Vocabulary:
    """objm's own vocabulary: LVIS v1's categories, then the sim and APC classes not already named."""
    from objm_datasets.apc.format import APC_OBJECTS
    from objm_robots.world.catalogue import load_catalogue

    lvis = read_vocabulary(LVIS_V1_VOCABULARY, source="lvis_v1")
    sim = Vocabulary([VocabularyEntry(name, (), "sim") for name in load_catalogue(None).names], "sim catalogue")
    apc = Vocabulary([VocabularyEntry(name, (), "apc") for name in APC_OBJECTS], "APC 2016 objects")
    return Vocabulary.merged([lvis, sim, apc], SHIPPED_VOCABULARY_NAME)


def load_vocabulary(path: str | None) -> Vocabulary:
    """The vocabulary ``matcher.vocabulary`` names: a file (:func:`objm.method.vocabulary.read_vocabulary`),
    or objm's own (:func:`shipped_vocabulary`) for None or ``""``."""
    if path in (None, ""):
        return shipped_vocabulary()
    return read_vocabulary(path)
