"""The annotator's HTTP server, behind usdsprite's local door (:mod:`usdsprite.web.door`:
127.0.0.1 only, Host and Origin checked, a launch token, JSON bodies of bounded size). What is
saved is checked here (every joint two finite numbers, frames in the footage, occlusions that
parse) before a file is written.
"""

from __future__ import annotations

import json
import threading
from http import HTTPStatus
from pathlib import Path

import cv2
import numpy as np

from usdsprite.annotate import load_annotations, save_annotations
from usdsprite.core.skeleton import HUMAN15, human_topology
from usdsprite.errors import InputError, UsdSpriteError
from usdsprite.formats.media import color_frames, open_footage
from usdsprite.web import door
from usdsprite.web.door import Refused

STATIC = Path(__file__).resolve().parent / "static"


class Annotator:
    """The footage (decoded once, kept as JPEG), the annotations folder, the last tracking."""

    def __init__(self, footage_path, folder, first_frame: int = 0, fps: float | None = None,
                 detail: str = "body"):
        self.footage_path = str(footage_path)
        self.detail = detail  # the skeleton's level: the body's joints must be clicked, the rest may be
        self.topology = human_topology(detail)
        self.footage = open_footage(footage_path, first_frame, fps)
        self.folder = Path(folder)
        self.first_frame, self.fps = first_frame, fps
        self.jpegs = {f: cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
                      for f, img in color_frames(self.footage)}
        self.lock = threading.Lock()
        self.token = door.launch_token()  # in the printed address

    def info(self) -> dict:
        return {"frames": self.footage.frames, "size": list(self.footage.size), "fps": self.footage.fps,
                "joints": list(self.topology.names), "limbs": self.topology.limbs.tolist(),
                "required": HUMAN15.n_joints, "detail": self.detail,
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
                frame, pos = joints_from_doc(joints_doc, self.topology)
            except InputError as exc:
                raise bad(f"{what}: {exc.args[0]}") from None
            if frame not in frames:
                raise bad(f"{what}: frame {frame} is not in the footage "
                          f"({min(frames)}-{max(frames)})")
            w, h = self.footage.size
            pos = pos[np.isfinite(pos).all(axis=1)]  # a foot not clicked: the model's to give
            if (pos < -w).any() or (pos[:, 0] > 2 * w).any() or (pos[:, 1] > 2 * h).any():
                raise bad(f"{what} on frame {frame}: a joint lies far outside the {w}x{h} image")
        for spec in occluded:
            if not isinstance(spec, str) or len(spec) > 100:
                raise bad("every occlusion must be a string JOINT:FIRST-LAST or FIRST-LAST")
            try:
                _, a, b = parse_occlusion(spec, self.topology)
            except InputError as exc:
                raise bad(exc.args[0]) from None
            if a not in frames or b not in frames:
                raise bad(f"occlusion {spec!r}: frames outside the footage")
        return init, keys, occluded

    def propose(self, frame: int) -> dict:
        """The landmark model's joints on ``frame`` (the person detector finds the person), for
        the user to correct instead of clicking every one."""
        from usdsprite.track.landmarks import LandmarkModel, choose_detection, detect_people
        if frame not in self.jpegs:
            raise UsdSpriteError(f"no frame {frame} in the footage")
        img = cv2.imdecode(np.frombuffer(self.jpegs[frame], np.uint8), cv2.IMREAD_COLOR)
        person = choose_detection(detect_people(img))
        model = LandmarkModel("full", level=self.detail)
        found = model(img, person.crop)
        found = model(img, found.crop)
        return {"frame": frame, "joints": np.round(found.joints, 2).tolist(),
                "confidence": np.round(found.confidence, 3).tolist()}

    def track(self) -> dict:
        from usdsprite.track import track_footage
        found = load_annotations(self.folder) if self.folder.is_dir() else {"init": None}
        if found["init"] is None:
            raise UsdSpriteError("save the joints of one frame first")
        from usdsprite.track.lk import TrackSettings
        result = track_footage(self.footage_path, found["init"], [(None, k) for k in found["keys"]],
                               found["occluded"], TrackSettings(detail=self.detail),
                               first_frame=self.first_frame, fps=self.fps)
        seq = result.sequence
        return {"frames": seq.frames.tolist(),
                "positions": np.round(np.nan_to_num(seq.positions), 2).tolist(),
                "visible": seq.visible.tolist(), "flagged": result.flagged}


def make_handler(app: Annotator) -> type[door.DoorHandler]:
    class Handler(door.DoorHandler):
        command_name = "annotate"
        token = app.token
        static = STATIC

        def get(self, path):
            if path == "/api/info":
                return self.send_json(app.info())
            if path == "/api/annotations":
                return self.send_json(app.annotations())
            if path.startswith("/api/frame/"):
                try:
                    frame = int(path.rsplit("/", 1)[1].split(".")[0])
                    return self.send_body(app.jpegs[frame], "image/jpeg")
                except (ValueError, KeyError):
                    return self.send_json({"error": f"no frame {path[:60]}"}, HTTPStatus.NOT_FOUND)
            return super().get(path)

        def post(self, path, doc):
            if path == "/api/annotations":
                return self.send_json({"saved": app.save(doc)})
            if path == "/api/track":
                return self.send_json(app.track())
            if path == "/api/propose":
                frame = doc.get("frame")
                if not isinstance(frame, int) or isinstance(frame, bool):
                    raise Refused(HTTPStatus.BAD_REQUEST, "propose needs {\"frame\": N}")
                return self.send_json(app.propose(frame))
            return super().post(path, doc)

    return Handler


def serve(app: Annotator, port: int = 0):
    """The annotator on 127.0.0.1 (``port`` 0: any free one); call ``serve_forever`` on it."""
    return door.serve(make_handler(app), port)
