"""The annotator's HTTP server (standard library only), bound to 127.0.0.1."""

from __future__ import annotations

import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np

from usdsprite.annotate import load_annotations, save_annotations
from usdsprite.core.skeleton import HUMAN15
from usdsprite.errors import InputError, UsdSpriteError
from usdsprite.formats.footage import color_frames, open_footage

STATIC = Path(__file__).resolve().parent / "static"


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
        with self.lock:
            files = save_annotations(self.folder, doc.get("init"), doc.get("keys", []),
                                     doc.get("occluded", []))
        return [str(f) for f in files]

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
            self.end_headers()
            self.wfile.write(body)

        def _json(self, doc, status=HTTPStatus.OK):
            self._send(json.dumps(doc).encode(), "application/json", status)

        def do_GET(self):  # noqa: N802
            path = self.path.split("?")[0]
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
                    return self._json({"error": f"no frame {path}"}, HTTPStatus.NOT_FOUND)
            return self._json({"error": "not found"}, HTTPStatus.NOT_FOUND)

        def do_POST(self):  # noqa: N802
            length = int(self.headers.get("Content-Length", 0))
            try:
                doc = json.loads(self.rfile.read(length) or b"{}")
                if self.path == "/api/annotations":
                    return self._json({"saved": app.save(doc)})
                if self.path == "/api/track":
                    return self._json(app.track())
                if self.path == "/api/propose":
                    return self._json(app.propose(int(doc["frame"])))
            except UsdSpriteError as exc:
                return self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
            except (ValueError, KeyError, TypeError) as exc:
                return self._json({"error": f"bad request: {exc}"}, HTTPStatus.BAD_REQUEST)
            return self._json({"error": "not found"}, HTTPStatus.NOT_FOUND)

    return Handler


def serve(app: Annotator, port: int = 0) -> ThreadingHTTPServer:
    """A server on 127.0.0.1 (``port`` 0: any free one); call ``serve_forever`` on it."""
    if not 0 <= int(port) <= 65535:
        raise InputError(f"--port {port} is not a port number (0-65535)")
    try:
        return ThreadingHTTPServer(("127.0.0.1", port), make_handler(app))
    except OSError as exc:
        raise InputError(f"cannot listen on 127.0.0.1:{port}: {exc.strerror or exc} "
                         "(another program has it? give another --port, or 0 for any free one)") from None
