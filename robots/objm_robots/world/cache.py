"""On-disk cache of rendered images, keyed by a hash of everything that decides them.

A key covers the render code's version, pybullet's version, the table, the appearance
(texture files by their bytes), the camera and every object (its catalogue signature,
which hashes the asset file's bytes, and its pose). Anything else cannot change the
pixels, so a key that exists on disk can be read instead of rendered.

Integrity: each ``.npz`` carries, in its zip comment (``objm-render 1 blake2b=<hex>``,
written in the same atomic rename as the arrays), the digest of its key and of every
array's name, dtype, shape and bytes (:func:`objm.io.checksums.arrays_digest`). A
file that fails it (no comment, as a rewritten ``np.savez`` has; other pixels; an entry
copied under another key; missing arrays; not a zip) is a damaged entry: :meth:`RenderCache.load`
returns ``None`` (one warning per cache), so the scene is rendered again and the file
replaced. A cache folder that cannot be written means no cache (one warning); a failed
write (disk full) skips the entry with one warning and turns storing off for the run.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from objm.io.checksums import arrays_digest
from objm.io.atomic import atomic_open
from objm.paths import CacheFolder
from objm_robots.world.appearance import Appearance
from objm_robots.world.camera import Camera
from objm_robots.world.catalogue import Catalogue
from objm_robots.world.scene import SceneSpec, Table

__all__ = ["RENDER_VERSION", "render_key", "RenderCache"]


#: The zip comment of an entry: this prefix, then the digest.
_COMMENT = b"objm-render 1 blake2b="
#: Hex digits of the digest (:func:`objm.io.checksums.arrays_digest`: blake2b-128) and bytes of a zip's
#: end-of-central-directory record before its comment.
_DIGEST_HEX, _EOCD_SIZE = 32, 22

#: Bump when anything that changes rendered pixels changes (renderer call, table, shading).
RENDER_VERSION = 1


def render_key(
    catalogue: Catalogue, table: Table, scene: SceneSpec, camera: Camera, appearance: Appearance
) -> str:
    """The cache key of one render.

    Args:
        catalogue: the catalogue the scene's instances come from.
        table: the table.
        scene: the objects and their poses.
        camera: the camera.
        appearance: table texture and colour, background and lighting.

    Returns:
        A sha256 hex digest.
    """
    data = {
        "version": RENDER_VERSION,
        "pybullet": _pybullet_version(),
        "table": table.to_dict(),
        "appearance": appearance.to_dict(),
        "camera": camera.to_dict(),
        "objects": [{**o, "signature": catalogue.instance(o["instance"]).signature()} for o in scene.to_dict()],
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


class RenderCache(CacheFolder):
    """A folder of ``<key[:2]>/<key>.npz`` files of named arrays, written atomically, checksummed.

    Args:
        root: the folder; ``None`` is ``cache_dir("sim", "renders")``, resolved on first
            use (so ``$OBJM_CACHE_DIR`` set after construction still counts). A folder
            that cannot be written means no cache (:attr:`root` is ``None``).
    """

    parts = ("sim", "renders")
    entry, again, again_silently = "render cache entry", "rendering it again", "re-rendered silently"

    def path(self, key: str) -> Path | None:
        """The file of ``key`` (``None`` without a cache)."""
        return None if self.root is None else self.root / key[:2] / f"{key}.npz"

    def load(self, key: str, names: tuple[str, ...] = ()) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key``, or ``None`` if absent, unreadable or damaged.

        Args:
            key: the entry's key.
            names: arrays the caller needs; an entry without one of them is damaged.

        Returns:
            name → array, only for an entry whose checksum matches.
        """
        path = self.path(key)
        if path is None or not path.is_file():
            return None
        try:
            with zipfile.ZipFile(path) as zf:
                comment = zf.comment
                arrays = {}
                for member in zf.namelist():
                    with zf.open(member) as fh:
                        arrays[member.removesuffix(".npy")] = np.lib.format.read_array(fh, allow_pickle=False)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
            return self._damaged(path, f"unreadable ({type(exc).__name__})")
        if not comment.startswith(_COMMENT):
            return self._damaged(path, "no checksum")
        if comment[len(_COMMENT):].decode("ascii", "replace") != arrays_digest(key, arrays):
            return self._damaged(path, "checksum mismatch")
        if missing := [n for n in names if n not in arrays]:
            return self._damaged(path, f"no array {', '.join(missing)}")
        return arrays

    def stamp(self, key: str) -> tuple[str, int] | None:
        """Which file is stored under ``key``: its checksum (from the zip comment) and its size in bytes.

        Cheap (reads the file's last 76 bytes, not its arrays), so a cache derived from a
        render (``sim``'s problem cache: crops cut from it) can tell whether the render entry
        is still the file it was cut from. It says nothing about the arrays' integrity:
        :meth:`load` checks those.

        Returns:
            ``(checksum, size)``, or ``None`` when there is no entry or it has no objm checksum.
        """
        root = self.root
        if root is None:
            return None
        n = _EOCD_SIZE + len(_COMMENT) + _DIGEST_HEX
        try:  # plain system calls: this runs twice for every problem a warm run reads
            fd = os.open(os.path.join(root, key[:2], f"{key}.npz"), os.O_RDONLY | getattr(os, "O_BINARY", 0))
        except OSError:
            return None
        try:
            size = os.fstat(fd).st_size
            if size < n:
                return None
            os.lseek(fd, size - n, os.SEEK_SET)
            tail = os.read(fd, n)
        except OSError:
            return None
        finally:
            os.close(fd)
        # The end-of-central-directory record, then the comment, which ends the file.
        if tail[:4] != b"PK\x05\x06" or int.from_bytes(tail[20:22], "little") != n - _EOCD_SIZE \
                or tail[_EOCD_SIZE:_EOCD_SIZE + len(_COMMENT)] != _COMMENT:
            return None
        return tail[_EOCD_SIZE + len(_COMMENT):].decode("ascii", "replace"), size

    def save(self, key: str, **arrays: np.ndarray) -> Path | None:
        """Store arrays and their checksum under ``key`` (temp file in the same folder, then ``os.replace``).

        A failed write (disk full, read-only folder) stores nothing, warns once and turns
        storing off for this cache: the caller goes on.

        Returns:
            The file written, or ``None``.
        """
        path = self.path(key)
        if path is None or not self._writable:
            return None
        arrays = {name: np.ascontiguousarray(arr) for name, arr in arrays.items()}
        digest = arrays_digest(key, arrays)
        # np.savez_compressed uses zlib level 6; level 1 is ~3x faster for ~10% more bytes.
        # No fsync: a cache entry lost in a crash is simply rendered again.
        try:
            with atomic_open(path, "wb", fsync=False) as fh, \
                    zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
                for name, arr in arrays.items():
                    with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, arr, allow_pickle=False)
                zf.comment = _COMMENT + digest.encode("ascii")
        except OSError as exc:
            self._write_failed(path, exc)
            return None
        return path


@lru_cache(maxsize=1)
def _pybullet_version() -> str:
    try:
        return metadata.version("pybullet")
    except metadata.PackageNotFoundError:  # pragma: no cover - pybullet built from source
        return "unknown"
