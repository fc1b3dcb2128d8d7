"""2D detector keypoints: layouts, mapping onto the 15 joints, following one person.

Detector formats name their keypoints differently (OpenPose BODY_25 and
COCO-18, COCO-17, PoseTrack, JHMDB); each of the 15 human joints is found by
name, with fall-backs such as the neck as the mid-point of the shoulders
when a layout has no neck. A keypoint with confidence 0 is missing: it has
no position, never (0, 0).
"""

from __future__ import annotations

import numpy as np

from usdsprite.core.skeleton import HUMAN_JOINTS
from usdsprite.errors import InputError

BODY_25 = ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
           "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye",
           "REar", "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
OPENPOSE_COCO_18 = ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow",
                    "LWrist", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye",
                    "LEye", "REar", "LEar")
COCO_17 = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
           "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
           "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")

# For each human joint, alternatives in order of preference; an alternative
# lists normalised keypoint names whose mean is the joint.
_RULES = {
    "head": (("nose",), ("head",), ("headtop",)),
    "neck": (("neck",), ("lshoulder", "rshoulder")),
    "pelvis": (("midhip",), ("pelvis",), ("lhip", "rhip")),
}


def _normalise(name: str) -> str:
    n = name.lower().replace("_", "").replace(" ", "").replace("-", "")
    for long, short in (("right", "r"), ("left", "l")):
        if n.startswith(long):
            n = short + n[len(long):]
    return n


def layout_spec(names) -> list[tuple[int, ...]]:
    """For each of the 15 joints, the keypoint indices (averaged) that give it.

    Raises :class:`InputError` naming the joints the layout cannot provide.
    """
    index = {_normalise(n): i for i, n in enumerate(names)}
    spec, lost = [], []
    for joint in HUMAN_JOINTS:
        side, _, part = joint.partition("_")
        rules = _RULES.get(joint, ((side + part,),))
        for alt in rules:
            if all(a in index for a in alt):
                spec.append(tuple(index[a] for a in alt))
                break
        else:
            lost.append(joint)
    if lost:
        raise InputError(f"keypoint layout ({', '.join(list(names)[:6])}, ...) has no "
                         f"{', '.join(lost)}")
    return spec


def keypoints_to_joints(kp: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray]:
    """Map keypoints ``(..., K, 3)`` (x, y, confidence) to 15 joints.

    Returns positions ``float64 (..., 15, 2)`` (NaN where missing) and
    confidence ``float32 (..., 15)``. A joint made of several keypoints is
    missing unless all of them are present; its confidence is their minimum.
    """
    kp = np.asarray(kp, dtype=np.float64)
    conf = np.clip(kp[..., 2], 0.0, 1.0)
    xy = np.where((conf > 0)[..., None], kp[..., :2], np.nan)
    pos = np.stack([xy[..., list(idx), :].mean(axis=-2) for idx in spec], axis=-2)
    c = np.stack([conf[..., list(idx)].min(axis=-1) for idx in spec], axis=-1)
    c = np.where(np.isnan(pos[..., 0]), 0.0, c)
    return pos, c.astype(np.float32)


def _scale(pose: np.ndarray) -> float:
    ok = ~np.isnan(pose[:, 0])
    if ok.sum() < 2:
        return 1.0
    span = np.nanmax(pose[ok], axis=0) - np.nanmin(pose[ok], axis=0)
    return float(max(np.hypot(*span), 1.0))


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    if not both.any():
        return np.inf
    return float(np.median(np.linalg.norm(a[both] - b[both], axis=1)))


def follow_person(people: list[np.ndarray], confidences: list[np.ndarray],
                  ids: list[list[int | None]] | None = None, person: int | None = None,
                  gate: float = 0.5) -> np.ndarray:
    """Pick one person per frame, following the same individual throughout.

    Parameters
    ----------
    people : list of float64 (P_f, J, 2)
        Candidate poses per frame (NaN where a joint is missing).
    confidences : list of float32 (P_f, J)
        Their confidences.
    ids : list of list, optional
        Detector track ids per candidate; when every candidate has one, the
        person with that id is followed.
    person : int, optional
        Track id, or else index in the first frame with people, of the person
        to follow; by default the most confidently detected largest person.
    gate : float
        A candidate further than ``gate`` times the body size from the last
        pose followed is another person; the frame is then left empty.

    Returns
    -------
    int64 (F,)
        Index of the chosen candidate in each frame, -1 where none is.
    """
    n_f = len(people)
    chosen = np.full(n_f, -1, dtype=np.int64)
    if ids is not None and any(ids) and all(i is not None for frame in ids for i in frame):
        totals: dict[int, float] = {}
        for frame_ids, c in zip(ids, confidences):
            for k, pid in enumerate(frame_ids):
                totals[pid] = totals.get(pid, 0.0) + float(c[k].sum())
        if person is not None and person not in totals:
            raise InputError(f"no person with track id {person}; ids are {sorted(totals)}")
        pid = person if person is not None else max(totals, key=totals.get)
        for f, frame_ids in enumerate(ids):
            if pid in frame_ids:
                chosen[f] = frame_ids.index(pid)
        return chosen

    start = next((f for f, p in enumerate(people) if len(p)), None)
    if start is None:
        return chosen
    cands = people[start]
    if person is not None:
        if not 0 <= person < len(cands):
            raise InputError(f"person {person} does not exist in the first frame with people "
                             f"(it has {len(cands)})")
        k = person
    else:
        score = [_scale(c) * float(cf.sum()) for c, cf in zip(cands, confidences[start])]
        k = int(np.argmax(score))
    chosen[start] = k
    last = cands[k].copy()
    for f in range(start + 1, n_f):
        if not len(people[f]):
            continue
        d = [_distance(c, last) for c in people[f]]
        k = int(np.argmin(d))
        if d[k] > gate * _scale(last):
            continue
        chosen[f] = k
        seen = ~np.isnan(people[f][k][:, 0])
        last[seen] = people[f][k][seen]
    return chosen


def gather(per_frame: list[np.ndarray], chosen: np.ndarray, fill) -> np.ndarray:
    """Stack ``per_frame[f][chosen[f]]``, with ``fill`` where ``chosen[f]`` is -1."""
    shape = next((a.shape[1:] for a in per_frame if len(a)), None)
    out = []
    for a, k in zip(per_frame, chosen):
        out.append(a[k] if k >= 0 else np.full(shape, fill, dtype=a.dtype))
    return np.stack(out)
