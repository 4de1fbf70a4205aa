"""On-disk embedding cache: each unique crop is embedded once per (model, weights, preprocessing).

Layout under ``<cache>/embeddings/<namespace[:2]>/<namespace>/``:

- ``meta.json``: the signature the namespace hashes (model, weights fingerprint,
  preprocessing, library versions), for people and for ``objm`` tools;
- ``seg-<time>-<random>.npy``: one float32 ``(n, d)`` array per write (float16 with
  ``dtype="float16"``: half the bytes);
- ``seg-<time>-<random>.keys``: a header line ``#objm-seg 2 rows=<n> dim=<d> blake2b=<hex>``
  (plus ``dtype=float16`` for a half-precision segment) then its ``n`` entry keys, one per
  line, written *after* the array. A segment exists
  for readers only once its ``.keys`` file does, and both are written atomically (temp
  file + rename), so a crash never leaves a half entry, and concurrent runs (a multirun
  sweep) each add their own segments without locks.

Integrity: the header's ``blake2b`` is the digest (blake2b-128) of the whole ``.npy``
file, header included, and it is committed by the same rename that makes the segment
exist. The first time a process reads a segment it hashes the file and checks the
digest, the row count and the shape; a segment that fails (bytes zeroed by a power
loss, random bytes, a truncated file, a ``.keys`` file without the header) is dropped
(its files removed, one warning per cache) and its crops count as misses, so they are
embedded again and stored in a new segment. A vector that is not finite or is all
zeros is never stored and never served (a miss). A cache folder that cannot be written
means no cache (one warning, :func:`objm.paths.writable_cache_dir`); a failed write
(disk full) skips the segment with one warning and the run goes on.

Storage precision (``dtype``): ``float32`` (default) or ``float16``. A float16 cache is another
namespace (the signature gains ``cache_dtype: float16``; float32 namespaces are as before), its
segments say so in their header, and a segment whose array is not of its header's type is
damaged. Vectors are served as float32; :meth:`EmbeddingCache.as_stored` rounds fresh vectors as
storing them does, so a run computes with the same numbers whether its features were just
embedded or read back.

The namespace is ``sha256`` of the signature; an entry key is ``sha256(crop key, content
hash of the crop's image and mask)``, so a crop whose pixels changed under the same key is
embedded again rather than served stale. Vectors are read back by memory-mapping the
segments, and an in-memory LRU (bounded in bytes) sits in front, so 100k entries cost one
index read (a few MB of keys) and no per-entry file.

:class:`~objm.embedding.embedder.CachedEmbedder` (the model in front of this cache),
:func:`~objm.embedding.embedder.crop_digest` and :func:`~objm.embedding.embedder.entry_key`
live in :mod:`objm.embedding.embedder` and are re-exported here.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import time
import uuid
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from objm.embedding.embedder import CachedEmbedder, crop_digest, entry_key  # re-exported (public names)
from objm.errors import ConfigError
from objm.io.atomic import atomic_open, atomic_write_json, atomic_write_text
from objm.io.checksums import (SEGMENT_DTYPES, SEGMENT_MAGIC, DamagedSegment, file_digest, parse_segment_header,
                               valid_rows)
from objm.paths import cache_write_failed, check_cache_root, writable_cache_dir

__all__ = ["namespace_of", "storage_dtype", "crop_digest", "entry_key", "EmbeddingCache", "CachedEmbedder"]

log = logging.getLogger("objm.cache")

#: Segments beyond this many in a namespace are merged into one when the cache opens.
COMPACT_AFTER = 256


def namespace_of(signature: dict[str, Any]) -> str:
    """The namespace of a model: sha256 of its signature as canonical JSON.

    Args:
        signature: JSON-serialisable facts that change the embeddings (model, weights
            fingerprint, preprocessing, precision, library versions).

    Returns:
        64 hex digits.
    """
    text = json.dumps(signature, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def storage_dtype(name: str) -> np.dtype:
    """The numpy type of a cache storage precision (``float32`` or ``float16``).

    Raises:
        ConfigError: another name.
    """
    if str(name) not in SEGMENT_DTYPES:
        raise ConfigError(f"cache_dtype must be one of {', '.join(SEGMENT_DTYPES)}, got {name!r}",
                          hint="e.g. matcher.cache_dtype=float16")
    return np.dtype(str(name))


class EmbeddingCache:
    """One model's embeddings on disk, with an in-memory LRU in front.

    Args:
        signature: what the embeddings depend on; hashed into the namespace.
        root: cache root (default ``<objm cache>/embeddings``, resolved on first use; a
            folder that cannot be written means no on-disk cache, after one warning).
        memory_bytes: bound of the in-memory LRU (vectors only).
        dtype: storage precision, ``float32`` or ``float16`` (half the disk; see the module docstring).

    Raises:
        ConfigError: an unknown ``dtype``.
    """

    def __init__(self, signature: dict[str, Any], root: str | os.PathLike | None = None,
                 memory_bytes: int = 256 << 20, dtype: str = "float32") -> None:
        self.dtype = storage_dtype(dtype)
        self.signature = dict(signature)
        if self.dtype != np.float32:  # other numbers, another namespace (float32 ones keep theirs)
            self.signature["cache_dtype"] = self.dtype.name
        self.namespace = namespace_of(self.signature)
        self._root = Path(root) if root is not None else None
        self._path: Path | None = None
        if root is None:
            check_cache_root()  # OBJM_CACHE_DIR naming a file fails here, before a run writes anything
        self._resolved = False
        self.memory_bytes = int(memory_bytes)
        self._lru: OrderedDict[str, np.ndarray] = OrderedDict()
        self._lru_bytes = 0
        self._index: dict[str, tuple[str, int]] = {}
        self._segments: set[str] = set()
        self._headers: dict[str, tuple[int, int, str]] = {}
        self._arrays: dict[str, np.ndarray] = {}
        self._opened = False
        self._writable = True
        self._warned_damage = False
        self.hits = 0
        self.misses = 0
        self.dropped_segments = 0  # segments that failed their integrity check
        self.dropped_entries = 0  # entries they held (embedded again on request)

    @property
    def path(self) -> Path | None:
        """This namespace's folder, or ``None`` when the cache folder cannot be written (no cache)."""
        if not self._resolved:
            self._resolved = True
            base = self._root if self._root is not None else writable_cache_dir("embeddings")
            self._path = None if base is None else base / self.namespace[:2] / self.namespace
        return self._path

    # --- index ---------------------------------------------------------------------------

    def _open(self) -> None:
        if self._opened:
            return
        self._opened = True
        if self.path is None or not self.path.is_dir():
            return
        self._scan()
        if len(self._segments) > COMPACT_AFTER:
            try:
                self.compact()
            except OSError:  # a concurrent compaction removed a segment first: it did the work
                self._index.clear()
                self._segments.clear()
                self._arrays.clear()
                self._scan()

    def _scan(self) -> None:
        """Index segments written since the last scan (by this or another process)."""
        if self.path is None or not self.path.is_dir():
            return
        for keys_file in sorted(self.path.glob("seg-*.keys")):
            seg = keys_file.stem
            if seg in self._segments:
                continue
            try:
                lines = keys_file.read_text().split("\n")
            except OSError:
                continue  # removed by a concurrent compaction: its entries live in the merged segment
            except UnicodeDecodeError:
                lines = [""]
            keys = [k for k in lines[1:] if k]
            self._segments.add(seg)
            try:
                header = parse_segment_header(lines[0], with_dtype=True)
                if header[0] != len(keys):
                    raise DamagedSegment(f"{len(keys)} keys but the header says {header[0]} rows")
            except DamagedSegment as exc:
                self._drop(seg, len(keys), str(exc))
                continue
            self._headers[seg] = header
            for row, key in enumerate(keys):
                self._index[key] = (seg, row)

    def __len__(self) -> int:
        self._open()
        return len(self._index)

    def __contains__(self, key: str) -> bool:
        self._open()
        return key in self._lru or key in self._index

    def _array(self, seg: str) -> np.ndarray:
        """The segment's array, checked against its header the first time (DamagedSegment if not)."""
        arr = self._arrays.get(seg)
        if arr is None:
            rows, dim, digest, dtype = self._headers[seg]
            file = self.path / f"{seg}.npy"
            if file_digest(file) != digest:
                raise DamagedSegment("checksum mismatch")
            try:
                arr = np.load(file, mmap_mode="r", allow_pickle=False)
            except ValueError as exc:
                raise DamagedSegment(f"not a .npy array ({exc})") from None
            if arr.shape != (rows, dim) or arr.dtype != np.dtype(dtype):
                raise DamagedSegment(f"shape {arr.shape} {arr.dtype}, header says ({rows}, {dim}) {dtype}")
            self._arrays[seg] = arr
        return arr

    def _drop(self, seg: str, n_entries: int, why: str) -> None:
        """Forget a segment that failed its check, remove its files, warn (once per cache)."""
        self._arrays.pop(seg, None)
        self._headers.pop(seg, None)
        for key in [k for k, (s, _) in self._index.items() if s == seg]:
            del self._index[key]
        self.dropped_segments += 1
        self.dropped_entries += n_entries
        file = self.path / f"{seg}.npy"
        for suffix in (".keys", ".npy"):  # keys first: the segment stops existing for readers
            try:
                (self.path / f"{seg}{suffix}").unlink(missing_ok=True)
            except OSError:
                pass  # read-only: it is checked (and dropped) again next time
        (log.debug if self._warned_damage else log.warning)(
            "embedding cache segment %s failed its integrity check (%s): dropped, its %d crop(s) are "
            "embedded again%s", file, why, n_entries,
            "" if self._warned_damage else " (further damaged segments of this cache are dropped silently)")
        self._warned_damage = True

    def _remember(self, key: str, vector: np.ndarray) -> None:
        if key in self._lru:
            self._lru.move_to_end(key)
            return
        self._lru[key] = vector
        self._lru_bytes += vector.nbytes
        while self._lru_bytes > self.memory_bytes and self._lru:
            _, old = self._lru.popitem(last=False)
            self._lru_bytes -= old.nbytes

    def _rows(self, seg: str, rows: list[int]) -> np.ndarray | None:
        """Rows of a segment as float32, or None (unreadable; a damaged segment is dropped)."""
        try:
            return np.asarray(self._array(seg)[rows], dtype=np.float32)
        except DamagedSegment as exc:
            self._drop(seg, self._headers.get(seg, (0,))[0], str(exc))
        except (OSError, ValueError, IndexError):
            pass  # removed meanwhile (a concurrent compaction) or unreadable: embed again
        return None

    # --- reads and writes ---------------------------------------------------------------

    def get_many(self, keys: Sequence[str]) -> tuple[dict[int, np.ndarray], list[int]]:
        """Look keys up.

        Args:
            keys: entry keys (see :func:`entry_key`).

        Returns:
            ``(found, missing)``: position → float32 vector for the keys present (and
            intact: finite, not all zeros, from a segment that passed its checksum), and
            the positions of the others, in order.
        """
        self._open()
        found: dict[int, np.ndarray] = {}
        pending: list[int] = []
        for i, key in enumerate(keys):
            vec = self._lru.get(key)
            if vec is not None:
                self._lru.move_to_end(key)
                found[i] = vec
            else:
                pending.append(i)
        if pending and any(keys[i] not in self._index for i in pending):
            self._scan()  # another process may have added them meanwhile
        missing: list[int] = []
        by_segment: dict[str, list[tuple[int, int]]] = {}
        for i in pending:
            where = self._index.get(keys[i])
            if where is None:
                missing.append(i)
            else:
                by_segment.setdefault(where[0], []).append((i, where[1]))
        for seg, items in by_segment.items():
            rows = self._rows(seg, [r for _, r in items])
            if rows is None:
                missing.extend(i for i, _ in items)
                continue
            ok = valid_rows(rows)
            for (i, _), vec, good in zip(items, rows, ok):
                if not good:
                    missing.append(i)  # NaN, inf or all zeros: never served
                    continue
                vec = np.array(vec)  # own the memory: the LRU must not pin the mmap
                found[i] = vec
                self._remember(keys[i], vec)
        self.hits += len(found)
        self.misses += len(missing)
        return found, sorted(missing)

    def as_stored(self, vectors: np.ndarray) -> np.ndarray:
        """``vectors`` as this cache serves them once stored: float32, rounded to the storage precision.

        A row the storage type cannot hold (beyond float16's range) is never stored, so it stays as given.
        """
        vectors = np.asarray(vectors, dtype=np.float32)
        if self.dtype == np.float32:
            return vectors
        with np.errstate(over="ignore"):
            rounded = vectors.astype(self.dtype).astype(np.float32)
        lost = ~valid_rows(rounded) & valid_rows(vectors)
        if lost.any():
            rounded[lost] = vectors[lost]
        return rounded

    def put_many(self, keys: Sequence[str], vectors: np.ndarray) -> None:
        """Store vectors (one new segment; the array first, then its keys and checksum).

        Rows that are not finite or are all zeros (in the storage precision) are not stored.
        A failed write (disk full, read-only folder) stores nothing, warns once and turns
        storing off for this cache: the run goes on.

        Args:
            keys: entry keys, one per row.
            vectors: ``(len(keys), d)`` array (stored in the cache's ``dtype``).
        """
        with np.errstate(over="ignore"):  # beyond float16's range: inf, not stored (below)
            vectors = np.ascontiguousarray(vectors, dtype=np.float32).astype(self.dtype, copy=False)
        if len(keys) != len(vectors):
            raise ValueError(f"{len(keys)} keys but {len(vectors)} vectors")
        if not len(keys):
            return
        self._open()
        ok = valid_rows(vectors)
        for row, key in enumerate(keys):
            if ok[row]:
                self._remember(key, vectors[row].astype(np.float32))
        if not ok.all():
            keys = [k for k, good in zip(keys, ok) if good]
            vectors = np.ascontiguousarray(vectors[ok])
        if not keys or self.path is None or not self._writable:
            return
        seg = f"seg-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}"
        buf = io.BytesIO()
        np.save(buf, vectors, allow_pickle=False)
        data = buf.getvalue()
        header = (len(keys), vectors.shape[1], file_digest("", data), self.dtype.name)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            meta = self.path / "meta.json"
            if not meta.exists():
                atomic_write_json(meta, {"signature": self.signature, "namespace": self.namespace})
            with atomic_open(self.path / f"{seg}.npy", "wb") as fh:
                fh.write(data)
            stored_as = "" if self.dtype == np.float32 else f" dtype={self.dtype.name}"  # float32: as before
            head = "{} rows={} dim={} blake2b={}".format(SEGMENT_MAGIC, *header[:3]) + stored_as
            atomic_write_text(self.path / f"{seg}.keys", head + "\n" + "\n".join(keys) + "\n")
        except OSError as exc:
            (self.path / f"{seg}.npy").unlink(missing_ok=True)
            self._writable = False
            cache_write_failed(self.path / f"{seg}.npy", exc)
            return
        self._segments.add(seg)
        self._headers[seg] = header
        for row, key in enumerate(keys):
            self._index[key] = (seg, row)

    def compact(self) -> None:
        """Merge every intact segment into one (fewer files to open; same entries)."""
        self._scan()
        old = sorted(self._segments)
        if len(old) < 2 or self.path is None:
            return
        by_segment: dict[str, list[tuple[str, int]]] = {}
        for key, (seg, row) in self._index.items():
            by_segment.setdefault(seg, []).append((key, row))
        keys: list[str] = []
        parts: list[np.ndarray] = []
        for seg, items in sorted(by_segment.items()):
            rows = self._rows(seg, [r for _, r in items])
            if rows is not None:
                keys.extend(k for k, _ in items)
                parts.append(rows)
        if not keys:
            return
        self._index.clear()
        self._segments.clear()
        self._headers.clear()
        self._arrays.clear()
        self.put_many(keys, np.concatenate(parts))
        if not self._writable:
            return  # the merged segment was not written: keep the old ones
        for seg in old:  # after the merged segment is committed: never a moment without the entries
            for suffix in (".keys", ".npy"):
                (self.path / f"{seg}{suffix}").unlink(missing_ok=True)
