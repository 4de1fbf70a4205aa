"""Embedding items through an :class:`~objm.embedding.cache.EmbeddingCache`: only the misses reach the model.

:class:`CachedEmbedder` wraps an ``encode`` function (an extractor's ``encode_images``, a text
tower's label encoder) with the cache; :func:`crop_digest` and :func:`entry_key` make the cache
key of an item (its stable key plus a content hash of its pixels, so changed pixels under the
same key are embedded again). All three are re-exported by :mod:`objm.embedding.cache`.
"""

from __future__ import annotations

import hashlib
import inspect
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from objm.runs import progress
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
        stage: the progress stage (:mod:`objm.runs.progress`) each call reports to — items to do,
            done, ``cache_hits`` — or None to report nothing.
        unit: what the stage counts (``crops``).
        setup: seconds the model has spent loading so far (an extractor's ``load_seconds``), so that
            the stage shows the model load apart from its rate; None: not known.

    An ``encode`` that takes an ``on_batch`` keyword (the torch extractors' ``encode_images``) gets
    all of a call's misses at once and reports each batch as it is done, so its preprocessing
    pipeline and batches run uninterrupted; any other is called in slices while a display watches
    (:func:`objm.runs.progress.reported_batches`).
    """

    def __init__(self, encode: Callable[[list[Any]], np.ndarray], cache: EmbeddingCache | None,
                 key: Callable[[Any], str] = lambda c: c.key, digest: Callable[[Any], str] = crop_digest,
                 stage: str | None = None, unit: str = "items", setup: Callable[[], float] | None = None) -> None:
        self.encode = encode
        self.stage, self.unit, self.setup = stage, unit, setup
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
        st = progress.stage(self.stage, unit=self.unit) if self.stage else progress.Stage(None, progress.StageState(""))
        st.add_total(len(items))
        if self.cache is None:
            out = self._encode(items, st)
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
            st.advance(len(items) - len(todo), cache_hits=len(items) - len(todo))
            fresh = self._encode([items[i] for i in todo], st)
            self.timer.lap("embed")
            self.cache.put_many([keys[i] for i in todo], fresh)
            fresh = self.cache.as_stored(fresh)  # the numbers a rerun reads back (a float16 cache rounds)
            self.timer.lap("cache_write")
            self.embedded += len(todo)
            row_of = {keys[i]: r for r, i in enumerate(todo)}
        else:
            st.advance(len(items), cache_hits=len(items))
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

    def _encode(self, items: list[Any], st: progress.Stage) -> np.ndarray:
        """``encode(items)`` as float32, advancing ``st`` batch by batch (model loading kept apart)."""
        if not _takes_on_batch(self.encode):
            return progress.reported_batches(self.encode, items, st, setup=self.setup)
        loaded = self.setup() if self.setup is not None else 0.0
        last = [time.perf_counter(), loaded, 0]  # clock, load seconds so far, items reported

        def on_batch(n: int) -> None:
            now = time.perf_counter()
            total = self.setup() if self.setup is not None else 0.0
            load = max(0.0, total - last[1])
            st.add_setup("model_load", load)
            st.advance(n, seconds=max(0.0, now - last[0] - load))
            last[0], last[1], last[2] = now, total, last[2] + n

        out = np.asarray(self.encode(items, on_batch=on_batch), dtype=np.float32)
        if last[2] < len(items):  # an encoder that reported fewer items than it embedded
            on_batch(len(items) - last[2])
        return out


def _takes_on_batch(encode: Callable[..., Any]) -> bool:
    """Whether ``encode`` accepts an ``on_batch`` keyword (it reports its own batches)."""
    try:
        return "on_batch" in inspect.signature(encode).parameters
    except (TypeError, ValueError):  # a builtin or a callable without a signature
        return False
