"""Learned body landmarks: MediaPipe's BlazePose models run with Google's LiteRT runtime.

BlazePose works in two stages (Bazarevsky et al. 2020). A person detector finds the
person once, as a box with four key points (0: the hip centre, 1: a point whose distance
and direction from it give the body's size and lean). Each frame after that, the landmark
model sees a square crop rotated so the body stands upright in it: centred on the hip
centre, turned so that point 0 -> point 1 points up, its side 2.5 times their distance.
It returns 39 landmarks in crop pixels with a visibility and a presence each; landmarks
33 and 34 are the same two alignment points, from which the next frame's crop is made.
That rotated crop is what keeps a falling or lying body in view (an axis-aligned box
around the joints loses a person collapsing after 26 frames on the treadmill clips).

Landmark ``i`` of the 15 joints: the nose is the head, the neck and the pelvis are the
mid-points of the shoulders and of the hips; visibility is the joint's confidence. At the
levels with detail the feet are BlazePose's heel and foot-index points, the hands its index
and thumb points (:data:`JOINT_LANDMARKS`).

The models (``models/``) are vendored from the npm package ``@mediapipe/pose``
0.5.1675469404 (Apache-2.0), each checked against the SHA-256 in ``models/MODELS.json``
when it is loaded, so a corrupt or replaced file is refused rather than run.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from usdsprite.errors import InputError
from usdsprite.io.capture import captured_output

MODEL_DIR = Path(__file__).resolve().parent / "models"
MODELS = ("lite", "full", "heavy")
CROP = 256
DETECT = 224

#: BlazePose landmark index (or pair, averaged) of each joint of the most detailed level, in
#: its order: the 15 (BODY_25's order), then the feet (heels 30 and 29, foot indices 32 and
#: 31) and the hands (index 20 and 19, thumb 22 and 21); a level's joints are a prefix.
JOINT_LANDMARKS = ((0,), (11, 12), (12,), (14,), (16,), (11,), (13,), (15,), (23, 24), (24,),
                   (26,), (28,), (23,), (25,), (27,),
                   (30,), (32,), (29,), (31,), (20,), (22,), (19,), (21,))
HIP_CENTRE, SCALE_POINT = 33, 34
#: Each of the 39 landmarks' own index in a mirrored image: left and right change places
#: (eyes, ears, mouth corners, arms, hands, legs, feet); the nose and the alignment points stay.
MIRRORED = np.arange(39)
for _left in (1, 2, 3, 7, 9, *range(11, 33, 2)):
    _right = _left + 3 if _left <= 3 else _left + 1
    MIRRORED[_left], MIRRORED[_right] = _right, _left


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60, 60)))


def _check_file(name: str) -> Path:
    path = MODEL_DIR / name
    try:
        expected = json.loads((MODEL_DIR / "MODELS.json").read_text())["files"][name]["sha256"]
    except (OSError, KeyError, ValueError):
        raise InputError("the model list MODELS.json is missing or damaged; reinstall usdsprite",
                         path=MODEL_DIR / "MODELS.json") from None
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise InputError(f"cannot read the model file: {exc.strerror}; reinstall usdsprite",
                         path=path) from None
    if digest != expected:
        raise InputError(f"the model file is damaged (SHA-256 {digest[:12]}..., expected "
                         f"{expected[:12]}...); reinstall usdsprite", path=path)
    return path


@lru_cache(maxsize=None)
def _interpreter(name: str, threads: int, batch: int = 1):
    from ai_edge_litert.interpreter import Interpreter

    path = _check_file(name)
    try:
        with captured_output():  # LiteRT's own "INFO: Created TensorFlow Lite XNNPACK delegate"
            it = Interpreter(model_path=str(path), num_threads=threads)
            if batch != 1:
                it.resize_tensor_input(it.get_input_details()[0]["index"], [batch, CROP, CROP, 3])
            it.allocate_tensors()
    except (ValueError, RuntimeError) as exc:
        raise InputError(f"LiteRT cannot load the model: {str(exc).splitlines()[0]}", path=path) from None
    return it


def model_file(model: str) -> str:
    """The landmark model file for ``"lite"``, ``"full"`` or ``"heavy"``."""
    if model not in MODELS:
        raise InputError(f"unknown landmark model {model!r}; the models are "
                         f"{', '.join('blazepose-' + m for m in MODELS)}")
    return f"pose_landmark_{model}.tflite"


# --- crops -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Crop:
    """A square, rotated region of the image: centre, side (pixels) and rotation (radians,
    the angle the crop's up direction is turned by from the image's)."""

    centre: np.ndarray
    side: float
    rotation: float

    def matrix(self, size: int) -> np.ndarray:
        """``(2, 3)`` affine map from image pixels to crop pixels of a ``size`` square."""
        c, s = math.cos(-self.rotation), math.sin(-self.rotation)
        k = size / self.side
        a = k * np.array([[c, -s], [s, c]])
        b = size / 2 - a @ self.centre
        return np.hstack([a, b[:, None]])

    def to_image(self, pts: np.ndarray, size: int) -> np.ndarray:
        m = self.matrix(size)
        a, b = m[:, :2], m[:, 2]
        return (pts - b) @ np.linalg.inv(a).T


def crop_from_points(centre, scale_point, factor: float = 2.5) -> Crop:
    """BlazePose's crop: centred on ``centre``, turned so ``centre -> scale_point`` points up,
    side ``factor`` times their distance."""
    centre = np.asarray(centre, dtype=np.float64)
    v = np.asarray(scale_point, dtype=np.float64) - centre
    # the direction v makes with "up" (0, -1) in image pixels, y down
    rotation = math.atan2(v[0], -v[1])
    return Crop(centre, max(float(np.hypot(*v)) * factor, 8.0), rotation)


def crop_from_joints(joints: np.ndarray) -> Crop:
    """A first crop from 15 joints: the pelvis as the hip centre, the body's lean from the
    pelvis to the neck, the size from the joint farthest from the pelvis."""
    known = ~np.isnan(joints[:, 0])
    pelvis = joints[8] if known[8] else np.nanmean(joints, axis=0)
    up = joints[1] - pelvis if known[1] else np.array([0.0, -1.0])
    up = up / max(np.hypot(*up), 1e-6)
    reach = float(np.nanmax(np.hypot(*(joints[known] - pelvis).T))) * 1.15
    return crop_from_points(pelvis, pelvis + up * max(reach, 4.0))


# --- the landmark model ------------------------------------------------------------------------

@dataclass(frozen=True)
class Landmarks:
    """One frame's result: ``joints`` float64 (J, 2) image pixels (the model's level's
    joints: 15 for the body), ``confidence`` (J,),
    ``presence`` (the model's score that a person is in the crop) and the next ``crop``."""

    joints: np.ndarray
    confidence: np.ndarray
    presence: float
    crop: Crop


class LandmarkModel:
    """BlazePose's landmark model on rotated crops of BGR uint8 frames.

    With ``mirror`` the model also sees the crop mirrored left to right, in one batch of two,
    and the two answers are averaged (the mirrored one's landmarks put back: x mirrored, left
    and right exchanged). The model's errors on a crop and on its mirror image are partly
    independent, so the mean is nearer: on the treadmill clips 0.5-0.9 px less median error
    against OpenPose, for 1.7 times the model's time (a batch of two runs in 22 ms where one
    crop takes 13, full model, two threads). ``level`` (of the human skeleton) says which
    joints it gives: the body's 15, or with the feet or the hands too.
    """

    def __init__(self, model: str = "full", threads: int = 1, mirror: bool = True,
                 level: str = "body"):
        from usdsprite.core.skeleton import human_topology
        self.name = model
        self.mirror = mirror
        self._joints = JOINT_LANDMARKS[:human_topology(level).n_joints]
        self._it = _interpreter(model_file(model), threads, 2 if mirror else 1)
        self._in = self._it.get_input_details()[0]["index"]
        outs = self._it.get_output_details()
        self._lm = next(o["index"] for o in outs if tuple(o["shape"][1:]) == (195,))
        self._flag = next(o["index"] for o in outs if tuple(o["shape"][1:]) == (1,))

    def __call__(self, image: np.ndarray, crop: Crop) -> Landmarks:
        m = crop.matrix(CROP)
        patch = cv2.warpAffine(image, m, (CROP, CROP), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        x = cv2.cvtColor(patch, cv2.COLOR_BGR2RGB).astype(np.float32)[None] * np.float32(1 / 255)
        if self.mirror:
            x = np.concatenate([x, x[:, :, ::-1]])
        self._it.set_tensor(self._in, x)
        self._it.invoke()
        raw = self._it.get_tensor(self._lm).reshape(-1, 39, 5).astype(np.float64)
        flag = float(self._it.get_tensor(self._flag).mean())
        if self.mirror:  # the mirrored crop's answer, put back, averaged with the crop's
            back = raw[1, MIRRORED]
            back[:, 0] = CROP - back[:, 0]
            raw = (raw[0] + back) / 2
        else:
            raw = raw[0]
        presence = flag if 0.0 <= flag <= 1.0 else float(_sigmoid(flag))
        pts = crop.to_image(raw[:, :2], CROP)
        vis = _sigmoid(raw[:, 3]) * _sigmoid(raw[:, 4])
        joints = np.stack([pts[list(i)].mean(axis=0) for i in self._joints])
        conf = np.array([vis[list(i)].min() for i in self._joints])
        nxt = crop_from_points(pts[HIP_CENTRE], pts[SCALE_POINT])
        return Landmarks(joints, conf * presence, presence, nxt)


# --- the person detector -----------------------------------------------------------------------

def _anchors() -> np.ndarray:
    """``(2254, 2)`` anchor centres of BlazePose's detector (MediaPipe's SSD anchor options for
    pose detection: 5 layers at strides 8, 16, 32, 32, 32, fixed anchor size, one aspect
    ratio plus the interpolated one: 2 anchors a cell, layers of one stride merged)."""
    strides = [8, 16, 32, 32, 32]
    out = []
    layer = 0
    while layer < len(strides):
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            last += 1
        per_cell = 2 * (last - layer)
        fm = math.ceil(DETECT / strides[layer])
        for y in range(fm):
            for x in range(fm):
                out.extend([((x + 0.5) / fm, (y + 0.5) / fm)] * per_cell)
        layer = last
    return np.array(out)


@dataclass(frozen=True)
class Detection:
    """A detected person: score, box ``(x, y, w, h)`` in image pixels, and the first crop."""

    score: float
    box: tuple[float, float, float, float]
    crop: Crop


#: Searching tiles when the whole frame finds nobody: squares of these shares of the frame's
#: shorter side, each overlapping the next by half. A person a quarter of the frame high is
#: at least a third of a tile's side in the smaller ones, where the detector finds them.
TILE_SIDES = (0.75, 0.5)
#: Beside someone the whole frame found, a tile's detection counts from this score (below it,
#: tiles take a hand or a knee for another person's face: 0.52-0.79 on the shared clips; the
#: second of the two people scores 0.97).
TILE_EXTRA_SCORE = 0.9


def detect_people(image: np.ndarray, min_score: float = 0.5, region=None,
                  everyone: bool = False) -> list[Detection]:
    """People in a BGR uint8 image, best first (after non-maximum suppression).

    The detector sees 224 x 224 pixels: the whole frame, or with ``region`` (x, y, w, h)
    a square 1.5 times the region's longer side around it, where a person who is small in
    the frame is large enough to be found (one of two people in a 1080p frame scored 0.37
    on the whole frame and 0.97 there). When the whole frame finds nobody, or with
    ``everyone``, overlapping tiles of :data:`TILE_SIDES` are searched too (larger first,
    until a size finds somebody), so a person a quarter of a 1080p or 4K frame high is found
    anywhere in it; those the whole frame found come first, best first, then the tiles'.
    """
    found = _detect_in(image, min_score, region)
    if region is not None or (found and not everyone):
        return found
    h, w = image.shape[:2]
    for share in TILE_SIDES:
        side = share * min(h, w)
        xs = np.unique(np.r_[np.arange(0, max(w - side, 0) + 1, side / 2), max(w - side, 0)])
        ys = np.unique(np.r_[np.arange(0, max(h - side, 0) + 1, side / 2), max(h - side, 0)])
        more: list[Detection] = []
        for y in ys:
            for x in xs:
                for d in _detect_in(image, min_score, (x + side / 6, y + side / 6, side / 1.5, side / 1.5)):
                    if found and d.score < TILE_EXTRA_SCORE:
                        continue
                    if not any(_same_person(d, e) for e in found + more):
                        more.append(d)
        found += sorted(more, key=lambda d: -d.score)
        if more:
            return found
    return found


def _detect_in(image: np.ndarray, min_score: float = 0.5, region=None) -> list[Detection]:
    """People the detector finds in one look: the whole frame, or the square 1.5 times
    ``region``'s longer side around it, seen at 224 x 224 pixels."""
    it = _interpreter("pose_detection.tflite", 1)
    h, w = image.shape[:2]
    if region is None:
        side = max(h, w)
        ox, oy = (w - side) / 2, (h - side) / 2
    else:
        rx, ry, rw, rh = (float(v) for v in region)
        side = 1.5 * max(rw, rh)
        ox, oy = rx + rw / 2 - side / 2, ry + rh / 2 - side / 2
    m = np.array([[DETECT / side, 0, -ox * DETECT / side], [0, DETECT / side, -oy * DETECT / side]])
    patch = cv2.warpAffine(image, m, (DETECT, DETECT), flags=cv2.INTER_AREA,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    x = cv2.cvtColor(patch, cv2.COLOR_BGR2RGB).astype(np.float32)[None] / np.float32(127.5) - 1
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    outs = sorted(it.get_output_details(), key=lambda o: int(np.prod(o["shape"])))
    scores = _sigmoid(it.get_tensor(outs[0]["index"]).reshape(-1))
    raw = it.get_tensor(outs[1]["index"]).reshape(-1, 12).astype(np.float64)
    anchors = _anchors()
    keep = np.flatnonzero(scores >= min_score)
    found = []
    for i in keep[np.argsort(-scores[keep])]:
        cx, cy = raw[i, 0] / DETECT + anchors[i, 0], raw[i, 1] / DETECT + anchors[i, 1]
        bw, bh = raw[i, 2] / DETECT, raw[i, 3] / DETECT
        kp = raw[i, 4:12].reshape(4, 2) / DETECT + anchors[i]
        to_img = lambda p: p * side + [ox, oy]  # noqa: E731
        box = np.array([*to_img(np.array([cx - bw / 2, cy - bh / 2])), bw * side, bh * side])
        if any(_iou(box, d.box) > 0.3 for d in found):
            continue
        found.append(Detection(float(scores[i]), tuple(float(v) for v in box),
                               crop_from_points(to_img(kp[0]), to_img(kp[1]))))
    return found


def _same_person(a: Detection, b: Detection) -> bool:
    """Two detections of one person: boxes that overlap much, or either's centre inside the
    other's box (a tile sees the person at another size than the whole frame does)."""
    def centre(d):
        return d.box[0] + d.box[2] / 2, d.box[1] + d.box[3] / 2

    def inside(p, box):
        return box[0] <= p[0] <= box[0] + box[2] and box[1] <= p[1] <= box[1] + box[3]
    return (_iou(np.asarray(a.box), b.box) > 0.3 or inside(centre(a), b.box)
            or inside(centre(b), a.box))


def _iou(a, b) -> float:
    ax1, ay1, ax2, ay2 = a[0], a[1], a[0] + a[2], a[1] + a[3]
    bx1, by1, bx2, by2 = b[0], b[1], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax2, bx2) - max(ax1, bx1))
    ih = max(0.0, min(ay2, by2) - max(ay1, by1))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def choose_detection(found: list[Detection], box=None) -> Detection:
    """The person ``box`` (x, y, w, h) covers best, or else the most confident one. A
    person whose detection box (head and shoulders) is not centred inside ``box`` is not
    the one the user boxed, however much the boxes overlap."""
    if box is None:
        if not found:
            raise InputError("the person detector finds nobody on the first frame; give the "
                             "joints with --init, or a box around the person with --init-box")
        return found[0]
    x, y, w, h = (float(v) for v in box)
    inside = [d for d in found if x <= d.box[0] + d.box[2] / 2 <= x + w
              and y <= d.box[1] + d.box[3] / 2 <= y + h]
    if not inside:
        raise InputError(f"--init-box {','.join(f'{v:g}' for v in box)}: the person detector finds "
                         "nobody inside it on the first frame; draw it around the whole person, or "
                         "give the joints with --init")
    return max(inside, key=lambda d: _iou(np.asarray(box, float), d.box))
