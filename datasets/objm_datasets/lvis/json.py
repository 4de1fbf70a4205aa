"""Streaming reader for LVIS/COCO-style annotation JSON: one top-level array element at a time.

``json.load`` of ``lvis_v1_train.json`` (~1 GB, 1.27M annotations with polygon lists)
builds several GB of Python objects. This reader walks the top-level object and hands
each element of its arrays (``annotations``, ``images``, ``categories``) to a callback
with the element's byte span in the file, so a caller can keep a few numbers per
annotation and re-read only the annotations it needs later (:func:`read_span`).

The file is decoded as latin-1, which maps every byte to one character: positions in the
text are byte offsets in the file. JSON structure is ASCII, so parsing is unaffected;
strings a caller keeps (names, URLs) are turned back into UTF-8 with :func:`fix_text`.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Callable

from objm.errors import DataError

__all__ = ["stream_top_level", "read_span", "fix_text"]

_CHUNK = 1 << 22  # 4 MiB of text per read
_MAX_ELEMENT = 1 << 26  # an array element larger than 64 MiB is taken for a broken file
_WS = re.compile(r"[ \t\n\r]*")
_DECODER = json.JSONDecoder()

#: handler(key, element, start_byte, end_byte) for an element of a streamed array.
Handler = Callable[[str, Any, int, int], None]


def fix_text(value: str) -> str:
    """A string decoded from the latin-1 view, as the UTF-8 text the file holds."""
    try:
        return value.encode("latin-1").decode("utf-8")
    except (UnicodeEncodeError, UnicodeDecodeError):  # already real text (e.g. from a \\u escape)
        return value


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh = open(path, "rb")
        self.buf = ""
        self.base = 0  # file offset of buf[0]
        self.pos = 0
        self.eof = False

    def close(self) -> None:
        self.fh.close()

    def error(self, what: str, at: int | None = None) -> DataError:
        where = self.base + (self.pos if at is None else at)
        return DataError(f"{self.path}: malformed JSON at byte {where}: {what}",
                         hint="the file is damaged or not an LVIS annotation file; download it again")

    def fill(self) -> bool:
        if self.eof:
            return False
        data = self.fh.read(_CHUNK)
        if not data:
            self.eof = True
            return False
        # Drop what is consumed, so the buffer holds about one chunk, not the file.
        self.buf = self.buf[self.pos:] + data.decode("latin-1")
        self.base += self.pos
        self.pos = 0
        return True

    def peek(self) -> str | None:
        """The next non-blank character (not consumed), or None at the end of the file."""
        while True:
            self.pos = _WS.match(self.buf, self.pos).end()
            if self.pos < len(self.buf):
                return self.buf[self.pos]
            if not self.fill():
                return None

    def expect(self, chars: str) -> str:
        ch = self.peek()
        if ch is None or ch not in chars:
            found = "end of file" if ch is None else repr(ch)
            raise self.error(f"expected {' or '.join(repr(c) for c in chars)}, found {found}")
        self.pos += 1
        return ch

    def value(self) -> tuple[Any, int, int]:
        """Decode the JSON value at the cursor; return it with its byte span."""
        if self.peek() is None:
            raise self.error("unexpected end of file")
        while True:
            try:
                obj, end = _DECODER.raw_decode(self.buf, self.pos)
            except json.JSONDecodeError as exc:
                # Most likely the value runs past the buffer: read on and retry, within reason.
                if len(self.buf) - self.pos < _MAX_ELEMENT and self.fill():
                    continue
                raise self.error(exc.msg, exc.pos) from None
            if end == len(self.buf) and self.fill():
                continue  # a number may go on in the next chunk
            start = self.base + self.pos
            self.pos = end
            return obj, start, self.base + end


def stream_top_level(path: str | Path, arrays: set[str], handler: Handler) -> dict[str, Any]:
    """Walk a JSON object file, streaming the arrays named in ``arrays``.

    Args:
        path: the JSON file; its top level must be an object.
        arrays: keys whose array elements go to ``handler`` one by one (not kept).
        handler: called as ``handler(key, element, start, end)`` with the element's byte span.

    Returns:
        The other top-level keys with their (fully decoded) values; a streamed key maps to
        its element count.

    Raises:
        DataError: naming the file, if it is not valid JSON or its top level is not an object,
            or a streamed key does not hold an array.
    """
    path = Path(path)
    reader = _Reader(path)
    rest: dict[str, Any] = {}
    try:
        if reader.peek() != "{":
            raise DataError(f"{path}: not a JSON object (an LVIS annotation file starts with '{{')")
        reader.expect("{")
        if reader.peek() == "}":
            reader.pos += 1
            return rest
        while True:
            key, _, _ = reader.value()
            if not isinstance(key, str):
                raise reader.error("expected a key string")
            reader.expect(":")
            if key in arrays:
                if reader.peek() != "[":
                    raise DataError(f"{path}: '{key}' must be a list")
                reader.expect("[")
                count = 0
                if reader.peek() == "]":
                    reader.pos += 1
                else:
                    while True:
                        element, start, end = reader.value()
                        handler(key, element, start, end)
                        count += 1
                        if reader.expect(",]") == "]":
                            break
                rest[key] = count
            else:
                rest[key] = reader.value()[0]
            if reader.expect(",}") == "}":
                break
        if reader.peek() is not None:
            raise reader.error("extra data after the top-level object")
        return rest
    finally:
        reader.close()


def read_span(fh: Any, start: int, end: int, path: str | Path) -> Any:
    """Decode the JSON value stored at bytes ``start:end`` of an open binary file.

    Args:
        fh: the file, opened ``"rb"``.
        start: first byte of the value.
        end: one past its last byte.
        path: the file's name, for error messages.

    Returns:
        The decoded value.
    """
    fh.seek(start)
    raw = fh.read(end - start)
    try:
        return json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: bytes {start}-{end} no longer hold the annotation indexed there ({exc})",
                        hint="the file changed while it was read; rerun to index it again") from None
