"""LocalPage: a small web page served on localhost from a background thread, the shared mechanism
of the two-view page and the questionnaire page."""

from __future__ import annotations

import http.server
import json
import threading


class LocalPage:
    """Serves ``GET /`` (`html()`), ``GET /state`` (`state()` as JSON) and ``POST`` routes
    (`post(path, payload)`, a JSON object in and ``(status, dict)`` out, None for no such route)
    with a ThreadingHTTPServer on a daemon thread between `start` and `stop` (or ``with``).
    Every reply is ``no-store``: pages poll ``/state`` and must never see a stale one; and
    origin-keyed (``Origin-Agent-Cluster``), so the page runs in a process of its own."""

    def __init__(self, host: str = "localhost", port: int = 0, thread_name: str = "local-page"):
        self.host = host
        self._port = port
        self._thread_name = thread_name
        self._server: http.server.ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    def html(self) -> str:
        raise NotImplementedError

    def state(self) -> dict:
        raise NotImplementedError

    def post(self, path: str, payload: dict) -> tuple[int, dict] | None:
        """Handle a POST to `path`; None: there is no such route (404)."""
        return None

    def start(self):
        """Start serving (on `port`, or a free one for port 0); returns self."""
        if self._server is not None:
            return self
        page = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._reply(200, "text/html; charset=utf-8", page.html().encode())
                elif path == "/state":
                    self._json(200, page.state())
                else:
                    self._reply(404, "text/plain; charset=utf-8", b"not found\n")

            def do_POST(self):
                path = self.path.split("?", 1)[0]
                try:
                    length = int(self.headers.get("Content-Length") or 0)
                    payload = json.loads(self.rfile.read(length) or b"{}")
                    if not isinstance(payload, dict):
                        raise ValueError("expected a JSON object")
                except (ValueError, UnicodeDecodeError) as e:
                    self._json(400, {"error": f"bad request: {e}"})
                    return
                reply = page.post(path, payload)
                if reply is None:
                    self._reply(404, "text/plain; charset=utf-8", b"not found\n")
                else:
                    self._json(*reply)

            def _json(self, code: int, payload: dict):
                self._reply(code, "application/json", json.dumps(payload).encode())

            def _reply(self, code: int, content_type: str, body: bytes):
                self.send_response(code)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                # Origin-keyed: Chromium then runs the page apart from the Meshcat iframes it
                # frames (same site: localhost), whose mesh loading and drawing would otherwise
                # hold up the page's key events and its input heartbeat for up to a second.
                self.send_header("Origin-Agent-Cluster", "?1")
                self.end_headers()
                try:
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the page went (closed, reloaded) before its answer: nobody to tell

            def log_message(self, format, *args):  # pages poll several times a second
                pass

        server = http.server.ThreadingHTTPServer((self.host, self._port), Handler)
        server.daemon_threads = True  # a browser's open connections never block exit
        self._server = server
        self._thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name=self._thread_name, daemon=True)
        self._thread.start()
        return self

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError(f"{type(self).__name__} is not started; call start() first")
        return self._server.server_address[1]

    @property
    def url(self) -> str:
        """The page's address (once started)."""
        return f"http://{self.host}:{self.port}/"

    def stop(self) -> None:
        """Stop serving (a page open in a browser keeps its last state)."""
        server, thread = self._server, self._thread
        self._server = self._thread = None
        if server is not None:
            server.shutdown()
            server.server_close()
        if thread is not None:
            thread.join(timeout=5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
