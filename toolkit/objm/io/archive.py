"""Safe zip extraction: every byte lands inside the destination, or nothing does.

:func:`extract_zip` (re-exported by :mod:`objm.io.download`) checks the whole member list
before it writes anything, refusing

- names that are absolute (``/x``, ``C:x``), hold a ``..`` component or a backslash, or
  resolve to the destination folder itself (``.``, ``./``);
- symbolic links (a member whose mode, ``external_attr >> 16``, is ``S_IFLNK``);
- two members with one name, and a name used both as a file and as a folder
  (``f`` and ``f/g.txt``);
- archives whose members add up to more than the cap uncompressed (a zip bomb); the
  bytes actually written are counted too, in case a header lies. The cap is
  ``max_bytes`` (or ``$OBJM_MAX_EXTRACT_BYTES``) when given; by default it is 64 GiB,
  and, for an archive that would unpack to over 100 MiB, also 100 times the archive's
  own size (real data compresses far less: LVIS's JSON a few times, APC's PNGs hardly;
  a zip of zeros about 1000×).

Members are then written into a private folder created inside the destination
(``.objm-extract-<pid>-<random>``, mode 0700), every file opened with
``O_CREAT | O_EXCL | O_NOFOLLOW`` and every folder walked with ``O_DIRECTORY |
O_NOFOLLOW``, so no pre-existing symbolic link is ever followed; only when every member
has been written and checked are the files renamed into place. A failure removes that
folder and leaves the destination as it was.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path

from objm.errors import ConfigError, DataError

__all__ = ["extract_zip", "DEFAULT_MAX_EXTRACT_BYTES", "DEFAULT_MAX_RATIO", "MAX_EXTRACT_ENV", "parse_byte_size",
           "max_extract_bytes"]

#: Default cap on an archive's total uncompressed size: 64 GiB. The archives objm fetches
#: are far below it (``lvis_v1_train.json.zip`` unpacks to about 1 GB); a zip bomb is not.
DEFAULT_MAX_EXTRACT_BYTES = 64 << 30
#: Environment variable that sets the cap instead of the defaults, e.g. ``200GiB``.
MAX_EXTRACT_ENV = "OBJM_MAX_EXTRACT_BYTES"
#: Default: no archive unpacks to more than this many times its own size, beyond a floor.
DEFAULT_MAX_RATIO = 100
_RATIO_FLOOR = 100 << 20

_CHUNK = 1 << 20
_STAGING_PREFIX = ".objm-extract-"
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}
_SIZE = re.compile(r"^\s*(\d+)\s*([kmgt]?)(?:i?b)?\s*$", re.IGNORECASE)
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW
_FILE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)


def parse_byte_size(value: object, name: str = "max_extract_bytes") -> int:
    """A byte count from an int or a text such as ``500MB``, ``64GiB``, ``2T`` (binary units).

    Args:
        value: the value given.
        name: the option's name, for the error.

    Returns:
        The count (>= 0).

    Raises:
        ConfigError: anything else (negative, fractional, a bool, other text).
    """
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return value
    match = _SIZE.match(value) if isinstance(value, str) else None
    if match is None:
        raise ConfigError(f"{name}={value!r} must be a byte count: a non-negative integer, optionally with "
                          f"K, M, G or T (binary units), e.g. {name}=200GiB")
    return int(match.group(1)) * _UNITS[match.group(2).lower()]


def max_extract_bytes(value: object = None, archive_size: int | None = None) -> int:
    """The cap on an archive's uncompressed size.

    Args:
        value: an explicit cap (int or e.g. ``"200GiB"``), or None.
        archive_size: the archive's size in bytes, for the default's ratio rule.

    Returns:
        ``value`` if given, else ``$OBJM_MAX_EXTRACT_BYTES`` if set, else 64 GiB — lowered
        to ``max(100 MiB, 100 × archive_size)`` when ``archive_size`` is known.
    """
    if value is not None:
        return parse_byte_size(value)
    env = os.environ.get(MAX_EXTRACT_ENV)
    if env is not None and env.strip():
        return parse_byte_size(env, MAX_EXTRACT_ENV)
    if archive_size is None:
        return DEFAULT_MAX_EXTRACT_BYTES
    return min(DEFAULT_MAX_EXTRACT_BYTES, max(_RATIO_FLOOR, DEFAULT_MAX_RATIO * archive_size))


def _fmt(n: int) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} bytes"


def _too_big(archive: Path, cap: int, member: str) -> DataError:
    return DataError(f"zip archive {archive} unpacks to more than {_fmt(cap)} (at member {member!r}): "
                     "refusing it as a possible zip bomb",
                     hint=f"if it is genuine, raise the cap: max_extract_bytes=SIZE or {MAX_EXTRACT_ENV}")


def _member_parts(archive: Path, info: zipfile.ZipInfo) -> tuple[str, ...]:
    """The member's path components below the destination, or a one-line refusal."""
    name = info.orig_filename if hasattr(info, "orig_filename") else info.filename

    def refuse(why: str) -> DataError:
        return DataError(f"refusing unsafe member {name!r} of zip archive {archive}: {why}",
                         hint="the archive is damaged or hostile; nothing was extracted")

    if "\x00" in name or "\\" in name:
        raise refuse("its name holds a backslash or a NUL character")
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise refuse("its name is absolute")
    parts = tuple(p for p in name.split("/") if p not in ("", "."))
    if ".." in parts:
        raise refuse("its name holds '..' and would be written outside the destination")
    if not parts:
        raise refuse("it resolves to the destination folder itself")
    if stat.S_ISLNK(info.external_attr >> 16):
        raise DataError(f"refusing symbolic link {name!r} in zip archive {archive}",
                        hint="the archive is damaged or hostile; nothing was extracted")
    return parts


def _plan(archive: Path, infos: list[zipfile.ZipInfo], cap: int) -> list[tuple[zipfile.ZipInfo, tuple[str, ...]]]:
    """Check every member before anything is written; return (member, parts) in archive order."""
    plan = []
    files: dict[tuple[str, ...], str] = {}
    dirs: dict[tuple[str, ...], str] = {}
    total = 0
    for info in infos:
        parts = _member_parts(archive, info)
        name = info.filename
        if info.is_dir():
            if parts in files:
                raise DataError(f"zip archive {archive}: member {name!r} is a folder but {files[parts]!r} "
                                "is a file of the same name")
            dirs.setdefault(parts, name)
        else:
            if parts in files:
                raise DataError(f"zip archive {archive}: member {name!r} appears twice")
            if parts in dirs:
                raise DataError(f"zip archive {archive}: member {name!r} is a file but {dirs[parts]!r} "
                                "needs a folder of the same name")
            files[parts] = name
            total += info.file_size
            if total > cap:
                raise _too_big(archive, cap, name)
        for k in range(1, len(parts)):
            parent = parts[:k]
            if parent in files:
                raise DataError(f"zip archive {archive}: member {name!r} needs a folder where member "
                                f"{files[parent]!r} is a file")
            dirs.setdefault(parent, name)
        plan.append((info, parts))
    return plan


class _Tree:
    """Open (and create) folders below one root fd, never following a symbolic link."""

    def __init__(self, root: Path, label: Path, archive: Path) -> None:
        self.fds: dict[tuple[str, ...], int] = {(): os.open(root, _DIR_FLAGS)}
        self.label, self.archive = label, archive

    def dir_fd(self, parts: tuple[str, ...], member: str, create: bool = True) -> int:
        if parts in self.fds:
            return self.fds[parts]
        parent = self.dir_fd(parts[:-1], member, create)
        if create:
            try:
                os.mkdir(parts[-1], 0o777, dir_fd=parent)
            except FileExistsError:
                pass
        try:
            fd = os.open(parts[-1], _DIR_FLAGS, dir_fd=parent)
        except OSError as exc:
            where = self.label.joinpath(*parts)
            why = "is a symbolic link" if stat.S_ISLNK(_lstat_mode(parent, parts[-1])) else \
                "is not a folder" if exc.errno in (errno.ENOTDIR, errno.ELOOP) else (exc.strerror or str(exc))
            raise DataError(f"cannot extract {member!r} from zip archive {self.archive}: {where} {why}",
                            hint="move it out of the way and rerun") from None
        self.fds[parts] = fd
        return fd

    def close(self) -> None:
        for fd in self.fds.values():
            os.close(fd)
        self.fds.clear()


def _lstat_mode(dir_fd: int, name: str) -> int:
    try:
        return os.lstat(name, dir_fd=dir_fd).st_mode
    except OSError:
        return 0


def _remove_stale_staging(root: Path) -> None:
    """Remove private folders left by an extraction whose process died (kill -9, power loss)."""
    for entry in os.scandir(root):
        match = re.match(re.escape(_STAGING_PREFIX) + r"(\d+)-", entry.name)
        if not match:
            continue
        pid = int(match.group(1))
        if pid == os.getpid():
            continue  # this process's own (another thread's extraction)
        try:
            os.kill(pid, 0)
            continue  # still running: another extraction into the same folder
        except ProcessLookupError:
            pass
        except (PermissionError, OverflowError):
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            os.unlink(entry.path)


def _write_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, dir_fd: int, leaf: str, archive: Path,
                  budget: int, cap: int) -> int:
    """Write one member's bytes to a new file ``leaf`` in ``dir_fd``; return the bytes written."""
    written = 0
    with zf.open(info) as src:
        fd = os.open(leaf, _FILE_FLAGS, 0o666, dir_fd=dir_fd)
        with os.fdopen(fd, "wb") as out:
            while True:
                block = src.read(_CHUNK)
                if not block:
                    break
                written += len(block)
                if written > info.file_size:
                    raise DataError(f"zip archive {archive}: member {info.filename!r} holds more than the "
                                    f"{info.file_size} bytes its header says",
                                    hint="delete it and download it again")
                if written > budget:
                    raise _too_big(archive, cap, info.filename)
                out.write(block)
    return written


def _check_targets(root: Path, plan: list[tuple[zipfile.ZipInfo, tuple[str, ...]]], archive: Path) -> None:
    """Before moving anything: every target's folders are real folders, and no file lands on a folder."""
    seen: set[tuple[str, ...]] = set()
    for info, parts in plan:
        dir_parts = parts if info.is_dir() else parts[:-1]
        for k in range(1, len(dir_parts) + 1):
            sub = dir_parts[:k]
            if sub in seen:
                continue
            seen.add(sub)
            try:
                mode = os.lstat(root.joinpath(*sub)).st_mode
            except FileNotFoundError:
                break  # created by the move
            if not stat.S_ISDIR(mode):
                what = "a symbolic link" if stat.S_ISLNK(mode) else "not a folder"
                raise DataError(f"cannot extract {info.filename!r} from zip archive {archive}: "
                                f"{root.joinpath(*sub)} is {what}", hint="move it out of the way and rerun")
        if not info.is_dir():
            try:
                mode = os.lstat(root.joinpath(*parts)).st_mode
            except FileNotFoundError:
                continue
            if stat.S_ISDIR(mode):
                raise DataError(f"cannot extract {info.filename!r} from zip archive {archive}: "
                                f"{root.joinpath(*parts)} is a folder", hint="move it out of the way and rerun")


def extract_zip(path: str | os.PathLike, dest_dir: str | os.PathLike, *,
                max_bytes: int | str | None = None) -> list[Path]:
    """Extract a zip archive inside ``dest_dir`` only, all or nothing.

    Every member is checked first (see the module docstring for what is refused), then
    written into a private folder inside ``dest_dir`` and, once all are complete, renamed
    into place — replacing files of the same name (a rerun rewrites everything). An
    interrupted or refused extraction leaves ``dest_dir`` as it was.

    Args:
        path: the ``.zip`` file.
        dest_dir: folder to extract into (created).
        max_bytes: cap on the total uncompressed size (an int or e.g. ``"200GiB"``);
            None: ``$OBJM_MAX_EXTRACT_BYTES``, else 64 GiB and (beyond 100 MiB) 100× the
            archive's size — see :func:`max_extract_bytes`.

    Returns:
        The extracted files' paths, in archive order.

    Raises:
        DataError: one line naming the archive and the member: not a valid zip, an
            unsafe or symbolic-link member, a file/folder collision, over the size cap.
        ConfigError: ``max_bytes`` is not a byte count.
    """
    path, dest_dir = Path(path), Path(dest_dir)
    try:
        cap = max_extract_bytes(max_bytes, path.stat().st_size)
    except OSError as exc:
        raise DataError(f"cannot read zip archive {path}: {exc.strerror or exc}") from None
    try:
        dest_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"cannot create {dest_dir} to extract {path} into: {exc.strerror or exc}") from None
    root = dest_dir.resolve()
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise DataError(f"cannot open zip archive {path}: {exc}", hint="delete it and download it again") from None
    with archive:
        plan = _plan(path, archive.infolist(), cap)
        _check_targets(root, plan, path)
        _remove_stale_staging(root)
        staging = Path(tempfile.mkdtemp(prefix=f"{_STAGING_PREFIX}{os.getpid()}-", dir=root))
        try:
            _extract_all(archive, plan, path, root, staging, cap)
        finally:
            shutil.rmtree(staging, ignore_errors=True)  # fd-based: never follows a link
    return [root.joinpath(*parts) for info, parts in plan if not info.is_dir()]


def _extract_all(zf: zipfile.ZipFile, plan: list[tuple[zipfile.ZipInfo, tuple[str, ...]]], archive: Path,
                 root: Path, staging: Path, cap: int) -> None:
    """Write every member under ``staging`` (flat names), then rename each into ``root``."""
    stage = _Tree(staging, staging, archive)
    dest = _Tree(root, root, archive)
    try:
        budget = cap
        staged: list[tuple[str, tuple[str, ...], str]] = []
        for index, (info, parts) in enumerate(plan):
            if info.is_dir():
                continue
            leaf = f"{index}"  # flat staging names: no folder of the archive is created twice
            try:
                budget -= _write_member(zf, info, stage.fds[()], leaf, archive, budget, cap)
            except (zipfile.BadZipFile, OSError, EOFError, RuntimeError, NotImplementedError) as exc:
                reason = " ".join(str(exc).split()) or type(exc).__name__
                raise DataError(f"cannot extract {info.filename!r} from zip archive {archive}: {reason}",
                                hint="delete it and download it again") from None
            staged.append((leaf, parts, info.filename))
        for info, parts in plan:
            if info.is_dir():
                dest.dir_fd(parts, info.filename)
        for leaf, parts, name in staged:
            dir_fd = dest.dir_fd(parts[:-1], name)
            try:
                os.rename(leaf, parts[-1], src_dir_fd=stage.fds[()], dst_dir_fd=dir_fd)
            except OSError as exc:
                raise DataError(f"cannot extract {name!r} from zip archive {archive} to "
                                f"{root.joinpath(*parts)}: {exc.strerror or exc}",
                                hint="move it out of the way and rerun") from None
    finally:
        stage.close()
        dest.close()
