"""``objm serve``: an HTTP JSON service holding one loaded :class:`~objm.deploy.api.Matcher` (FastAPI + uvicorn).

Endpoints:

- ``POST /match``: a JSON body ::

      {"goal":    {"image": "<base64 PNG>", "masks": ["<base64 PNG>", …]},
       "current": {"image": "<base64 PNG>", "instances": "<base64 label PNG>"},
       "labels": ["mug", "bowl"],          # optional (semantic matchers need them)
       "similarity": true}                 # optional: include S (default true)

  Each side gives ``image`` (an 8-bit colour PNG or JPEG, base64) and either ``masks`` (one
  PNG per object, non-zero = object) or ``instances`` (one label PNG: pixel = object id, 0 =
  background); or, only when the server was started with ``--allow-paths DIR``, files on the
  server's machine: ``image_path`` and ``masks_path`` (a folder of mask PNGs or a label PNG),
  relative to DIR or absolute inside it (anything resolving outside DIR, ``..`` and symbolic
  links included, is refused with 403). The answer is the
  :meth:`~objm.deploy.result.MatchResult.to_record` record (pairs with scores, unmatched and
  skipped objects, S), plus ``matcher`` and timings.
- ``GET /health``: ``{"status": "ok", "matcher": …, "matches": …, "uptime_s": …}``.
- ``GET /config``: the matcher's names, resolved config, crop settings, default labels, weights,
  and the service's limits.

Errors are JSON ``{"error": "<one line>", "status": <code>}``: 400 for malformed JSON and bad
input (the Python API's one-line messages: ``goal_masks[1] is 10×80 (H×W) but goal_rgb is 60×80 …``),
403 for a path that is not allowed, 413 for a body over ``max_body_bytes`` (judged from
``Content-Length`` before reading, or while reading a chunked body), 404/405 for other routes,
500 for an internal failure. Decoding runs in worker threads; the match itself holds the
matcher's lock, so two forward passes never run into one model at once.
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import Request  # at module level: FastAPI resolves the endpoints' annotations here

from objm.deploy import DEFAULT_HOST, DEFAULT_MAX_BODY_BYTES, DEFAULT_PORT
from objm.errors import DataError, ObjmError

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "DEFAULT_MAX_BODY_BYTES", "create_app", "serve", "ServiceThread",
           "PathNotAllowed"]

log = logging.getLogger("objm.serve")

#: A body over the limit is read and dropped up to this many times the limit before the 413 answer
#: (so an ordinary client reads the answer instead of a reset connection); beyond, the connection closes.
_DRAIN_FACTOR = 8


class PathNotAllowed(DataError):
    """A request named a file the service may not read (no ``--allow-paths``, or outside it)."""


class _TooLarge(Exception):
    pass


def _error(status: int, message: str) -> Any:
    from fastapi.responses import JSONResponse

    return JSONResponse({"error": " ".join(str(message).split()), "status": status}, status_code=status)


def _b64(value: Any, where: str) -> bytes:
    if not isinstance(value, str):
        raise DataError(f"{where} must be a base64 string of a PNG or JPEG file, got {type(value).__name__}")
    try:
        data = base64.b64decode(value, validate=True)
    except (binascii.Error, ValueError):
        raise DataError(f"{where} is not valid base64") from None
    if not data:
        raise DataError(f"{where} is empty")
    return data


def _decode_rgb(data: bytes, where: str) -> np.ndarray:
    import cv2

    from objm.io.images import decode_image, image_info

    info = image_info(data, where)
    if info is not None and info.grey:
        raise DataError(f"{where} is a greyscale image; objm needs colour: send 8-bit RGB")
    return np.ascontiguousarray(decode_image(data, cv2.IMREAD_COLOR, source=where)[:, :, ::-1])


def _decode_raw(data: bytes, where: str) -> np.ndarray:
    import cv2

    from objm.io.images import decode_image

    return decode_image(data, cv2.IMREAD_UNCHANGED, source=where)


class _Inputs:
    """Turns one side of a request into ``(rgb, masks, names)``."""

    def __init__(self, paths_root: Path | None) -> None:
        self.root = paths_root.resolve() if paths_root is not None else None

    def path(self, value: Any, where: str) -> Path:
        if not isinstance(value, str) or not value:
            raise DataError(f"{where} must be a path string")
        if self.root is None:
            raise PathNotAllowed(f"{where}: this service reads no files", hint="send base64 PNGs, or start objm serve "
                                 "with --allow-paths DIR")
        candidate = Path(value).expanduser()
        resolved = (candidate if candidate.is_absolute() else self.root / candidate).resolve()
        if not resolved.is_relative_to(self.root):
            raise PathNotAllowed(f"{where} {value!r} lies outside the folder this service may read ({self.root})")
        return resolved

    def side(self, payload: dict[str, Any], side: str) -> tuple[np.ndarray, list[np.ndarray], list[str] | None]:
        from objm.io.images import binary_mask, instance_masks, read_masks, read_rgb

        node = payload.get(side)
        if not isinstance(node, dict):
            raise DataError(f"{side} is missing: give {{\"image\": <base64 PNG>, \"masks\": [<base64 PNG>, …]}}")
        unknown = sorted(set(node) - {"image", "masks", "instances", "image_path", "masks_path"})
        if unknown:
            raise DataError(f"{side}.{unknown[0]} is not a field; a side has image and masks (or instances), or "
                            "image_path and masks_path")
        if "image_path" in node:
            rgb = read_rgb(self.path(node["image_path"], f"{side}.image_path"))
        elif "image" in node:
            rgb = _decode_rgb(_b64(node["image"], f"{side}.image"), f"{side}.image")
        else:
            raise DataError(f"{side}.image is missing (a base64 PNG or JPEG)")
        given = [k for k in ("masks", "instances", "masks_path") if k in node]
        if len(given) != 1:
            raise DataError(f"{side}: give one of masks (a list of base64 PNGs), instances (one base64 label PNG) "
                            f"or masks_path, not {' and '.join(given) or 'none'}")
        if given[0] == "masks_path":
            names, masks = read_masks(self.path(node["masks_path"], f"{side}.masks_path"))
            return rgb, masks, names
        if given[0] == "instances":
            found = instance_masks(_decode_raw(_b64(node["instances"], f"{side}.instances"), f"{side}.instances"))
            return rgb, [m for _, m in found], [str(i) for i, _ in found]
        items = node["masks"]
        if not isinstance(items, list):
            raise DataError(f"{side}.masks must be a list of base64 PNGs, one per object")
        masks = [binary_mask(_decode_raw(_b64(v, f"{side}.masks[{i}]"), f"{side}.masks[{i}]"))
                 for i, v in enumerate(items)]
        return rgb, masks, None


def create_app(matcher: Any, *, max_body_bytes: int = DEFAULT_MAX_BODY_BYTES, paths_root: str | Path | None = None):
    """The ASGI application of the service (see the module docstring).

    Args:
        matcher: the loaded :class:`~objm.deploy.api.Matcher` every request uses.
        max_body_bytes: the largest request body (larger: 413).
        paths_root: the folder whose files requests may name (``image_path``); None: no files.

    Returns:
        A FastAPI application.
    """
    from fastapi import FastAPI
    from starlette.concurrency import run_in_threadpool
    from starlette.exceptions import HTTPException

    from objm import __version__

    if isinstance(max_body_bytes, bool) or not isinstance(max_body_bytes, int) or max_body_bytes < 1:
        raise DataError(f"max_body_bytes={max_body_bytes!r} must be a positive integer")
    root = Path(paths_root).expanduser() if paths_root is not None else None
    if root is not None and not root.is_dir():
        raise DataError(f"--allow-paths {root}: no such folder")
    inputs = _Inputs(root)
    started = time.monotonic()
    app = FastAPI(title="objm match service", version=__version__, docs_url=None, redoc_url=None,
                  openapi_url=None)

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> Any:  # 404, 405 as JSON in objm's shape
        return _error(exc.status_code, str(exc.detail))

    async def read_body(request: Request) -> bytes:
        declared = request.headers.get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > max_body_bytes):
            if declared.isdigit() and int(declared) <= _DRAIN_FACTOR * max_body_bytes:
                async for _ in request.stream():  # dropped, so the client can read the answer
                    pass
            raise _TooLarge
        chunks, total = [], 0
        async for chunk in request.stream():
            total += len(chunk)
            if total > max_body_bytes:
                raise _TooLarge
            chunks.append(chunk)
        return b"".join(chunks)

    def handle(payload: Any) -> dict[str, Any]:
        if not isinstance(payload, dict):
            raise DataError("the body must be a JSON object with goal and current")
        unknown = sorted(set(payload) - {"goal", "current", "labels", "similarity"})
        if unknown:
            raise DataError(f"{unknown[0]!r} is not a field; the body has goal, current, labels, similarity")
        goal_rgb, goal_masks, goal_names = inputs.side(payload, "goal")
        current_rgb, current_masks, current_names = inputs.side(payload, "current")
        result = matcher.match(goal_rgb, goal_masks, current_rgb, current_masks, labels=payload.get("labels"))
        record = result.to_record(goal_names, current_names, similarity=payload.get("similarity", True) is not False)
        return {"matcher": matcher.names.get("matcher"), **record}

    @app.post("/match")
    async def match(request: Request) -> Any:
        try:
            body = await read_body(request)
        except _TooLarge:
            return _error(413, f"the request body is larger than the limit of {max_body_bytes:,} bytes "
                               "(objm serve --max-body-mb)")
        try:
            payload = json.loads(body)
        except (ValueError, UnicodeDecodeError) as exc:
            return _error(400, f"malformed JSON body: {exc}")
        try:
            return await run_in_threadpool(handle, payload)
        except PathNotAllowed as exc:
            return _error(403, str(exc))
        except ObjmError as exc:
            return _error(400, str(exc))
        except Exception as exc:  # noqa: BLE001 - answered, logged, the service goes on
            log.exception("POST /match failed")
            return _error(500, f"internal error: {type(exc).__name__}: {exc}")

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "matcher": matcher.names.get("matcher"), "matches": matcher.calls,
                "uptime_s": round(time.monotonic() - started, 3)}

    @app.get("/config")
    def config() -> dict[str, Any]:
        return {**matcher.describe(), "objm_version": __version__, "max_body_bytes": max_body_bytes,
                "paths_root": str(inputs.root) if inputs.root is not None else None}

    return app


def _uvicorn_config(app: Any, host: str, port: int, log_level: str, access_log: bool) -> Any:
    import uvicorn

    return uvicorn.Config(app, host=host, port=port, log_level=log_level, access_log=access_log, lifespan="off")


def serve(app: Any, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, log_level: str = "warning",
          access_log: bool = False) -> None:
    """Run the service until interrupted (Ctrl-C, SIGTERM)."""
    import uvicorn

    uvicorn.Server(_uvicorn_config(app, host, port, log_level, access_log)).run()


class ServiceThread:
    """The service in a background thread on a free port of ``host`` (tests, benchmarks)::

        with ServiceThread(create_app(matcher)) as service:
            client.match(service.url, …)
    """

    def __init__(self, app: Any, host: str = DEFAULT_HOST, port: int = 0) -> None:
        self.app, self.host, self.port = app, host, port
        self._server: Any = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """``http://host:port``."""
        return f"http://{self.host}:{self.port}"

    def __enter__(self) -> "ServiceThread":
        import uvicorn

        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, self.port))
        self.port = sock.getsockname()[1]
        self._server = uvicorn.Server(_uvicorn_config(self.app, self.host, self.port, "warning", False))
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]}, daemon=True,
                                        name=f"objm-serve-{self.port}")
        self._thread.start()
        deadline = time.monotonic() + 30
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the service did not start on {self.url}")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=30)
