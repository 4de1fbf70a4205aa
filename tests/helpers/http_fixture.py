"""A tiny HTTP file server on 127.0.0.1 for download tests: Range support, injectable faults."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path


@dataclass
class ServerState:
    """What the server serves and how it misbehaves.

    Attributes:
        root: folder whose files are served (URL path = relative path).
        ranges: honour ``Range`` requests (206); off, it always sends the whole file (200).
        drop_after: URL path → bytes after which the connection is cut, once per path.
        fail_status: URL path → HTTP status answered once (e.g. 503) before serving normally.
        requests: every (path, Range header) received, in order.
    """

    root: Path
    ranges: bool = True
    drop_after: dict[str, int] = field(default_factory=dict)
    fail_status: dict[str, int] = field(default_factory=dict)
    requests: list[tuple[str, str | None]] = field(default_factory=list)


def _handler(state: ServerState) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args) -> None:  # keep test output clean
            pass

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            path = self.path.split("?", 1)[0].lstrip("/")
            state.requests.append((path, self.headers.get("Range")))
            if path in state.fail_status:
                code = state.fail_status.pop(path)
                self.send_response(code)
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            file = state.root / path
            if not file.is_file():
                self.send_error(404, "Not Found")
                return
            data = file.read_bytes()
            start = 0
            rng = self.headers.get("Range")
            if rng and state.ranges and rng.startswith("bytes="):
                start = int(rng[6:].split("-", 1)[0])
                if start >= len(data):
                    self.send_response(416)
                    self.send_header("Content-Range", f"bytes */{len(data)}")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
            else:
                self.send_response(200)
            body = data[start:]
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Accept-Ranges", "bytes" if state.ranges else "none")
            self.end_headers()
            cut = state.drop_after.pop(path, None)
            if cut is not None and cut < len(body):
                # Announce the full length, send part of it, then hang up: an interrupted transfer.
                self.wfile.write(body[:cut])
                self.wfile.flush()
                self.close_connection = True
                return
            self.wfile.write(body)

    return Handler


class LocalServer:
    """Serve ``root`` on 127.0.0.1 (a free port) in a daemon thread; use as a context manager."""

    def __init__(self, root: Path) -> None:
        self.state = ServerState(root=Path(root))
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(self.state))
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        """Base URL, without a trailing slash."""
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def __enter__(self) -> "LocalServer":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._server.shutdown()
        self._server.server_close()
