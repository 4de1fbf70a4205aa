"""Checksums for objm's rebuildable caches (embedding segments, rendered scenes).

A cache entry carries the digest of its own bytes, written in the same atomic rename as
the entry, and is checked when read: an entry that fails is treated as absent
(recomputed), never served. See :mod:`objm.embedding.cache` and
:mod:`objm_robots.world.cache` for the formats.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["SEGMENT_MAGIC", "SEGMENT_DTYPES", "DamagedSegment", "file_digest", "arrays_digest", "valid_rows",
           "parse_segment_header"]

#: First words of an embedding segment's ``.keys`` header (and its format version).
SEGMENT_MAGIC = "#objm-seg 2"


class DamagedSegment(Exception):
    """A cache entry failed its integrity check (internal: the entry is dropped, not raised to users)."""


def file_digest(path: str | os.PathLike | None, data: bytes | None = None) -> str:
    """blake2b-128 of a file's bytes (read in 1 MiB blocks), or of ``data`` when given.

    Returns:
        32 hex digits.
    """
    h = hashlib.blake2b(digest_size=16)
    if data is not None:
        h.update(data)
        return h.hexdigest()
    with open(path, "rb") as fh:  # type: ignore[arg-type]
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def arrays_digest(key: str, arrays: Mapping[str, np.ndarray]) -> str:
    """blake2b-128 of named arrays (names, dtypes, shapes and bytes) bound to an entry key.

    Binding the key means an entry copied under another entry's name fails too.

    Args:
        key: the entry's cache key.
        arrays: name → array.

    Returns:
        32 hex digits.
    """
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{key}\0".encode())
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{arr.dtype.str}|{arr.shape}\0".encode())
        h.update(memoryview(arr).cast("B") if arr.size else b"")
    return h.hexdigest()


def valid_rows(vectors: np.ndarray) -> np.ndarray:
    """Which rows of an embedding matrix may be cached and served: finite and not all zeros.

    Returns:
        One bool per row (all False when ``vectors`` is not 2-D).
    """
    vectors = np.asarray(vectors)
    if vectors.ndim != 2:
        return np.zeros(len(vectors), dtype=bool)
    return np.isfinite(vectors).all(axis=1) & (vectors != 0).any(axis=1)


#: Storage types an embedding segment may hold (a header without ``dtype=`` holds float32).
SEGMENT_DTYPES = ("float32", "float16")


def parse_segment_header(line: str, with_dtype: bool = False) -> tuple[Any, ...]:
    """``(rows, dim, digest)`` of an embedding segment's ``.keys`` header line.

    The header is ``#objm-seg 2 rows=<n> dim=<d> blake2b=<hex>``, plus ``dtype=float16`` for a
    segment stored in half precision (none: float32).

    Args:
        line: the header line.
        with_dtype: also return the storage type: ``(rows, dim, digest, dtype)``.

    Raises:
        DamagedSegment: the line is not such a header (damaged, or an older objm's layout).
    """
    parts = line.split()
    if " ".join(parts[:2]) != SEGMENT_MAGIC or len(parts) not in (5, 6):
        raise DamagedSegment("no checksum header (damaged, or written by an older objm)")
    try:
        fields = dict(p.split("=", 1) for p in parts[2:])
        dtype = fields.pop("dtype", "float32")
        if dtype not in SEGMENT_DTYPES or set(fields) != {"rows", "dim", "blake2b"}:
            raise ValueError(dtype)
        header = int(fields["rows"]), int(fields["dim"]), fields["blake2b"]
    except (KeyError, ValueError):
        raise DamagedSegment(f"unreadable checksum header {line!r}") from None
    return (*header, dtype) if with_dtype else header
