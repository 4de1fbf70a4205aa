"""A client of ``objm serve`` that needs only the Python standard library.

This file imports nothing outside the standard library (not even numpy: arrays are read
through their ``shape``, ``dtype`` and ``tobytes()``), so a ROS node in another Python
environment can copy it as it is::

    from objm.deploy.client import match          # or: from client import match (a copy)
    answer = match("http://127.0.0.1:8765", goal_rgb, goal_masks, current_rgb, current_masks,
                   labels=["mug", "bowl"])
    for pair in answer["pairs"]:
        print(pair["goal"], "->", pair["current"], pair["score"])

Images are H×W×3 uint8 RGB arrays, masks H×W bool (or uint8, non-zero = object) arrays, a
list of them or an N×H×W array; each is sent as a PNG (encoded here with ``zlib`` at its fastest
level: a few more bytes on the wire, several times less encoding time), base64
in the JSON body. ``bytes`` already holding a PNG or JPEG file are sent as they are. A 4xx/5xx
answer raises :class:`ServiceError` with the service's one-line message.
"""

from __future__ import annotations

import base64
import json
import struct
import urllib.error
import urllib.request
import zlib
from typing import Any, Iterable

__all__ = ["ServiceError", "match", "match_paths", "health", "config", "encode_png", "DEFAULT_URL"]

DEFAULT_URL = "http://127.0.0.1:8765"
_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_BOOL_TO_BYTE = bytes([0, 255]) + bytes(254)  # mask bytes 0/1 → 0/255


class ServiceError(RuntimeError):
    """The service answered with an error (``status``: its HTTP status; 0: it could not be reached)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(f"objm serve ({status}): {message}" if status else message)
        self.status = status
        self.message = message


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(array: Any) -> bytes:
    """An array as PNG file bytes: H×W×3 uint8 (colour), H×W bool (0/255) or H×W uint8 (grey).

    Raises:
        ValueError: any other shape or dtype.
    """
    shape, dtype = tuple(array.shape), str(array.dtype)
    if len(shape) == 3 and shape[2] == 3 and dtype == "uint8":
        colour, width = 2, shape[1] * 3
        raw = array.tobytes()
    elif len(shape) == 2 and dtype in ("bool", "uint8"):
        colour, width = 0, shape[1]
        raw = array.tobytes()
        if dtype == "bool":
            raw = raw.translate(_BOOL_TO_BYTE)
    else:
        raise ValueError(f"cannot send an array of shape {shape} and dtype {dtype}: images are H×W×3 uint8, "
                         "masks H×W bool")
    height = shape[0]
    rows = b"".join(b"\x00" + raw[r * width:(r + 1) * width] for r in range(height))
    header = struct.pack(">IIBBBBB", shape[1], height, 8, colour, 0, 0, 0)
    return _SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows, 1)) + _chunk(b"IEND", b"")


def _b64(item: Any) -> str:
    data = bytes(item) if isinstance(item, (bytes, bytearray, memoryview)) else encode_png(item)
    return base64.b64encode(data).decode("ascii")


def _request(url: str, path: str, body: dict[str, Any] | None, timeout: float) -> dict[str, Any]:
    data = None if body is None else json.dumps(body).encode("utf-8")
    req = urllib.request.Request(url.rstrip("/") + path, data=data, method="GET" if body is None else "POST",
                                 headers={"Content-Type": "application/json", "Accept": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return json.loads(resp.read().decode("utf-8"))
    except urllib.error.HTTPError as exc:
        text = exc.read().decode("utf-8", "replace")
        try:
            message = json.loads(text).get("error") or text
        except (ValueError, AttributeError):
            message = text.strip() or exc.reason
        raise ServiceError(exc.code, str(message)) from None
    except urllib.error.URLError as exc:
        raise ServiceError(0, f"cannot reach objm serve at {url}: {exc.reason}") from None


def match(url: str, goal_rgb: Any, goal_masks: Iterable[Any], current_rgb: Any, current_masks: Iterable[Any],
          labels: list[str] | None = None, timeout: float = 60.0, similarity: bool = True) -> dict[str, Any]:
    """Match a goal image's objects to a current image's through ``objm serve``.

    Args:
        url: the service, e.g. ``http://127.0.0.1:8765``.
        goal_rgb: H×W×3 uint8 RGB (or PNG/JPEG bytes).
        goal_masks: one H×W bool mask per object (a list, or an N×H×W array; or PNG bytes each).
        current_rgb: the current image, the same way.
        current_masks: its masks.
        labels: the class names that may be present (semantic matchers need them).
        timeout: seconds to wait for the answer.
        similarity: ask for the similarity matrix too.

    Returns:
        The answer: ``pairs`` (``goal``, ``current``, ``score``), ``unmatched_goal``,
        ``unmatched_current``, ``skipped_goal``, ``skipped_current``, ``similarity``, ``objects``, ``matcher``.

    Raises:
        ServiceError: the service refused the request (its one-line message) or cannot be reached.
    """
    body: dict[str, Any] = {
        "goal": {"image": _b64(goal_rgb), "masks": [_b64(m) for m in goal_masks]},
        "current": {"image": _b64(current_rgb), "masks": [_b64(m) for m in current_masks]},
        "similarity": bool(similarity),
    }
    if labels is not None:
        body["labels"] = list(labels)
    return _request(url, "/match", body, timeout)


def match_paths(url: str, goal_image: str, goal_masks: str, current_image: str, current_masks: str,
                labels: list[str] | None = None, timeout: float = 60.0) -> dict[str, Any]:
    """Like :func:`match`, naming files on the service's machine (it must run with ``--allow-paths DIR``).

    Args:
        goal_image, current_image: image files, relative to the service's DIR or absolute inside it.
        goal_masks, current_masks: a folder of one PNG per object, or an instance-label PNG.
    """
    body: dict[str, Any] = {"goal": {"image_path": str(goal_image), "masks_path": str(goal_masks)},
                            "current": {"image_path": str(current_image), "masks_path": str(current_masks)}}
    if labels is not None:
        body["labels"] = list(labels)
    return _request(url, "/match", body, timeout)


def health(url: str = DEFAULT_URL, timeout: float = 10.0) -> dict[str, Any]:
    """``GET /health``: ``status``, ``matcher``, ``matches`` served, ``uptime_s``."""
    return _request(url, "/health", None, timeout)


def config(url: str = DEFAULT_URL, timeout: float = 10.0) -> dict[str, Any]:
    """``GET /config``: the service's matcher, config, crop settings, labels and limits."""
    return _request(url, "/config", None, timeout)
