"""The annotator's HTTP server (standard library only), bound to 127.0.0.1.

The door: any web page the user has open can send requests to 127.0.0.1, and a page on a
name that re-resolves to 127.0.0.1 (DNS rebinding) can read the answers. So every request
must name this server in ``Host`` (127.0.0.1 or localhost, this port), a request with an
``Origin`` must come from this server's own page, every API request carries the token made
at launch (in the address ``annotate`` prints, and from there in the page's requests: the
``X-Usdsprite-Token`` header, or ``?token=`` for images), a POST must be
``application/json`` of at most 1 MB holding one JSON object, and what is saved is checked
(every joint two finite numbers, frames in the footage, occlusions that parse) before a file
is written. A refused request, at the door or malformed, gets one log line and a 400 answer.
"""

from __future__ import annotations

import json
import secrets
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from usdsprite.annotate import load_annotations, save_annotations
from usdsprite.core.skeleton import HUMAN15
from usdsprite.errors import InputError, UsdSpriteError
from usdsprite.formats.media import color_frames, open_footage

STATIC = Path(__file__).resolve().parent / "static"
MAX_BODY = 1 << 20  # bytes


class Refused(Exception):
    """A request turned away: its HTTP status and the reason (one line)."""

    def __init__(self, status: HTTPStatus, reason: str):
        super().__init__(reason)
        self.status = status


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


class Annotator:
    """The footage (decoded once, kept as JPEG), the annotations folder, the last tracking."""

    def __init__(self, footage_path, folder, first_frame: int = 0, fps: float | None = None):
        self.footage_path = str(footage_path)
        self.footage = open_footage(footage_path, first_frame, fps)
        self.folder = Path(folder)
        self.first_frame, self.fps = first_frame, fps
        self.jpegs = {f: cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
                      for f, img in color_frames(self.footage)}
        self.lock = threading.Lock()
        self.token = secrets.token_urlsafe(18)  # made at each launch; in the printed address

    def info(self) -> dict:
        return {"frames": self.footage.frames, "size": list(self.footage.size), "fps": self.footage.fps,
                "joints": list(HUMAN15.names), "limbs": HUMAN15.limbs.tolist(),
                "footage": self.footage_path, "folder": str(self.folder)}

    def annotations(self) -> dict:
        if not self.folder.is_dir():
            return {"init": None, "keys": [], "occluded": []}
        found = load_annotations(self.folder)
        read = lambda p: json.loads(Path(p).read_text())  # noqa: E731
        return {"init": read(found["init"]) if found["init"] else None,
                "keys": [read(k) for k in found["keys"]], "occluded": found["occluded"]}

    def save(self, doc: dict) -> list[str]:
        init, keys, occluded = self.checked(doc)
        with self.lock:
            files = save_annotations(self.folder, init, keys, occluded)
        return [str(f) for f in files]

    def checked(self, doc: dict):
        """The annotations of a save request, each value checked; ``Refused`` (400) if not."""
        from usdsprite.track import joints_from_doc, parse_occlusion

        def bad(reason):
            return Refused(HTTPStatus.BAD_REQUEST, reason)
        unknown = sorted(set(doc) - {"init", "keys", "occluded"})
        if unknown:
            raise bad(f"unknown field {str(unknown[0])[:40]!r} (init, keys, occluded)")
        frames = set(self.footage.frames)
        init, keys, occluded = doc.get("init"), doc.get("keys") or [], doc.get("occluded") or []
        if not isinstance(keys, list) or not isinstance(occluded, list):
            raise bad("keys and occluded must be lists")
        if len(keys) > len(frames) or len(occluded) > 10 * len(frames):
            raise bad("more keys or occlusions than the footage has frames")
        for what, joints_doc in [("init", init)] * (init is not None) + [("key", k) for k in keys]:
            try:
                frame, pos = joints_from_doc(joints_doc)
            except InputError as exc:
                raise bad(f"{what}: {exc.args[0]}") from None
            if frame not in frames:
                raise bad(f"{what}: frame {frame} is not in the footage "
                          f"({min(frames)}-{max(frames)})")
            w, h = self.footage.size
            if (pos < -w).any() or (pos[:, 0] > 2 * w).any() or (pos[:, 1] > 2 * h).any():
                raise bad(f"{what} on frame {frame}: a joint lies far outside the {w}x{h} image")
        for spec in occluded:
            if not isinstance(spec, str) or len(spec) > 100:
                raise bad("every occlusion must be a string JOINT:FIRST-LAST or FIRST-LAST")
            try:
                _, a, b = parse_occlusion(spec)
            except InputError as exc:
                raise bad(exc.args[0]) from None
            if a not in frames or b not in frames:
                raise bad(f"occlusion {spec!r}: frames outside the footage")
        return init, keys, occluded

    def propose(self, frame: int) -> dict:
        """The landmark model's joints on ``frame`` (the person detector finds the person), for
        the user to correct instead of clicking all 15."""
        from usdsprite.track.landmarks import LandmarkModel, choose_detection, detect_people
        if frame not in self.jpegs:
            raise UsdSpriteError(f"no frame {frame} in the footage")
        img = cv2.imdecode(np.frombuffer(self.jpegs[frame], np.uint8), cv2.IMREAD_COLOR)
        person = choose_detection(detect_people(img))
        model = LandmarkModel("full")
        found = model(img, person.crop)
        found = model(img, found.crop)
        return {"frame": frame, "joints": np.round(found.joints, 2).tolist(),
                "confidence": np.round(found.confidence, 3).tolist()}

    def track(self) -> dict:
        from usdsprite.track import track_footage
        found = load_annotations(self.folder) if self.folder.is_dir() else {"init": None}
        if found["init"] is None:
            raise UsdSpriteError("save the joints of one frame first")
        result = track_footage(self.footage_path, found["init"], [(None, k) for k in found["keys"]],
                               found["occluded"], first_frame=self.first_frame, fps=self.fps)
        seq = result.sequence
        return {"frames": seq.frames.tolist(),
                "positions": np.round(np.nan_to_num(seq.positions), 2).tolist(),
                "visible": seq.visible.tolist(), "flagged": result.flagged}


def make_handler(app: Annotator):
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):  # quiet: the terminal is the user's
            pass

        def _send(self, body: bytes, kind: str, status=HTTPStatus.OK):
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, doc, status=HTTPStatus.OK):
            self._send(json.dumps(doc).encode(), "application/json", status)

        def _refuse(self, exc: Refused):
            method = self.command if self.command in ("GET", "POST") else "request"
            print(f"annotate: refused {method} {self.path.split('?')[0][:80]}: {exc}",
                  file=sys.stderr, flush=True)
            self.close_connection = True
            return self._json({"error": str(exc)}, exc.status)

        def _door(self, need_token: bool):
            """Host, Origin and token, checked before anything is read or answered."""
            port = self.server.server_address[1]
            own = {f"127.0.0.1:{port}", f"localhost:{port}"}
            if self.headers.get("Host", "") not in own:
                raise Refused(HTTPStatus.BAD_REQUEST, f"Host {self.headers.get('Host', '')[:60]!r} "
                              "is not this server (open the address annotate printed)")
            origin = self.headers.get("Origin")
            if origin is not None and origin not in {f"http://{h}" for h in own}:
                raise Refused(HTTPStatus.BAD_REQUEST, f"request from another page ({origin[:60]})")
            if need_token:
                query = parse_qs(urlsplit(self.path).query)
                given = self.headers.get("X-Usdsprite-Token") or (query.get("token") or [""])[0]
                if not secrets.compare_digest(given.encode(), app.token.encode()):
                    raise Refused(HTTPStatus.BAD_REQUEST, "missing or wrong token (open the "
                                  "address annotate printed, with its ?token=)")

        def do_GET(self):  # noqa: N802
            path = urlsplit(self.path).path
            try:
                self._door(need_token=path != "/app.js")
            except Refused as exc:
                return self._refuse(exc)
            if path in ("/", "/index.html"):
                return self._send((STATIC / "index.html").read_bytes(), "text/html; charset=utf-8")
            if path == "/app.js":
                return self._send((STATIC / "app.js").read_bytes(), "text/javascript; charset=utf-8")
            if path == "/api/info":
                return self._json(app.info())
            if path == "/api/annotations":
                return self._json(app.annotations())
            if path.startswith("/api/frame/"):
                try:
                    frame = int(path.rsplit("/", 1)[1].split(".")[0])
                    return self._send(app.jpegs[frame], "image/jpeg")
                except (ValueError, KeyError):
                    return self._json({"error": f"no frame {path[:60]}"}, HTTPStatus.NOT_FOUND)
            return self._json({"error": "not found"}, HTTPStatus.NOT_FOUND)

        def _body(self) -> dict:
            kind = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                raise Refused(HTTPStatus.BAD_REQUEST, f"Content-Type must be application/json, "
                              f"not {kind[:40] or 'none'!r}")
            text = self.headers.get("Content-Length", "")
            if not text.isdigit():
                raise Refused(HTTPStatus.BAD_REQUEST, f"Content-Length {text[:20]!r} is not a "
                              "byte count")
            length = int(text)
            if length > MAX_BODY:
                raise Refused(HTTPStatus.BAD_REQUEST, f"the body is {length} bytes, more than "
                              f"the {MAX_BODY} allowed")
            body = self.rfile.read(length)
            if len(body) != length:
                raise Refused(HTTPStatus.BAD_REQUEST, "the body ended early")
            return parse_body(body) if length else {}

        def do_POST(self):  # noqa: N802
            path = urlsplit(self.path).path
            try:
                self._door(need_token=True)
                doc = self._body()
                if path == "/api/annotations":
                    return self._json({"saved": app.save(doc)})
                if path == "/api/track":
                    return self._json(app.track())
                if path == "/api/propose":
                    frame = doc.get("frame")
                    if not isinstance(frame, int) or isinstance(frame, bool):
                        raise Refused(HTTPStatus.BAD_REQUEST, "propose needs {\"frame\": N}")
                    return self._json(app.propose(frame))
            except Refused as exc:
                return self._refuse(exc)
            except UsdSpriteError as exc:
                return self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            return self._json({"error": "not found"}, HTTPStatus.NOT_FOUND)

    return Handler


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):
        """One line, not a traceback: a client that hangs up is no error of ours."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            return
        print(f"annotate: request from {client_address[0]} failed: "
              f"{type(exc).__name__}: {str(exc)[:120]}", file=sys.stderr, flush=True)


def serve(app: Annotator, port: int = 0) -> ThreadingHTTPServer:
    """A server on 127.0.0.1 (``port`` 0: any free one); call ``serve_forever`` on it."""
    if not 0 <= int(port) <= 65535:
        raise InputError(f"--port {port} is not a port number (0-65535)")
    try:
        return _Server(("127.0.0.1", port), make_handler(app))
    except OSError as exc:
        raise InputError(f"cannot listen on 127.0.0.1:{port}: {exc.strerror or exc} "
                         "(another program has it? give another --port, or 0 for any free one)") from None
