"""PyBullet, imported without the "pybullet build time: …" banner its C code prints.

The banner is written by PyBullet's C extension straight to the process's file
descriptors at import, so Python's ``sys.stdout``/``sys.stderr`` cannot catch it: the
import runs with descriptors 1 and 2 pointed at ``/dev/null`` and restored afterwards.
Every module of objm that uses PyBullet imports it from here::

    from objm_robots.world.quiet_pybullet import pybullet as p
"""

from __future__ import annotations

import os
import sys
from types import ModuleType

__all__ = ["import_pybullet", "pybullet"]


def _flush_c_stdio() -> None:
    """Flush the C library's stdio buffers (a banner buffered for a pipe must go to /dev/null)."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to call (not Linux/macOS)
        pass


def import_pybullet() -> ModuleType:
    """``import pybullet`` with the C banner silenced at the file-descriptor level.

    Returns:
        The ``pybullet`` module (the one already imported, where it is).
    """
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    saved: list[tuple[int, int]] = []
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # a descriptor that is closed: nothing to silence there
                continue
            os.dup2(devnull, fd)
        import pybullet as module

        _flush_c_stdio()
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return module


pybullet = import_pybullet()
