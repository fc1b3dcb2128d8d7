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
        static = STATIC

        def get(self, path):
            if path == "/api/state":
                return self.send_json(app.state())
            try:
                if path.startswith("/api/source/"):  # /api/source/PICK.jpg: a library frame
                    return self.send_body(app.source_jpeg(int(path[12:].split(".")[0])), "image/jpeg")
                if path.startswith("/api/frame/"):  # /api/frame/I/PICK.jpg: what position I shows
                    i, pick = path[11:].split(".")[0].split("/")
                    data, kind = app.frame_jpeg(int(i), int(pick))
                    return self.send_body(data, "image/jpeg", headers={"X-Usdsprite-Shown": kind})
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
    """The page on 127.0.0.1 (``port`` 0: any free one), the frames around the page's encoded
    ahead in a thread; call ``serve_forever`` on the server (its ``token`` is the launch
    token), then :func:`close` it."""
    token = door.launch_token()
    server = door.serve(make_handler(app, token), port)
    server.token = token
    server.stop = threading.Event()
    server.warming = threading.Thread(target=app.warm, args=(server.stop,), daemon=True)
    server.warming.start()
    return server


def close(server) -> None:
    """Stop the encoding ahead (waiting for the frame it is on: a thread left inside
    OpenImageIO at exit aborts the process) and the server's socket."""
    server.stop.set()
    server.warming.join(10)
    server.server_close()
