"""Where objm keeps things on disk: the shared cache and the shipped config tree.

Cache-folder faults are one line, never a traceback: ``$OBJM_CACHE_DIR`` naming a file
is a :class:`~objm.errors.ConfigError`; a folder that cannot be created raises
:class:`~objm.errors.OutputError` from :func:`cache_dir`, while the rebuildable caches
(renders, embeddings) ask :func:`writable_cache_dir` and run without a cache after one
warning. A failed write of a cache entry (disk full, ``ENOSPC``) goes through
:func:`cache_write_failed`: the entry is skipped with one warning and the run goes on.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from objm.errors import ConfigError, OutputError

__all__ = ["cache_root", "check_cache_root", "cache_dir", "writable_cache_dir", "cache_write_failed", "CacheFolder",
           "config_dir"]

log = logging.getLogger("objm.cache")

#: Cache folders already warned about in this process (one warning each).
_warned: set[str] = set()


def cache_root() -> Path:
    """The cache's root folder (not created): ``$OBJM_CACHE_DIR``, ``$XDG_CACHE_HOME/objm`` or ``~/.cache/objm``."""
    root = os.environ.get("OBJM_CACHE_DIR")
    if root:
        return Path(root).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "objm"


def _where() -> str:
    """How the user set the cache root, for messages."""
    root = os.environ.get("OBJM_CACHE_DIR")
    return f"OBJM_CACHE_DIR={root}" if root else f"the default cache folder {cache_root()} (OBJM_CACHE_DIR is unset)"


def check_cache_root() -> None:
    """Fail early (before a run writes anything) when the cache root is a file; creates nothing.

    Raises:
        ConfigError: ``$OBJM_CACHE_DIR`` (or the default root, or a folder above it) is a file.
    """
    _check_not_a_file(cache_root())


def _check_not_a_file(path: Path) -> None:
    """ConfigError when ``path`` or a folder above it is an existing non-folder."""
    for p in (path, *path.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise ConfigError(
                    f"{_where()}: {p} is a file, not a folder; set OBJM_CACHE_DIR to a folder "
                    "(it is created if absent), or unset it to use ~/.cache/objm")
            return


def cache_dir(*parts: str) -> Path:
    """The on-disk cache (rendered scenes, embeddings, weights), created on demand.

    ``$OBJM_CACHE_DIR`` wins; otherwise ``$XDG_CACHE_HOME/objm``, else ``~/.cache/objm``.

    Args:
        parts: sub-folders inside the cache, e.g. ``cache_dir("sim", "scenes")``.

    Returns:
        The folder's path (it exists on return).

    Raises:
        ConfigError: the cache root (or a folder on the way) is a file.
        OutputError: the folder cannot be created (permissions, read-only disk).
    """
    path = cache_root().joinpath(*parts)
    _check_not_a_file(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"cannot create the objm cache folder {path} ({_where()}): {exc.strerror or exc}; "
            "set OBJM_CACHE_DIR to a writable folder") from None
    return path


def writable_cache_dir(*parts: str) -> Path | None:
    """Like :func:`cache_dir`, for caches that can be rebuilt: ``None`` when it cannot be written.

    A folder that cannot be created or written (read-only, other owner, read-only disk)
    means running without that cache; this is logged once per cache root and process.

    Args:
        parts: sub-folders inside the cache.

    Returns:
        The folder (it exists and is writable), or ``None``.

    Raises:
        ConfigError: the cache root (or a folder on the way) is a file.
    """
    path = cache_root().joinpath(*parts)
    _check_not_a_file(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(13, "Permission denied")
    except OSError as exc:
        _warn_once(f"the objm cache folder {path} is not writable ({exc.strerror or exc}; {_where()}): "
                   "running without the cache, so nothing is reused or stored; set OBJM_CACHE_DIR "
                   "to a writable folder to cache renders and embeddings")
        return None
    return path


def cache_write_failed(path: str | os.PathLike, exc: OSError) -> None:
    """Report (once per cache root and process) a cache entry that could not be written.

    The caller skips the entry and goes on: a cache is rebuildable.

    Args:
        path: the entry that was being written.
        exc: the error (``ENOSPC``, ``EACCES``, ``EROFS``…).
    """
    _warn_once(f"cannot write the cache entry {path}: {exc.strerror or exc}; the entry is skipped "
               "(the run goes on, and entries missing from the cache are computed again next time)",
               key=str(cache_root()) + "|write")


class CacheFolder:
    """What an on-disk cache of checksummed, rebuildable entries shares (the sim render cache,
    the sim problem cache): its folder, resolved on first use; no cache where it cannot be
    written; a damaged entry counted and warned about once; a failed write that turns storing off.

    Subclasses name their folder (:attr:`parts`) and, for the warning, what an entry is and what
    is done again (:attr:`entry`, :attr:`again`, :attr:`again_silently`).

    Args:
        root: the folder; ``None`` is ``cache_dir(*parts)``, resolved on first use (so
            ``$OBJM_CACHE_DIR`` set after construction still counts). A folder that cannot
            be written means no cache (:attr:`root` is ``None``).
    """

    parts: tuple[str, ...] = ()
    entry = "cache entry"
    again = "computing it again"
    again_silently = "computed again silently"

    def __init__(self, root: str | os.PathLike | None = None) -> None:
        self._root = Path(root) if root is not None else None
        self._resolved = root is not None
        if root is None:
            check_cache_root()  # OBJM_CACHE_DIR naming a file fails here, before a run writes anything
        self._writable = True
        self._warned = False
        self.damaged = 0  # entries that failed their check (made again)

    @property
    def root(self) -> Path | None:
        """The cache folder, or ``None`` when it cannot be written (no cache)."""
        if not self._resolved:
            self._resolved = True
            self._root = writable_cache_dir(*self.parts)
        return self._root

    def _damaged(self, path: str | os.PathLike, why: str) -> None:
        """Count a damaged entry; warn the first time, later ones at debug level."""
        self.damaged += 1
        (log.debug if self._warned else log.warning)(
            "%s %s is damaged (%s): %s%s", self.entry, path, why, self.again,
            "" if self._warned else f" (further damaged entries of this cache are {self.again_silently})")
        self._warned = True

    def _write_failed(self, path: str | os.PathLike, exc: OSError) -> None:
        """A write that failed: store nothing more in this cache (reported once, :func:`cache_write_failed`)."""
        self._writable = False
        cache_write_failed(path, exc)


def _warn_once(message: str, key: str | None = None) -> None:
    key = key or str(cache_root())
    if key in _warned:
        log.debug("%s", message)
        return
    _warned.add(key)
    log.warning("%s", message)


def config_dir() -> Path:
    """The shipped Hydra config tree (``conf/`` in a checkout, ``objm_conf`` when installed)."""
    import objm_conf  # a data package: conf/ mapped by pyproject, in editable and wheel installs

    return Path(objm_conf.__file__).resolve().parent
