"""OpenPose per-frame JSON files (``*_keypoints.json``): read a folder, write one.

One file per frame; the frame number is the last number in the file name
(``clip_000000000012_keypoints.json`` is frame 12, ``007.json`` frame 7).
Each file lists ``people`` with a flat ``pose_keypoints_2d`` of x, y,
confidence triples (BODY_25 or COCO-18 layout).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

from usdsprite.core.keypoints import BODY_25, BODY_25_FEET, OPENPOSE_COCO_18
from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.errors import InputError, OutputError
from usdsprite.io.atomic import output_folder, temporary_beside

LAYOUTS = {len(BODY_25): BODY_25, len(OPENPOSE_COCO_18): OPENPOSE_COCO_18}


#: Largest frame number accepted in a file name (frame numbers are 32-bit in USD time codes).
MAX_FRAME = 2**31 - 1


def frame_number(path: Path) -> int:
    numbers = re.findall(r"\d+", path.stem)
    if not numbers:
        raise InputError("no frame number in the file name", path=path)
    n = int(numbers[-1])
    if n > MAX_FRAME:
        raise InputError(f"frame number {numbers[-1]} in the file name is larger than {MAX_FRAME}",
                         path=path)
    return n


def read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from exc
    except UnicodeDecodeError:
        raise InputError("not a JSON text file (bad UTF-8)", path=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path=path,
                         where=f"line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise InputError("the JSON nests too deeply to be keypoints", path=path) from None


def _finite_keypoints(values, path: Path, what: str) -> np.ndarray:
    try:
        kp = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what} is not a list of numbers", path=path) from None
    if kp.ndim != 1 or kp.size % 3:
        raise InputError(f"{what} must be a flat list of x, y, confidence triples", path=path)
    kp = kp.reshape(-1, 3)
    used = kp[:, 2] > 0
    if not np.isfinite(kp[:, 2]).all() or not np.isfinite(kp[used, :2]).all():
        raise InputError(f"{what} holds NaN or infinite values", path=path)
    return kp


def read_folder(folder) -> tuple[list[int], list[np.ndarray], list[list[int | None]], tuple[str, ...]]:
    """Read every ``*.json`` in ``folder``.

    Returns frame numbers (sorted), per-frame keypoint arrays ``(P, K, 3)``,
    per-frame person ids (None where OpenPose gave -1) and the layout names.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder of OpenPose JSON files", path=folder)
    files = sorted(folder.glob("*.json"))
    if not files:
        raise InputError("the folder holds no *.json files", path=folder)
    numbered = sorted(((frame_number(f), f) for f in files), key=lambda t: t[0])
    for (a, fa), (b, fb) in zip(numbered, numbered[1:]):
        if a == b:
            raise InputError(f"frame {a} appears twice: {fa.name} and {fb.name}", path=folder)
    frames, people, ids = [], [], []
    layout = None
    for frame, path in numbered:
        doc = read_json(path)
        if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
            raise InputError("no 'people' list (not an OpenPose keypoints file)", path=path)
        poses, pids = [], []
        for n, entry in enumerate(doc["people"]):
            if not isinstance(entry, dict) or "pose_keypoints_2d" not in entry:
                raise InputError(f"person {n} has no pose_keypoints_2d", path=path)
            kp = _finite_keypoints(entry["pose_keypoints_2d"], path, f"person {n}'s pose_keypoints_2d")
            if not len(kp):
                continue
            if len(kp) not in LAYOUTS:
                raise InputError(f"{len(kp)} keypoints per person; BODY_25 (25) and COCO-18 (18) "
                                 "are supported", path=path)
            if layout is None:
                layout = LAYOUTS[len(kp)]
            elif len(kp) != len(layout):
                raise InputError(f"{len(kp)} keypoints here, {len(layout)} in earlier files", path=path)
            poses.append(kp)
            pid = entry.get("person_id", [-1])
            pid = pid[0] if isinstance(pid, list) and pid else pid
            ok = isinstance(pid, (int, float)) and not isinstance(pid, bool) and math.isfinite(pid)
            pids.append(int(pid) if ok and 0 <= pid <= MAX_FRAME else None)
        frames.append(frame)
        people.append(np.array(poses).reshape(len(poses), -1, 3) if poses else np.zeros((0, 0, 3)))
        ids.append(pids)
    if layout is None:
        raise InputError("no person is detected in any file", path=folder)
    people = [p if len(p) else np.zeros((0, len(layout), 3)) for p in people]
    return frames, people, ids, layout


#: OpenPose's 21 hand keypoints: the wrist is 0, the thumb's tip 4, the index's tip 8.
HAND_KEYPOINTS = {"wrist": 0, "thumb": 4, "index": 8}


def _hand(seq: SkeletonSequence, i: int, side: str) -> list[float]:
    """Frame ``i``'s OpenPose hand keypoints of one side: wrist, thumb and index where the
    skeleton has its hand's detail, the rest (0, 0, 0); none without it."""
    s = side[0]
    if f"{s}_index" not in seq.topology.names:
        return []
    kp = np.zeros((21, 3))
    for part, slot in HAND_KEYPOINTS.items():
        j = seq.topology.index(f"{s}_{part}")
        if not np.isnan(seq.positions[i, j, 0]):
            kp[slot] = (*seq.positions[i, j], max(float(seq.confidence[i, j]), 1e-3))
    return [round(float(v), 5) for v in kp.ravel()]


def write_folder(seq: SkeletonSequence, folder, prefix: str = "") -> list[Path]:
    """Write ``seq`` (the human skeleton, any level) as BODY_25 files
    ``<prefix>_<frame:012d>_keypoints.json``: the feet's big toes and heels filled where it has
    feet, the hands' wrist, thumb and index where it has hands.

    Missing joints and the keypoints the skeleton has not are written as (0, 0, 0),
    as OpenPose does. Files appear complete or not at all: each is written to
    a temporary name and renamed.
    """
    from usdsprite.core.skeleton import level_of
    if not level_of(seq.topology):
        raise OutputError("OpenPose BODY_25 needs the human skeleton (at any level of detail); "
                          f"this one has joints {', '.join(seq.topology.names[:5])}, ...", path=folder)
    # the body's 15 keypoints, and the feet's big toes and heels where the skeleton has them
    # (small toes, eyes and ears are (0, 0, 0): not detected)
    feet = [j for j in BODY_25_FEET if j in seq.topology.names]  # a level's body is its first 15
    slots = list(range(15)) + [BODY_25.index(BODY_25_FEET[j]) for j in feet]
    joints = list(range(15)) + [seq.topology.index(j) for j in feet]
    folder = Path(folder)
    output_folder(folder, folder)
    prefix = prefix or "frame"
    written = []
    for i, frame in enumerate(seq.frames.tolist()):
        kp = np.zeros((len(BODY_25), 3))
        pos, conf = seq.positions[i, joints], seq.confidence[i, joints]
        present = ~np.isnan(pos[:, 0])
        kp[slots, :2] = np.where(present[:, None], pos, 0.0)
        kp[slots, 2] = np.where(present, np.maximum(conf, 1e-3), 0.0)
        hands = {side: _hand(seq, i, side) for side in ("left", "right")}
        doc = {"version": 1.3, "people": [{
            "person_id": [-1],
            "pose_keypoints_2d": [round(float(v), 5) for v in kp.ravel()],
            "face_keypoints_2d": [], "hand_left_keypoints_2d": hands["left"],
            "hand_right_keypoints_2d": hands["right"],
            "pose_keypoints_3d": [], "face_keypoints_3d": [], "hand_left_keypoints_3d": [],
            "hand_right_keypoints_3d": []}]}
        target = folder / f"{prefix}_{frame:012d}_keypoints.json"
        tmp = None
        try:
            tmp = temporary_beside(target)
            tmp.write_text(json.dumps(doc), encoding="utf-8")
            os.replace(tmp, target)
        except OSError as exc:
            if tmp and os.path.exists(tmp):
                os.unlink(tmp)
            raise OutputError(f"cannot write: {exc.strerror}", path=target) from exc
        written.append(target)
    return written
