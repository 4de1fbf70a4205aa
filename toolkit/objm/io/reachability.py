"""Is a host reachable? A fast TCP probe before any long network wait.

Model libraries and urllib wait long before they give up on a host they cannot reach:
``huggingface_hub`` retries five times with back-off (about 23 s with no route), urllib
waits its full timeout on a black-holed address (60 s per attempt). :func:`probe` opens
one TCP connection to the host (or to the proxy that ``https_proxy``/``http_proxy``
names for it) with a short timeout — ``$OBJM_CONNECT_TIMEOUT`` seconds, default
:data:`DEFAULT_CONNECT_TIMEOUT` — and raises :class:`HostUnreachableError`, one line
naming the host and why, when it fails. :func:`announce` says on stderr, in one line,
what is being contacted and why, before the wait begins.

Results are remembered per (host, port, timeout) for a while (:data:`REMEMBER_OK_S`,
:data:`REMEMBER_FAILED_S`), so fetching many files from one host costs one probe, and
``objm models pull a b c`` against an unreachable host waits once.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import threading
import time
import urllib.parse
import urllib.request

from objm.errors import ConfigError, DataError

__all__ = ["CONNECT_TIMEOUT_ENV", "DEFAULT_CONNECT_TIMEOUT", "HostUnreachableError", "connect_timeout",
           "endpoint", "probe", "announce", "forget"]

#: Seconds a probe waits for the TCP handshake (``OBJM_CONNECT_TIMEOUT=10`` on a slow link).
CONNECT_TIMEOUT_ENV = "OBJM_CONNECT_TIMEOUT"
DEFAULT_CONNECT_TIMEOUT = 3.0
#: How long a probe's answer is reused: a reachable host for 5 minutes, an unreachable one for 30 s.
REMEMBER_OK_S = 300.0
REMEMBER_FAILED_S = 30.0

_memo: dict[tuple[str, int, float], tuple[float, "HostUnreachableError | None"]] = {}
_lock = threading.Lock()


class HostUnreachableError(DataError):
    """No TCP connection to a host (or to its proxy) could be opened within the connect timeout.

    Attributes:
        host: the host that was to be contacted (``huggingface.co``).
        port: its port.
        why: what failed, in a few words (``its name does not resolve``, ``no answer within 3 s``).
        proxy: ``host:port`` of the proxy that was probed instead, or None.
        timeout: the connect timeout used, in seconds.

    Args:
        doing: what failed because of it, starting the message (``download of URL to FILE``).
        hint: how to go on (default: check the network, or fetch elsewhere).
    """

    def __init__(self, host: str, port: int, why: str, *, proxy: str | None, timeout: float,
                 doing: str | None = None, hint: str | None = None) -> None:
        via = f" through the proxy {proxy}" if proxy else ""
        text = f"{host} is unreachable{via} ({why})"
        super().__init__(f"{doing} failed: {text}" if doing else text,
                         hint=hint or "check the network connection, or fetch the file on a machine with internet")
        self.host, self.port, self.why, self.proxy, self.timeout = host, port, why, proxy, timeout


def connect_timeout() -> float:
    """The probe's connect timeout: ``$OBJM_CONNECT_TIMEOUT`` seconds, else 3.

    Raises:
        ConfigError: the variable is not a positive number.
    """
    raw = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
    if not raw:
        return DEFAULT_CONNECT_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{CONNECT_TIMEOUT_ENV}={raw!r} is not a positive number of seconds",
                          hint=f"e.g. export {CONNECT_TIMEOUT_ENV}=10, or unset it for {DEFAULT_CONNECT_TIMEOUT:g} s")
    return value


def endpoint(url: str) -> tuple[str, int, str | None] | None:
    """Where a request for ``url`` first connects: ``(host, port, proxy)``.

    Args:
        url: an ``http(s)://`` URL.

    Returns:
        The URL's host and port, or — where ``https_proxy``/``http_proxy`` applies to it
        (and ``no_proxy`` does not exempt it) — the proxy's, with ``proxy`` set to
        ``host:port``; None for other schemes (``file://``), which need no network.
    """
    parts = urllib.parse.urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in ("http", "https") or not parts.hostname:
        return None
    host, port = parts.hostname, parts.port or (443 if scheme == "https" else 80)
    proxy_url = urllib.request.getproxies().get(scheme)
    if proxy_url and not urllib.request.proxy_bypass(host):
        if "://" not in proxy_url:
            proxy_url = "http://" + proxy_url
        proxy = urllib.parse.urlsplit(proxy_url)
        if proxy.hostname:
            pport = proxy.port or (443 if proxy.scheme == "https" else 80)
            return proxy.hostname, pport, f"{proxy.hostname}:{pport}"
    return host, port, None


def _why(exc: OSError, timeout: float) -> str:
    if isinstance(exc, socket.gaierror):
        return f"cannot resolve the host: {exc.strerror or exc}"
    if isinstance(exc, (socket.timeout, TimeoutError)):
        return (f"no answer within {timeout:g} s; {CONNECT_TIMEOUT_ENV}=SECONDS waits longer")
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused"
    return " ".join((exc.strerror or str(exc) or type(exc).__name__).split())


def probe(url: str, *, timeout: float | None = None) -> None:
    """Open (and close) one TCP connection to where ``url`` is fetched from, or fail fast.

    Args:
        url: the URL about to be requested (``file://`` and other non-HTTP schemes pass).
        timeout: connect timeout in seconds; None = :func:`connect_timeout`.

    Raises:
        HostUnreachableError: the name does not resolve, the connection is refused, or no
            handshake completes within the timeout (one line naming the host).
        ConfigError: ``$OBJM_CONNECT_TIMEOUT`` is not a positive number.
    """
    where = endpoint(url)
    if where is None:
        return
    wait = connect_timeout() if timeout is None else float(timeout)
    host, port, proxy = where
    target = urllib.parse.urlsplit(url).hostname or host
    key = (host, port, wait)
    now = time.monotonic()
    with _lock:
        seen = _memo.get(key)
    if seen is not None:
        at, remembered = seen
        if now - at < (REMEMBER_FAILED_S if remembered else REMEMBER_OK_S):
            if remembered is not None:
                raise HostUnreachableError(target, port, remembered.why, proxy=proxy, timeout=wait)
            return
    failure: HostUnreachableError | None = None
    try:
        with socket.create_connection((host, port), timeout=wait):
            pass
    except OSError as exc:
        failure = HostUnreachableError(target, port, _why(exc, wait), proxy=proxy, timeout=wait)
    with _lock:
        _memo[key] = (time.monotonic(), failure)
    if failure is not None:
        raise failure


def forget() -> None:
    """Drop every remembered probe result (the next probe connects again)."""
    with _lock:
        _memo.clear()


def announce(url: str, purpose: str) -> None:
    """Say on stderr, in one line, which host is contacted and why (before the wait begins).

    Args:
        url: what will be requested (its host is named; ``file://`` URLs are not announced).
        purpose: why, completing "contacting HOST to …" (``fetch the weights X for matcher Y``).
    """
    where = endpoint(url)
    if where is None:
        return
    host = urllib.parse.urlsplit(url).hostname
    via = f" (through the proxy {where[2]})" if where[2] else ""
    sys.stderr.write(f"contacting {host}{via} to {purpose}…\n")
    sys.stderr.flush()
