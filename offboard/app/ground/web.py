"""The web dashboard: a local HTTP server (127.0.0.1 by default) that serves one page and a
Server-Sent-Events stream of the ground station's snapshots (``rate_hz``, default 20 Hz).

No external network: the page has no outside resources (canvas drawing, inline script).

    GET /               the dashboard (dashboard.html)
    GET /api/snapshot   one snapshot (JSON)
    GET /api/stream     text/event-stream, one ``data: <snapshot JSON>`` per frame
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

log = logging.getLogger(__name__)


def _page() -> bytes:
    return resources.files("offboard.app.ground").joinpath("dashboard.html").read_bytes()


class Dashboard:
    """``Dashboard(station.snapshot, port).start()``; ``url`` once started; ``close()``."""

    def __init__(
        self,
        snapshot: Callable[[], dict[str, Any]],
        port: int = 8080,
        host: str = "127.0.0.1",
        rate_hz: float = 20.0,
    ) -> None:
        self._snapshot = snapshot
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._page = _page()
        dash = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: Any) -> None:
                log.debug("web: " + format, *args)

            def _send(self, code: int, ctype: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(200, "text/html; charset=utf-8", dash._page)
                elif path == "/api/snapshot":
                    body = json.dumps(dash._snapshot(), allow_nan=False).encode()
                    self._send(200, "application/json", body)
                elif path == "/api/stream":
                    self._stream()
                else:
                    self._send(404, "text/plain", b"not found\n")

            def _stream(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.send_header("Connection", "close")
                self.end_headers()
                self.close_connection = True
                next_t = time.monotonic()
                try:
                    while not dash._stop.is_set():
                        data = json.dumps(dash._snapshot(), allow_nan=False)
                        self.wfile.write(f"data: {data}\n\n".encode())
                        self.wfile.flush()
                        next_t += dash._period
                        delay = next_t - time.monotonic()
                        if delay > 0:
                            dash._stop.wait(delay)
                        else:
                            next_t = time.monotonic()
                except (BrokenPipeError, ConnectionResetError, OSError):
                    return

        self._server = ThreadingHTTPServer((host, port), Handler)
        self._server.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self._server.server_address[1])

    @property
    def url(self) -> str:
        host = str(self._server.server_address[0])
        return f"http://{host}:{self.port}/"

    def start(self) -> Dashboard:
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="ground-web", daemon=True
        )
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
