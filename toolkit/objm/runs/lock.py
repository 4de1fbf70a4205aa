"""One run at a time per run directory: an exclusive, non-blocking lock on ``.objm.lock`` inside it.

The lock is ``fcntl.flock`` on a file in the directory; the holder writes its pid, host,
start time and command line into that file, so that a second run into the same directory
stops at once with one line saying who holds it. The kernel drops a flock when its
process dies, so a killed run never leaves the directory locked. A lock still held but
recorded by a pid that no longer runs on this host (a child that inherited the lock
outlived its parent) is taken over. Where the file system has no flock (some network
mounts), the recorded pid is checked instead.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import socket
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from objm.errors import OutputError

__all__ = ["LOCK", "run_dir_lock", "lock_holder"]

log = logging.getLogger("objm.run")

LOCK = ".objm.lock"
_NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def lock_holder(path: str | os.PathLike) -> dict[str, Any] | None:
    """What the lock file of run directory ``path`` says about its holder (None if unreadable)."""
    try:
        data = json.loads((Path(path) / LOCK).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _stale(holder: dict[str, Any] | None) -> bool:
    """A holder recorded on this host whose pid no longer runs."""
    if not holder or holder.get("host") != socket.gethostname():
        return False
    pid = holder.get("pid")
    return isinstance(pid, int) and pid > 0 and pid != os.getpid() and not _alive(pid)


def _busy(run_dir: Path, holder: dict[str, Any] | None) -> OutputError:
    if holder:
        who = (f"pid {holder.get('pid')} on host {holder.get('host')}, started {holder.get('started')}, "
               f"command: {holder.get('command')}")
    else:
        who = "a process that has not yet recorded itself"
    return OutputError(f"the run directory {run_dir} is in use by another objm run ({who})",
                       hint="wait for it to finish, or choose another hydra.run.dir=DIR")


@contextmanager
def run_dir_lock(run_dir: str | os.PathLike, command: str | None = None) -> Iterator[None]:
    """Hold the run directory's lock for the block.

    Args:
        run_dir: the run directory (must exist).
        command: the command line to record (default: ``sys.argv``).

    Raises:
        OutputError: another live process holds it (the message names pid, host, start
            time and command), or the lock file cannot be created.
    """
    import fcntl

    run_dir = Path(run_dir)
    path = run_dir / LOCK
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
          "command": command if command is not None else " ".join(sys.argv)[:300]}
    fd = -1
    for _ in range(5):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0),
                         0o644)
        except OSError as exc:
            raise OutputError(f"cannot create the lock file {path}: {exc.strerror or exc}",
                              hint="choose another hydra.run.dir=DIR") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = lock_holder(run_dir)
            os.close(fd)
            fd = -1
            if _stale(holder):
                log.warning("taking over the lock of %s from pid %s, which no longer runs", run_dir, holder["pid"])
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
                continue
            raise _busy(run_dir, holder) from None
        except OSError as exc:
            if exc.errno not in _NO_FLOCK:
                os.close(fd)
                raise OutputError(f"cannot lock {path}: {exc.strerror or exc}") from exc
            holder = lock_holder(run_dir)  # no flock here: trust a live recorded pid
            if holder and holder.get("pid") != os.getpid() and not _stale(holder) \
                    and (holder.get("host") != me["host"] or _alive(int(holder.get("pid", 0)))):
                os.close(fd)
                raise _busy(run_dir, holder) from None
        try:  # the file may have been replaced (a takeover) between open and lock: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
        fd = -1
    if fd < 0:
        raise _busy(run_dir, lock_holder(run_dir))
    try:
        os.ftruncate(fd, 0)
        os.write(fd, (json.dumps(me) + "\n").encode("utf-8"))
    except OSError:
        pass  # the lock holds without the note; a second run then names no holder
    try:
        yield
    finally:
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                path.unlink()
        except OSError:
            pass
        os.close(fd)
