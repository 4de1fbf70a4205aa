"""Resumable, integrity-checked file downloads (urllib only) and safe zip extraction.

Shared by every part of objm that fetches data or weights (LVIS, APC, model weights):

- :func:`download_file` streams a URL into ``<dest>.part``, resuming an interrupted
  transfer with an HTTP ``Range`` request, checks the result (sha256, md5 or size)
  and only then renames it to ``dest`` — so ``dest`` existing means "complete and
  verified", and a crash never leaves a file that looks finished.
- before the first request the host is probed with one short TCP connect
  (:mod:`objm.io.reachability`, ``$OBJM_CONNECT_TIMEOUT``, default 3 s): no route is a
  one-line :class:`~objm.io.reachability.HostUnreachableError` in seconds, not ``timeout``
  seconds per attempt; ``purpose=`` first says on stderr what is contacted and why.
- :func:`check_expectations` / :func:`validate_fetch_options` validate checksums
  (sha256: 64 hex digits, md5: 32) and sizes (non-negative integers) before any byte is
  requested — a checksum is text, never a number, so ``000…0`` is checked, not skipped.
- :func:`extract_zip` (from :mod:`objm.io.archive`) unpacks an archive only inside its
  destination, all or nothing, under a size cap.

Errors a user can cause (HTTP 404, checksum mismatch, a corrupt zip) are one-line
:class:`~objm.errors.DataError` s naming the URL and the file.
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import re
import socket
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from objm.io.archive import extract_zip, parse_byte_size
from objm.io.reachability import HostUnreachableError, announce, probe
from objm.errors import ConfigError, DataError

__all__ = ["download_file", "extract_zip", "file_digest", "verify_file", "check_expectations",
           "validate_fetch_options"]

_CHUNK = 1 << 20  # 1 MiB: few syscalls per file, and a progress step a user can see
_CONTENT_RANGE = re.compile(r"bytes\s+(\d+)-(\d+)/(\d+|\*)")
# Transient failures: worth retrying (resuming from the bytes already on disk).
_TRANSIENT = (urllib.error.URLError, http.client.HTTPException, ConnectionError, socket.timeout, TimeoutError)


_HEX_LENGTH = {"sha256": 64, "md5": 32}


class _Retry(Exception):
    """Internal: this attempt failed in a way another attempt may not."""


def _check_digest(name: str, value: Any, algorithm: str) -> str | None:
    if value is None:
        return None
    n = _HEX_LENGTH[algorithm]
    text = value.strip().lower() if isinstance(value, str) else None
    if text is None or not re.fullmatch(f"[0-9a-f]{{{n}}}", text):
        raise ConfigError(f"{name}={value!r} is not a {algorithm} checksum: expected {n} hexadecimal digits "
                          "(given as text)", hint=f"e.g. the output of `{algorithm}sum FILE`")
    return text


def _check_size(name: str, value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, str) and re.fullmatch(r"\s*\d+\s*", value):
        return int(value)
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return value
    raise ConfigError(f"{name}={value!r} is not a size: expected a non-negative integer number of bytes",
                      hint=f"e.g. {name}=1048576, or leave it out")


def check_expectations(sha256: Any = None, md5: Any = None, expected_size: Any = None
                       ) -> tuple[str | None, str | None, int | None]:
    """Validate what a download is checked against, before anything is fetched.

    Args:
        sha256: None or 64 hex digits (text; case and surrounding spaces ignored).
        md5: None or 32 hex digits (text).
        expected_size: None or a non-negative integer (or its decimal digits as text).

    Returns:
        ``(sha256, md5, expected_size)`` normalised: lowercase hex, an int.

    Raises:
        ConfigError: one line naming the option and the form it must have.
    """
    return (_check_digest("sha256", sha256, "sha256"), _check_digest("md5", md5, "md5"),
            _check_size("expected_size", expected_size))


def validate_fetch_options(options: dict[str, Any]) -> dict[str, Any]:
    """Validate and normalise the checksum, size and cap options of a dataset fetch.

    The one place ``objm data fetch`` options are checked: keys ending in ``sha256`` or
    ``md5`` must be hex digests of the right length, keys ending in ``expected_size``
    non-negative integers, ``max_extract_bytes`` a byte count (``200GiB``). Other keys
    pass through unchanged.

    Args:
        options: ``{key: value}`` (values as text or numbers).

    Returns:
        A copy with those values normalised.

    Raises:
        ConfigError: one line naming the option and the expected form.
    """
    checked = dict(options)
    for key, value in options.items():
        if key.endswith("sha256"):
            checked[key] = _check_digest(key, value, "sha256")
        elif key.endswith("md5"):
            checked[key] = _check_digest(key, value, "md5")
        elif key.endswith("expected_size"):
            checked[key] = _check_size(key, value)
        elif key == "max_extract_bytes" and value is not None:
            checked[key] = parse_byte_size(value, key)
    return checked


def file_digest(path: str | Path, algorithm: str = "sha256") -> str:
    """Hex digest of a file, read in chunks (large files never sit in memory).

    Args:
        path: the file.
        algorithm: a :mod:`hashlib` name (``sha256``, ``md5``).

    Returns:
        The lowercase hex digest.
    """
    h = hashlib.new(algorithm)
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def _mismatch(path: Path, sha256: str | None, md5: str | None, expected_size: int | None) -> str | None:
    """What is wrong with ``path`` against the expected size/checksums (None: it verifies)."""
    size = path.stat().st_size
    if expected_size is not None and size != expected_size:
        return f"size {size} bytes, expected {expected_size}"
    for name, want in (("sha256", sha256), ("md5", md5)):
        if want is not None:
            got = file_digest(path, name)
            if got != want:
                return f"{name} {got}, expected {want}"
    return None


def verify_file(path: str | Path, *, sha256: str | None = None, md5: str | None = None,
                expected_size: int | None = None) -> bool:
    """Whether ``path`` exists and matches every expectation given.

    Args:
        path: the file.
        sha256: expected sha256 hex digest, or None.
        md5: expected md5 hex digest, or None.
        expected_size: expected size in bytes, or None.

    Returns:
        True when the file exists and every given check passes (no check: exists).
    """
    path = Path(path)
    sha256, md5, expected_size = check_expectations(sha256, md5, expected_size)
    return path.is_file() and _mismatch(path, sha256, md5, expected_size) is None


def _part_origin(part: Path) -> dict[str, Any] | None:
    """What ``<dest>.part.json`` says the partial file was fetched for (None: absent or unreadable)."""
    try:
        data = json.loads(part.with_name(part.name + ".json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _discard_part(part: Path) -> None:
    part.unlink(missing_ok=True)
    part.with_name(part.name + ".json").unlink(missing_ok=True)


def download_file(url: str, dest: str | Path, *, sha256: str | None = None, md5: str | None = None,
                  expected_size: int | None = None, progress: bool = True, resume: bool = True,
                  timeout: float = 60.0, retries: int = 3, purpose: str | None = None) -> Path:
    """Download ``url`` to ``dest``: resumable, verified, atomic.

    ``sha256``, ``md5`` and ``expected_size`` are validated first (see
    :func:`check_expectations`): a malformed one is a :class:`~objm.errors.ConfigError`
    before any request. A ``dest`` that already exists and verifies is not downloaded
    again. Bytes arrive in ``<dest>.part``, with ``<dest>.part.json`` recording the URL,
    the expected checksums/size and the server's ``ETag``/``Last-Modified``; an interrupted
    download continues from there with an HTTP ``Range`` request (``If-Range`` guarded)
    when ``resume`` is true — but only a partial file recorded for the same URL, or, for
    a partial file with no record, only when a checksum will verify the result; any
    other is discarded. The finished file is checked — every checksum
    given, else ``expected_size``, else the length the server announced — before
    ``<dest>.part`` is renamed to ``dest``.

    Before the first request the host (or its proxy) is probed with one TCP connection
    (:func:`objm.io.reachability.probe`, ``$OBJM_CONNECT_TIMEOUT`` seconds, default 3), so
    a machine with no route fails in seconds, with one line naming the host, instead of
    waiting ``timeout`` on every attempt.

    Args:
        url: ``http(s)://`` (or ``file://``) URL.
        dest: destination file; its folder is created.
        sha256: expected sha256 hex digest (64 hex digits, as text).
        md5: expected md5 hex digest (32 hex digits, as text).
        expected_size: expected size in bytes.
        progress: draw a progress bar (bytes) on stderr.
        resume: continue a leftover ``<dest>.part`` instead of starting over.
        timeout: seconds to wait for the server on connect and on each read.
        retries: further attempts after a transient failure (connection dropped,
            timeout, HTTP 5xx); each resumes where the last one stopped.
        purpose: why the file is fetched, completing "contacting HOST to …"; when given,
            that line is printed on stderr before the host is contacted.

    Returns:
        ``dest`` as a :class:`~pathlib.Path`.

    Raises:
        ConfigError: a checksum or size of the wrong form (nothing is fetched).
        HostUnreachableError: (a :class:`~objm.errors.DataError`) the host cannot be reached
            now; nothing was requested.
        DataError: on an HTTP error, a checksum/size mismatch, or when every attempt failed;
            the message names the URL and the file.
    """
    sha256, md5, expected_size = check_expectations(sha256, md5, expected_size)
    dest = Path(dest)
    if dest.is_file():
        problem = _mismatch(dest, sha256, md5, expected_size)
        if problem is None:
            return dest
        # A stale or corrupt file: fetch a fresh copy rather than trusting it.
        dest.unlink()
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    origin = {"url": url, "sha256": sha256, "md5": md5, "expected_size": expected_size}
    if part.exists():
        recorded = _part_origin(part)
        same = recorded is not None and recorded.get("url") == url
        if not resume or not (same or (recorded is None and (sha256 or md5))):
            _discard_part(part)  # fetched for something else, or unverifiable: start over

    if purpose:
        announce(url, purpose)
    try:
        probe(url)  # seconds, not `timeout` × attempts, when there is no route
    except HostUnreachableError as exc:
        raise HostUnreachableError(exc.host, exc.port, exc.why, proxy=exc.proxy, timeout=exc.timeout,
                                   doing=f"download of {url} to {dest}") from None
    bar = None
    if progress:
        from objm.console import progress as make_progress

        bar = make_progress(transient=True)
        bar.start()
    task = bar.add_task(dest.name, total=expected_size) if bar is not None else None
    last_error: BaseException | None = None
    try:
        for attempt in range(max(0, int(retries)) + 1):
            if attempt:
                time.sleep(min(0.25 * 2 ** (attempt - 1), 5.0))  # back off, briefly
            try:
                announced = _fetch_into(url, part, dest, timeout=timeout, resume=True, origin=origin,
                                        expected_size=expected_size, bar=bar, task=task)
            except _Retry as exc:
                last_error = exc.__cause__ or exc
                continue
            if expected_size is None and not (sha256 or md5) and announced is not None \
                    and part.stat().st_size != announced:
                last_error = OSError(f"got {part.stat().st_size} of {announced} bytes")
                continue
            problem = _mismatch(part, sha256, md5, expected_size)
            if problem is not None:
                # Wrong bytes, not missing ones: resuming would keep them, so start over next time.
                _discard_part(part)
                raise DataError(f"integrity check failed for {dest} downloaded from {url}: {problem}",
                                hint="the partial file was removed; rerun to download it again")
            with open(part, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(part, dest)
            part.with_name(part.name + ".json").unlink(missing_ok=True)
            return dest
    finally:
        if bar is not None:
            bar.stop()
    reason = " ".join(str(last_error).split()) or type(last_error).__name__
    raise DataError(f"download of {url} to {dest} failed after {max(0, int(retries)) + 1} attempt(s): {reason}",
                    hint="rerun to resume from the bytes already downloaded" if resume else None)


def _fetch_into(url: str, part: Path, dest: Path, *, timeout: float, resume: bool, expected_size: int | None,
                bar: Any, task: Any, origin: dict[str, Any] | None = None) -> int | None:
    """One attempt: append the rest of ``url`` to ``part``; return the full length announced (or None)."""
    offset = part.stat().st_size if (resume and part.exists()) else 0
    if expected_size is not None and offset > expected_size:
        _discard_part(part)  # longer than the file can be: not a prefix of it
        offset = 0
    if expected_size is not None and offset == expected_size and offset > 0:
        return offset  # complete already (e.g. killed between the last byte and the rename)
    from importlib import metadata  # not `from objm import __version__`: io sits below the package root

    try:
        __version__ = metadata.version("objm")
    except metadata.PackageNotFoundError:  # a source tree that is not installed (as objm.__version__)
        __version__ = "0.0.0+unknown"
    headers = {"User-Agent": f"objm/{__version__}", "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
        validator = (_part_origin(part) or {}).get("validator")
        if isinstance(validator, str) and validator:
            headers["If-Range"] = validator  # the server sends the whole file if it changed since
    request = urllib.request.Request(url, headers=headers)
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and offset:
            # Range not satisfiable: the part already holds the whole file (or junk). Verify decides.
            return offset
        if exc.code >= 500 or exc.code == 429:
            raise _Retry() from exc
        raise DataError(f"download of {url} to {dest} failed: HTTP {exc.code} {exc.reason}") from None
    except ValueError as exc:  # unknown URL type
        raise DataError(f"cannot download {url!r} to {dest}: {exc}") from None
    except urllib.error.URLError as exc:
        if isinstance(exc.reason, socket.gaierror):  # the name does not resolve (offline?): retrying will not help
            raise DataError(f"download of {url} to {dest} failed: cannot resolve the host ({exc.reason})",
                            hint="check the network, or put the file there by hand") from None
        raise _Retry() from exc
    except _TRANSIENT as exc:
        raise _Retry() from exc
    with response:
        status = getattr(response, "status", None) or 200
        length = response.headers.get("Content-Length")
        length = int(length) if length and length.isdigit() else None
        total: int | None
        if offset and status == 206:
            match = _CONTENT_RANGE.match(response.headers.get("Content-Range", ""))
            if not match or int(match.group(1)) != offset:
                raise _Retry() from OSError(f"server answered a range request for byte {offset} with "
                                            f"{response.headers.get('Content-Range')!r}")
            total = int(match.group(3)) if match.group(3) != "*" else (offset + length if length else None)
            mode = "ab"
        else:
            offset, mode = 0, "wb"  # the server sent the whole file: start over
            total = length
            # Record what these bytes are before the first one lands, so a later resume can tell.
            etag = response.headers.get("ETag") or ""
            validator = etag if etag and not etag.startswith("W/") else response.headers.get("Last-Modified")
            from objm.io.atomic import atomic_write_json

            atomic_write_json(part.with_name(part.name + ".json"), {**(origin or {"url": url}),
                                                                    "validator": validator})
        if bar is not None:
            bar.update(task, total=total if total is not None else expected_size, completed=offset)
        try:
            with open(part, mode) as fh:
                while True:
                    block = response.read(_CHUNK)
                    if not block:
                        break
                    fh.write(block)
                    if bar is not None:
                        bar.update(task, advance=len(block))
        except _TRANSIENT as exc:
            raise _Retry() from exc
    size = part.stat().st_size
    if total is not None and size < total:
        raise _Retry() from OSError(f"connection closed after {size} of {total} bytes")
    return total
