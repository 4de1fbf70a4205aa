"""Atomic file writes: a reader never sees a half-written file.

Each writer writes a temporary file in the destination's folder, flushes it to disk
and renames it over the destination (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Callable, Hashable, Iterator

__all__ = ["atomic_open", "atomic_write_text", "atomic_write_json", "append_line", "write_all", "read_appended_records"]


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, fsync: bool = True) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` only when the block ends without error.

    Args:
        path: destination file.
        mode: ``"w"`` (text, UTF-8) or ``"wb"`` (binary).
        fsync: flush to the disk before the rename (results); caches that can be
            rebuilt may skip it for speed.

    Yields:
        The open temporary file.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports 'w' and 'wb', not {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    # mkstemp creates 0600; give the file the permissions a plain open() would.
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as fh:
        fh.write(text)


def atomic_write_json(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def append_line(path: str | os.PathLike, line: str) -> None:
    """Append one line to a log-like file (e.g. ``problems.jsonl``) and flush it to disk.

    A crash can leave at most a truncated last line, which readers of such files skip. A
    failed write (disk full) is cut back off the file, so the lines before it stay whole.

    Raises:
        OutputError: the line cannot be written (an ``OSError`` too), naming the file.
    """
    from objm.errors import OutputError

    data = (line.rstrip("\n") + "\n").encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        start = os.fstat(fd).st_size
        write_all(fd, data)
    except OSError as exc:
        try:
            os.ftruncate(fd, start)
        except OSError:
            pass
        why = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        raise OutputError(f"cannot write {path}: {why}; the lines written before are kept",
                          hint="free space, then rerun the same command to resume") from exc
    finally:
        os.close(fd)


def write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to the file descriptor ``fd`` and flush it to disk."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


def read_appended_records(path: str | os.PathLike, key: Callable[[dict[str, Any]], Hashable],
                          valid: Callable[[dict[str, Any]], bool]) -> dict[Hashable, dict[str, Any]]:
    """The records of a JSON-lines file written with :func:`append_line`, by ``key``.

    A line that is not JSON (a run killed mid-write), not a valid record, or repeated
    under an earlier key is dropped, and then the file is rewritten atomically without
    it, so that later appends start on a clean line.

    Args:
        path: the file (absent = no records).
        key: a record's key (``problems.jsonl``: its problem id).
        valid: whether a decoded dict is a complete record.

    Returns:
        key → record (the last one under a repeated key).
    """
    path = Path(path)
    if not path.exists():
        return {}
    good: dict[Hashable, dict[str, Any]] = {}
    lines = path.read_text(encoding="utf-8").splitlines()
    for line in lines:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict) and valid(record):
            good[key(record)] = record
    if len(good) != len(lines):
        atomic_write_text(path, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in good.values()))
    return good


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")
