"""Embedding items through an :class:`~objm.embedding.cache.EmbeddingCache`: only the misses reach the model.

:class:`CachedEmbedder` wraps an ``encode`` function (an extractor's ``encode_images``, a text
tower's label encoder) with the cache; :func:`crop_digest` and :func:`entry_key` make the cache
key of an item (its stable key plus a content hash of its pixels, so changed pixels under the
same key are embedded again). All three are re-exported by :mod:`objm.embedding.cache`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from objm.runs.timer import StageTimer
from objm.types import Crop

if TYPE_CHECKING:  # annotations only (the cache module imports this one)
    from objm.embedding.cache import EmbeddingCache

__all__ = ["crop_digest", "entry_key", "CachedEmbedder"]


def crop_digest(crop: Crop) -> str:
    """A content hash of a crop's pixels and mask (shape included).

    Args:
        crop: the crop.

    Returns:
        32 hex digits (blake2b-128: fast, and collisions are out of reach).
    """
    h = hashlib.blake2b(digest_size=16)
    image = np.ascontiguousarray(crop.image)
    h.update(f"{image.shape}|{image.dtype}|".encode())
    h.update(memoryview(image).cast("B"))
    h.update(np.packbits(np.ascontiguousarray(crop.mask, dtype=bool)).tobytes())
    return h.hexdigest()


def entry_key(key: str, digest: str) -> str:
    """The cache key of one item: its stable key plus its content hash."""
    return hashlib.sha256(f"{key}\0{digest}".encode("utf-8")).hexdigest()


class CachedEmbedder:
    """Embeds items through an :class:`EmbeddingCache`: only the misses reach the model.

    Args:
        encode: function from a list of items to an ``(n, d)`` array (e.g. an extractor's
            ``encode_images``).
        cache: the cache, or None to embed everything (``cache=false``).
        key: item → stable key (default ``crop.key``).
        digest: item → content hash (default :func:`crop_digest`).
    """

    def __init__(self, encode: Callable[[list[Any]], np.ndarray], cache: EmbeddingCache | None,
                 key: Callable[[Any], str] = lambda c: c.key, digest: Callable[[Any], str] = crop_digest) -> None:
        self.encode = encode
        self.cache = cache
        self.key = key
        self.digest = digest
        self.embedded = 0
        self.hits = 0
        self.timer = StageTimer(("hash", "cache_read", "embed", "cache_write"))

    @property
    def seconds(self) -> dict[str, float]:
        """Seconds per stage: hashing crops, reading the cache, embedding, writing the cache."""
        return self.timer.seconds

    def __call__(self, items: Sequence[Any]) -> np.ndarray:
        """Embeddings of ``items``, in order: cached ones read, the rest computed and stored.

        Args:
            items: crops (or other items the ``key``/``digest`` functions accept).

        Returns:
            ``(len(items), d)`` float32.
        """
        items = list(items)
        if not items:
            return np.zeros((0, 0), dtype=np.float32)
        self.timer.restart_lap()
        if self.cache is None:
            out = np.asarray(self.encode(items), dtype=np.float32)
            self.embedded += len(items)
            self.timer.lap("embed")
            return out
        keys = [entry_key(self.key(it), self.digest(it)) for it in items]
        self.timer.lap("hash")
        found, missing = self.cache.get_many(keys)
        self.timer.lap("cache_read")
        fresh = None
        if missing:
            # Duplicates within one call are embedded once.
            first: dict[str, int] = {}
            for i in missing:
                first.setdefault(keys[i], i)
            todo = list(first.values())
            fresh = np.asarray(self.encode([items[i] for i in todo]), dtype=np.float32)
            self.timer.lap("embed")
            self.cache.put_many([keys[i] for i in todo], fresh)
            self.timer.lap("cache_write")
            self.embedded += len(todo)
            row_of = {keys[i]: r for r, i in enumerate(todo)}
        dim = fresh.shape[1] if fresh is not None else next(iter(found.values())).shape[0]
        out = np.empty((len(items), dim), dtype=np.float32)
        for i, vec in found.items():
            out[i] = vec
        if fresh is not None:
            for i in missing:
                out[i] = fresh[row_of[keys[i]]]
        # Every item is either embedded now or a hit (the cache, or a duplicate in this call).
        self.hits += len(items) - (len(row_of) if fresh is not None else 0)
        return out
