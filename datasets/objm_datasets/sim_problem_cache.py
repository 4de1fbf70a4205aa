"""On-disk cache of built ``sim`` problems: each problem's crops (pixels, masks, boxes), keys and ground truth.

Why: with a warm render cache, building a problem still meant planning both scenes, reading
two whole renders (RGB, depth and segmentation: ~700 KB, zlib-decompressed and checksummed)
and cutting ~16 crops out of them — about 10 ms a problem, ten times the colour-histogram
matcher's own work. A problem's crops are ~60 KB, so they are kept as they are
(uncompressed: reading and checking them is cheaper than inflating them) and a warm
problem is one small file read.

Key: the caller's (:meth:`objm_datasets.sim.SimDataset.problem_key`): a hash of everything
that decides problem ``i`` — the dataset's settings, seed and index, the catalogue's
fingerprint, the library versions, and the source code of the modules that plan, render-key
and cut problems (:func:`source_digest`), so that no code change can serve a stale problem.

Format: one file per problem, ``<generation>/<hash[:2]>/<hash>.problem`` for a key
``"<generation>/<hash>"`` (the generation hashes the code and versions, so each version of
objm fills a folder of its own and an old one can be deleted whole)::

    b"objm-problem 1\\n"
    header length  (8 bytes, little-endian)
    header         (UTF-8 JSON: id, match_by, meta, the renders it came from, per side the
                    crops' key, label, instance, height, width and box)
    payload        (every crop's H×W×3 uint8 image, source then target, in order; then every
                    crop's H×W mask, in the same order, as one packed bit string)
    digest         (32 hex digits: blake2b-128 of the key and every byte before it)

Integrity (as the render cache's): an entry is served only if its digest matches (which
binds it to its key: an entry copied under another name fails), its header parses and its
payload has exactly the bytes the header describes. A damaged entry is treated as absent —
the problem is built again the slow way and the file replaced — with one warning per cache.
The renders a problem was cut from are recorded (key, checksum, size), and the caller serves
the entry only while those render entries are the same files (:meth:`RenderCache.stamp
<objm_robots.world.cache.RenderCache.stamp>`): a render entry replaced, removed or damaged
means the problem is rebuilt from the render path, which re-renders a damaged render.
A folder that cannot be written means no problem cache; a failed write (disk full) skips
the entry with one warning and turns storing off for the run.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import logging
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from objm.io.atomic import atomic_open
from objm.paths import CacheFolder
from objm.types import Crop

__all__ = ["ProblemCache", "CachedProblem", "RenderStamp", "source_digest", "library_versions"]

log = logging.getLogger("objm.cache")

_MAGIC = b"objm-problem 1\n"
_DIGEST_LEN = 32  # hex digits of blake2b-128
_SUFFIX = ".problem"

#: (render key, render entry checksum, render entry size in bytes): which render file a problem was cut from.
RenderStamp = tuple[str, str, int]


@dataclass(frozen=True)
class CachedProblem:
    """A problem read back from the cache (everything but the labels, which the dataset knows).

    Attributes:
        id: the problem id.
        match_by: ``"instance"`` or ``"label"``.
        meta: the problem's ``meta``.
        source: the source crops, in order.
        target: the target crops, in order.
        renders: the render entries the crops were cut from (:data:`RenderStamp`).
    """

    id: str
    match_by: str
    meta: dict
    source: list[Crop]
    target: list[Crop]
    renders: list[RenderStamp]


@lru_cache(maxsize=None)
def source_digest(modules: tuple[str, ...]) -> str | None:
    """blake2b-128 of the source files of ``modules`` (imported if needed), in order.

    Part of the problem cache's key: editing any module that decides a problem (planning,
    render keys, crop geometry) gives new keys, so an old entry is never served for new code.

    Returns:
        32 hex digits, or None when a module's source cannot be read (then nothing is cached).
    """
    h = hashlib.blake2b(digest_size=16)
    for name in modules:
        try:
            path = getattr(importlib.import_module(name), "__file__", None)
            data = Path(path).read_bytes() if path and path.endswith(".py") else None
        except (ImportError, OSError):
            data = None
        if data is None:
            log.debug("problem cache off: the source of %s cannot be read", name)
            return None
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


@lru_cache(maxsize=1)
def library_versions() -> dict[str, str]:
    """The versions of what else decides a problem: numpy (its generators draw the plans), pybullet
    (object footprints, textures) and Python. Part of the problem cache's key."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("numpy", "pybullet"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # pragma: no cover - built from source
            out[dist] = "unknown"
    return out


def _crop_rows(crops: list[Crop]) -> list[list]:
    rows = []
    for c in crops:
        h, w = c.mask.shape
        rows.append([c.key, c.label, c.instance, int(h), int(w), None if c.box is None else [int(v) for v in c.box]])
    return rows


class ProblemCache(CacheFolder):
    """A folder of ``<generation>/<hash[:2]>/<hash>.problem`` files (see the module docstring), atomic, checksummed.

    Args:
        root: the folder; ``None`` is ``cache_dir("sim", "problems")``, resolved on first use.
            A folder that cannot be written means no cache (:attr:`root` is ``None``).
    """

    parts = ("sim", "problems")
    entry, again, again_silently = "problem cache entry", "building the problem again", "rebuilt silently"

    def path(self, key: str) -> Path | None:
        """The file of ``key`` (``"<generation>/<hash>"``; ``None`` without a cache)."""
        return None if self.root is None else Path(self._file(str(self.root), key))

    @staticmethod
    def _file(root: str, key: str) -> str:
        generation, _, name = key.rpartition("/")
        return os.path.join(root, generation, name[:2], name + _SUFFIX)

    # ------------------------------------------------------------------ reading
    def load(self, key: str) -> CachedProblem | None:
        """The problem stored under ``key``, or ``None`` if absent or damaged (one warning per cache).

        Every byte is checked (the digest) before any is used; the crops' arrays are views
        of one writable buffer (images) and fresh arrays (masks).
        """
        root = self.root
        if root is None:
            return None
        path = self._file(str(root), key)  # a str, not a Path: this runs for every problem of a warm run
        try:
            with open(path, "rb") as fh:
                data = bytearray(os.fstat(fh.fileno()).st_size)
                got = fh.readinto(data)
        except FileNotFoundError:
            return None
        except OSError as exc:
            return self._damaged(path, f"unreadable ({type(exc).__name__})")
        if got != len(data):
            return self._damaged(path, "truncated while reading")
        view = memoryview(data)
        body = len(data) - _DIGEST_LEN
        head = len(_MAGIC) + 8
        if body < head or bytes(view[:len(_MAGIC)]) != _MAGIC:
            return self._damaged(path, "not a problem entry")
        h = hashlib.blake2b(key.encode() + b"\0", digest_size=16)
        h.update(view[:body])
        if h.hexdigest().encode() != bytes(view[body:]):
            return self._damaged(path, "checksum mismatch")
        try:
            return self._decode(data, view, head, body)
        except (ValueError, KeyError, TypeError, IndexError) as exc:  # a digest-valid entry of another format
            return self._damaged(path, f"unreadable: {type(exc).__name__}: {exc}")

    @staticmethod
    def _decode(data: bytearray, view: memoryview, head: int, body: int) -> CachedProblem:
        n_header = int.from_bytes(view[len(_MAGIC):head], "little")
        header = json.loads(bytes(view[head:head + n_header]).decode("utf-8"))
        rows = [*header["source"], *header["target"]]
        pixels = sum(r[3] * r[4] for r in rows)
        start = head + n_header
        if start + 3 * pixels + (pixels + 7) // 8 != body:
            raise ValueError("payload size differs from what its header says")
        images = np.frombuffer(data, dtype=np.uint8, count=3 * pixels, offset=start)
        masks = np.unpackbits(np.frombuffer(data, dtype=np.uint8, offset=start + 3 * pixels, count=body - start
                                            - 3 * pixels), count=pixels).view(bool)
        crops, offset = [], 0
        for key, label, instance, h, w, box in rows:
            n = h * w
            crops.append(Crop(image=images[3 * offset:3 * (offset + n)].reshape(h, w, 3),
                              mask=masks[offset:offset + n].reshape(h, w), label=label, instance=instance,
                              key=key, box=None if box is None else tuple(box)))
            offset += n
        n_source = len(header["source"])
        renders = [(str(k), str(d), int(s)) for k, d, s in header["renders"]]
        return CachedProblem(id=header["id"], match_by=header["match_by"], meta=header["meta"],
                             source=crops[:n_source], target=crops[n_source:], renders=renders)

    # ------------------------------------------------------------------ writing
    def save(self, key: str, problem_id: str, match_by: str, meta: dict, source: list[Crop], target: list[Crop],
             renders: list[RenderStamp]) -> Path | None:
        """Store one problem under ``key`` (temp file in the same folder, then ``os.replace``).

        A failed write (disk full, read-only folder) stores nothing, warns once and turns
        storing off for this cache: the caller goes on.

        Returns:
            The file written, or ``None``.
        """
        path = self.path(key)
        if path is None or not self._writable:
            return None
        header = json.dumps({"id": problem_id, "match_by": match_by, "meta": meta,
                             "renders": [list(r) for r in renders],
                             "source": _crop_rows(source), "target": _crop_rows(target)},
                            separators=(",", ":")).encode("utf-8")
        crops = (*source, *target)
        parts = [_MAGIC, len(header).to_bytes(8, "little"), header]
        parts += [np.ascontiguousarray(c.image, dtype=np.uint8).tobytes() for c in crops]
        if crops:
            parts.append(np.packbits(np.concatenate([np.asarray(c.mask, dtype=bool).ravel() for c in crops])).tobytes())
        blob = b"".join(parts)
        digest = hashlib.blake2b(key.encode() + b"\0", digest_size=16)
        digest.update(blob)
        try:
            # No fsync: an entry lost in a crash is simply built again.
            with atomic_open(path, "wb", fsync=False) as fh:
                fh.write(blob)
                fh.write(digest.hexdigest().encode("ascii"))
        except OSError as exc:
            self._write_failed(path, exc)
            return None
        return path
