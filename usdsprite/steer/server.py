"""The steering page's HTTP server, behind usdsprite's local door (:mod:`usdsprite.web.door`:
127.0.0.1 only, Host and Origin checked, a launch token, JSON bodies of bounded size). What a
request asks is checked by :class:`~usdsprite.steer.session.Session` before anything is
matched or written."""

from __future__ import annotations

import threading
from http import HTTPStatus
from pathlib import Path

from usdsprite.steer.session import Session
from usdsprite.web import door

STATIC = Path(__file__).resolve().parent / "static"


def make_handler(app: Session, token: str) -> type[door.DoorHandler]:
    class Handler(door.DoorHandler):
        command_name = "steer"
        public = frozenset({"/app.js"})

        def get(self, path):
            if path in ("/", "/index.html"):
                return self.send_body((STATIC / "index.html").read_bytes(), "text/html; charset=utf-8")
            if path == "/app.js":
                return self.send_body((STATIC / "app.js").read_bytes(), "text/javascript; charset=utf-8")
            if path == "/api/state":
                return self.send_json(app.state())
            for prefix, serve in (("/api/source/", app.source_jpeg), ("/api/sprite/", app.sprite_jpeg)):
                if path.startswith(prefix):
                    try:
                        return self.send_body(serve(int(path[len(prefix):].split(".")[0])), "image/jpeg")
                    except (ValueError, KeyError):
                        return self.send_json({"error": f"no frame {path[:60]}"}, HTTPStatus.NOT_FOUND)
            return super().get(path)

        def post(self, path, doc):
            answer = {"/api/rematch": app.rematch, "/api/why": app.why, "/api/save": app.save,
                      "/api/approve": app.approve}.get(path)
            if answer is None:
                return super().post(path, doc)
            return self.send_json(answer(doc))

    Handler.token = token
    return Handler


def serve(app: Session, port: int = 0):
    """The page on 127.0.0.1 (``port`` 0: any free one), the opened picks' frames encoded
    ahead in a thread; call ``serve_forever`` on the server, its ``token`` is the launch
    token."""
    token = door.launch_token()
    server = door.serve(make_handler(app, token), port)
    server.token = token
    server.warming = threading.Thread(target=app.warm, daemon=True)
    server.warming.start()
    return server
