"""The door of usdsprite's local pages: an HTTP server (standard library only) on 127.0.0.1.

Any web page the user has open can send requests to 127.0.0.1, and a page on a name that
re-resolves to 127.0.0.1 (DNS rebinding) can read the answers. So every request must name
this server in ``Host`` (127.0.0.1 or localhost, this port), a request with an ``Origin``
must come from this server's own page, every request but the page's public files carries
the token made at launch (in the address the command prints, and from there in the page's
requests: the ``X-Usdsprite-Token`` header, or ``?token=`` for images), and a POST must be
``application/json`` of at most :data:`MAX_BODY` bytes holding one JSON object. A refused
request gets one log line and a 400 answer; what a page saves is checked by its own
application before any file is written.
"""

from __future__ import annotations

import json
import secrets
import sys
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

from usdsprite.errors import InputError, UsdSpriteError

MAX_BODY = 1 << 20  # bytes


class Refused(Exception):
    """A request turned away: its HTTP status and the reason (one line)."""

    def __init__(self, status: HTTPStatus, reason: str):
        super().__init__(reason)
        self.status = status


def launch_token() -> str:
    """A token made at each launch, for the printed address."""
    return secrets.token_urlsafe(18)


def _no_constants(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def parse_body(body: bytes) -> dict:
    """The JSON object of a request body; ``Refused`` (400) for anything else."""
    try:
        doc = json.loads(body.decode("utf-8"), parse_constant=_no_constants)
    except RecursionError:
        raise Refused(HTTPStatus.BAD_REQUEST, "the JSON is nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise Refused(HTTPStatus.BAD_REQUEST, f"the body is not JSON: {str(exc)[:80]}") from None
    if not isinstance(doc, dict):
        raise Refused(HTTPStatus.BAD_REQUEST, f"expected a JSON object, got {type(doc).__name__}")
    return doc


#: A page's own files, served from its :attr:`DoorHandler.static` folder: path -> (file, type).
PAGE_FILES = {"/": ("index.html", "text/html; charset=utf-8"),
              "/index.html": ("index.html", "text/html; charset=utf-8"),
              "/app.js": ("app.js", "text/javascript; charset=utf-8")}


class DoorHandler(BaseHTTPRequestHandler):
    """A request handler behind the door. A page's handler sets :attr:`command_name` (for log
    lines and messages), :attr:`token`, :attr:`static` (the folder of its ``index.html`` and
    ``app.js``: the page, with the token; its script, without) and answers the rest in
    :meth:`get` and :meth:`post` (a ``UsdSpriteError`` there is a 400 with its message)."""

    command_name = "usdsprite"
    token = ""
    static = None
    public: frozenset = frozenset({"/app.js"})

    def get(self, path: str) -> None:
        self.send_json({"error": "not found"}, HTTPStatus.NOT_FOUND)

    def post(self, path: str, doc: dict) -> None:
        self.send_json({"error": "not found"}, HTTPStatus.NOT_FOUND)

    def log_message(self, *args):  # quiet: the terminal is the user's
        pass

    def send_body(self, body: bytes, kind: str, status=HTTPStatus.OK, headers: dict | None = None):
        self.send_response(status)
        self.send_header("Content-Type", kind)
        for name, value in (headers or {}).items():
            self.send_header(name, value)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(body)

    def send_json(self, doc, status=HTTPStatus.OK):
        self.send_body(json.dumps(doc).encode(), "application/json", status)

    def _refuse(self, exc: Refused):
        method = self.command if self.command in ("GET", "POST") else "request"
        print(f"{self.command_name}: refused {method} {self.path.split('?')[0][:80]}: {exc}",
              file=sys.stderr, flush=True)
        self.close_connection = True
        return self.send_json({"error": str(exc)}, exc.status)

    def _door(self, need_token: bool):
        """Host, Origin and token, checked before anything is read or answered."""
        port = self.server.server_address[1]
        own = {f"127.0.0.1:{port}", f"localhost:{port}"}
        if self.headers.get("Host", "") not in own:
            raise Refused(HTTPStatus.BAD_REQUEST, f"Host {self.headers.get('Host', '')[:60]!r} "
                          f"is not this server (open the address {self.command_name} printed)")
        origin = self.headers.get("Origin")
        if origin is not None and origin not in {f"http://{h}" for h in own}:
            raise Refused(HTTPStatus.BAD_REQUEST, f"request from another page ({origin[:60]})")
        if need_token:
            query = parse_qs(urlsplit(self.path).query)
            given = self.headers.get("X-Usdsprite-Token") or (query.get("token") or [""])[0]
            if not secrets.compare_digest(given.encode(), self.token.encode()):
                raise Refused(HTTPStatus.BAD_REQUEST, "missing or wrong token (open the address "
                              f"{self.command_name} printed, with its ?token=)")

    def _body(self) -> dict:
        kind = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if kind != "application/json":
            raise Refused(HTTPStatus.BAD_REQUEST, f"Content-Type must be application/json, "
                          f"not {kind[:40] or 'none'!r}")
        text = self.headers.get("Content-Length", "")
        if not text.isdigit():
            raise Refused(HTTPStatus.BAD_REQUEST, f"Content-Length {text[:20]!r} is not a byte count")
        length = int(text)
        if length > MAX_BODY:
            raise Refused(HTTPStatus.BAD_REQUEST, f"the body is {length} bytes, more than "
                          f"the {MAX_BODY} allowed")
        body = self.rfile.read(length)
        if len(body) != length:
            raise Refused(HTTPStatus.BAD_REQUEST, "the body ended early")
        return parse_body(body) if length else {}

    def do_GET(self):  # noqa: N802
        path = urlsplit(self.path).path
        try:
            self._door(need_token=path not in self.public)
        except Refused as exc:
            return self._refuse(exc)
        if self.static is not None and path in PAGE_FILES:
            name, kind = PAGE_FILES[path]
            return self.send_body((self.static / name).read_bytes(), kind)
        return self.get(path)

    def do_POST(self):  # noqa: N802
        path = urlsplit(self.path).path
        try:
            self._door(need_token=True)
            return self.post(path, self._body())
        except Refused as exc:
            return self._refuse(exc)
        except UsdSpriteError as exc:
            return self.send_json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):
        """One line, not a traceback: a client that hangs up is no error of ours."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            return
        print(f"{self.RequestHandlerClass.command_name}: request from {client_address[0]} failed: "
              f"{type(exc).__name__}: {str(exc)[:120]}", file=sys.stderr, flush=True)


def serve(handler: type[DoorHandler], port: int = 0) -> ThreadingHTTPServer:
    """A server on 127.0.0.1 (``port`` 0: any free one) answering with ``handler``; call
    ``serve_forever`` on it."""
    if not 0 <= int(port) <= 65535:
        raise InputError(f"--port {port} is not a port number (0-65535)")
    try:
        return _Server(("127.0.0.1", port), handler)
    except OSError as exc:
        raise InputError(f"cannot listen on 127.0.0.1:{port}: {exc.strerror or exc} "
                         "(another program has it? give another --port, or 0 for any free one)") from None
