"""2D detector keypoints: layouts, mapping onto the 15 joints (and the feet and hands a layout
has), following one person.

Detector formats name their keypoints differently (OpenPose BODY_25 and
COCO-18, COCO-17, PoseTrack, JHMDB); each of the 15 human joints is found by
name, with fall-backs such as the neck as the mid-point of the shoulders
when a layout has no neck. A keypoint with confidence 0 is missing: it has
no position, never (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdsprite.core.skeleton import HUMAN_JOINTS
from usdsprite.errors import InputError

BODY_25 = ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
           "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye",
           "REar", "LEar", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
#: The feet's detail joints in BODY_25: the big toe is the toe (OpenPose's foot keypoints).
BODY_25_FEET = {"r_heel": "RHeel", "r_toe": "RBigToe", "l_heel": "LHeel", "l_toe": "LBigToe"}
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


#: Keypoint names (normalised) that give each detail joint: OpenPose's and COCO-WholeBody's
#: big toe and heel, and the tips of the thumb and index of a 21-point hand (``lhand4``,
#: ``lhand8``: :func:`wholebody_names`).
_DETAIL_RULES = {"r_heel": "rheel", "r_toe": "rbigtoe", "l_heel": "lheel", "l_toe": "lbigtoe",
                 "r_thumb": "rhand4", "r_index": "rhand8", "l_thumb": "lhand4", "l_index": "lhand8"}


def wholebody_names(body, feet: bool, hands: bool) -> tuple[str, ...]:
    """COCO-WholeBody's keypoint names after ``body``: its six foot points, then 21 a hand."""
    names = list(body)
    if feet:
        names += ["left_big_toe", "left_small_toe", "left_heel", "right_big_toe",
                  "right_small_toe", "right_heel"]
    if hands:
        names += [f"{side}_hand_{k}" for side in ("left", "right") for k in range(21)]
    return tuple(names)


def layout_level(names) -> str:
    """The most detailed level of detail a keypoint layout gives (feet: a big toe or a
    heel; hands: a thumb's or index's tip)."""
    have = {_normalise(n) for n in names}
    level = "body"
    if any(_DETAIL_RULES[j] in have for j in ("r_heel", "r_toe", "l_heel", "l_toe")):
        level = "body+feet"
    if any(_DETAIL_RULES[j] in have for j in ("r_thumb", "r_index", "l_thumb", "l_index")):
        level = "body+feet+hands"
    return level


def layout_spec(names, topology=None) -> list[tuple[int, ...]]:
    """For each joint of ``topology`` (the 15 by default), the keypoint indices (averaged)
    that give it; a detail joint the layout has not gets none (missing, never guessed).

    Raises :class:`InputError` naming the body joints the layout cannot provide.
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
    for joint in (topology.names[len(HUMAN_JOINTS):] if topology is not None else ()):
        key = _DETAIL_RULES.get(joint)
        spec.append((index[key],) if key in index else ())
    return spec


def keypoints_to_joints(kp: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray]:
    """Map keypoints ``(..., K, 3)`` (x, y, confidence) to the joints of ``spec``
    (:func:`layout_spec`).

    Returns positions ``float64 (..., J, 2)`` (NaN where missing) and
    confidence ``float32 (..., J)``. A joint made of several keypoints is
    missing unless all of them are present; its confidence is their minimum.
    """
    kp = np.asarray(kp, dtype=np.float64)
    conf = np.clip(kp[..., 2], 0.0, 1.0)
    xy = np.where((conf > 0)[..., None], kp[..., :2], np.nan)
    none = np.full(xy.shape[:-2] + (2,), np.nan)  # a joint the layout has not: missing
    pos = np.stack([xy[..., list(idx), :].mean(axis=-2) if idx else none for idx in spec], axis=-2)
    c = np.stack([conf[..., list(idx)].min(axis=-1) if idx else np.zeros(xy.shape[:-2]) for idx in spec],
                 axis=-1)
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


def _shape_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Median joint distance of two poses with position and size taken out, in body sizes."""
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    if both.sum() < 3:
        return 1.0
    pa, pb = a[both] - a[both].mean(axis=0), b[both] - b[both].mean(axis=0)
    na, nb = np.linalg.norm(pa), np.linalg.norm(pb)
    if na < 1e-9 or nb < 1e-9:
        return 1.0
    return float(np.median(np.linalg.norm(pa / na - pb / nb, axis=1)) * np.sqrt(both.sum()))


@dataclass
class _Tracklet:
    """Candidates of consecutive (or nearly consecutive) frames that are one person."""

    frames: list
    picks: list
    last: np.ndarray
    pid: object = None

    def extend(self, f: int, k: int, pose: np.ndarray) -> None:
        self.frames.append(f)
        self.picks.append(k)
        seen = ~np.isnan(pose[:, 0])
        self.last[seen] = pose[seen]


def _size_ratio(a: np.ndarray, b: np.ndarray) -> float:
    """Size of pose ``a`` over that of ``b``, both measured on the joints they share."""
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    if both.sum() < 2:
        return 1.0
    return _scale(a[both]) / _scale(b[both])


def _tracklets(people, ids, gate: float, max_gap: int, link_size: float = 1.2,
               link_shape: float = 0.4) -> list[_Tracklet]:
    """Link each frame's candidates to the people of the frames before.

    With track ids a tracklet is one id. Otherwise a candidate continues the tracklet whose
    last pose is nearest, within ``gate`` body sizes (growing by a quarter for every frame
    missed, up to ``max_gap`` frames), no more than ``link_size`` times larger or smaller and
    alike in shape (:func:`_shape_distance` at most ``link_shape``: another person who
    appears where the followed one stood at a cut is not doing the same thing), each
    tracklet taking one candidate a frame.
    """
    out: list[_Tracklet] = []
    by_id: dict = {}
    active: list[_Tracklet] = []
    for f, cands in enumerate(people):
        if not len(cands):
            continue
        frame_ids = ids[f] if ids is not None and f < len(ids) else []
        if frame_ids and len(frame_ids) == len(cands) and all(i is not None for i in frame_ids):
            for k, pid in enumerate(frame_ids):
                tr = by_id.get(pid)
                if tr is None:
                    tr = by_id[pid] = _Tracklet([], [], np.full(cands[k].shape, np.nan), pid)
                    out.append(tr)
                tr.extend(f, k, cands[k])
            continue
        active = [t for t in active if f - t.frames[-1] <= max_gap + 1]
        options = []
        for ti, tr in enumerate(active):
            gap = f - tr.frames[-1]
            limit = gate * (1 + 0.25 * (gap - 1)) * _scale(tr.last)
            for k, c in enumerate(cands):
                d = _distance(c, tr.last)
                if d > limit or abs(np.log(_size_ratio(c, tr.last))) > np.log(link_size):
                    continue
                shape = _shape_distance(c, tr.last)
                if shape <= link_shape:
                    options.append((d / _scale(tr.last) + shape, ti, k))
        used_t, used_k = set(), set()
        for _, ti, k in sorted(options):
            if ti in used_t or k in used_k:
                continue
            used_t.add(ti)
            used_k.add(k)
            active[ti].extend(f, k, cands[k])
        for k in range(len(cands)):
            if k not in used_k:
                tr = _Tracklet([], [], np.full(cands[k].shape, np.nan))
                tr.extend(f, k, cands[k])
                out.append(tr)
                active.append(tr)
    return out


def follow_person(people: list[np.ndarray], confidences: list[np.ndarray],
                  ids: list[list[int | None]] | None = None, person: int | None = None,
                  gate: float = 0.25, max_gap: int = 12, min_joints: int = 5,
                  min_confidence: float = 0.15, size_range: tuple[float, float] = (0.5, 2.0)
                  ) -> np.ndarray:
    """Pick one person per frame, following the same individual throughout, across cuts.

    Candidates are first linked into tracklets: frame to frame within ``gate`` body sizes
    (or by the detector's track ids). The followed person starts as the chosen or the
    largest, most confident person of the first frame with people and stays on that
    tracklet, so another person standing nearby is never picked up while the followed one
    is still seen (its frames missed in between stay empty). When the tracklet ends - a
    cut, the person leaving the frame, a detector's jump - the person is re-acquired at
    the first later frame with a *plausible* candidate: at least ``min_joints`` joints,
    mean confidence of ``min_confidence`` or more and a body size within ``size_range`` of
    the person's. Of several, the one most alike in size and shape is taken, the more
    prominent (size times confidence) where those leave two close; a lone one is taken
    wherever it stands.

    Parameters
    ----------
    people : list of float64 (P_f, J, 2)
        Candidate poses per frame (NaN where a joint is missing).
    confidences : list of float32 (P_f, J)
        Their confidences.
    ids : list of list, optional
        Detector track ids per candidate (None where there is none).
    person : int, optional
        Track id, or else index in the first frame with people, of the person to follow;
        with a track id, only that id is followed.

    Returns
    -------
    int64 (F,)
        Index of the chosen candidate in each frame, -1 where none is.
    """
    n_f = len(people)
    chosen = np.full(n_f, -1, dtype=np.int64)
    with_ids = ids is not None and any(ids) and all(i is not None for frame in ids for i in frame)
    tracks = _tracklets(people, ids if with_ids else None, gate, max_gap)
    if not tracks:
        return chosen
    if with_ids and person is not None:
        known = {t.pid for t in tracks}
        if person not in known:
            raise InputError(f"no person with track id {person}; ids are {sorted(known)}")
        tr = next(t for t in tracks if t.pid == person)
        chosen[tr.frames] = tr.picks
        return chosen
    start, k = _first_pick(people, confidences, tracks, person, with_ids)
    where = {(f, kk): t for t in tracks for f, kk in zip(t.frames, t.picks)}
    current, f = where[(start, k)], start
    while True:
        for ff, kk in zip(current.frames, current.picks):
            if ff >= f:
                chosen[ff] = kk
        nxt = _reacquired(current, people, confidences, where, person, min_joints,
                          min_confidence, size_range)
        if nxt is None:
            return chosen
        f = nxt[0]
        current = where[nxt]


def _first_pick(people, confidences, tracks: list, person: int | None, with_ids: bool) -> tuple[int, int]:
    """(frame, candidate) where the followed person starts: ``person`` in the first frame
    with people, else the id seen most confidently over the clip, else that frame's most
    prominent candidate (size times confidence)."""
    start = next(f for f, p in enumerate(people) if len(p))
    cands = people[start]
    if person is not None:
        if not 0 <= person < len(cands):
            raise InputError(f"person {person} does not exist in the first frame with people "
                             f"(it has {len(cands)})")
        return start, person
    if with_ids:
        totals: dict = {}
        for t in tracks:
            totals[t.pid] = sum(float(confidences[f][k].sum()) for f, k in zip(t.frames, t.picks))
        best = max(totals, key=totals.get)
        tr = next(t for t in tracks if t.pid == best)
        return tr.frames[0], tr.picks[0]
    score = [_scale(c) * float(cf.sum()) for c, cf in zip(cands, confidences[start])]
    return start, int(np.argmax(score))


def _reacquired(current: _Tracklet, people, confidences, where: dict, person: int | None,
                min_joints: int, min_confidence: float, size_range) -> tuple[int, int] | None:
    """After ``current`` ends: (frame, candidate) of the first later frame with a plausible
    candidate, the one most alike the person in size and shape (and, following the main
    subject, the more prominent of two alike); None when no later frame has one."""
    size, _ = _track_size(current, people, confidences, last=True)
    shape = current.last
    for f in range(current.frames[-1] + 1, len(people)):
        options = []
        for kk, c in enumerate(people[f]):
            cf = confidences[f][kk]
            seen = ~np.isnan(c[:, 0])
            if seen.sum() < min_joints or float(cf[seen].mean()) < min_confidence:
                continue
            # each candidate by its first frames from here (one frame's pose, with a
            # leg out or a joint missing, is not the person's size)
            own, prominence = _track_size(where[(f, kk)], people, confidences, since=f)
            ratio = own / size
            if not size_range[0] <= ratio <= size_range[1]:
                continue
            # after a cut the pose is another moment's: size says more than shape
            options.append((2 * abs(np.log(ratio)) + 0.5 * _shape_distance(c, shape), prominence, kk))
        if options:
            # and when following the main subject, the more prominent (larger, more
            # confidently seen) of two alike: the one the shot is about, as in the first
            # frame (a bystander a quarter smaller is as near in size as the person
            # framed a third larger)
            top = max(prom for _, prom, _ in options)
            weight = PROMINENCE if person is None else 0.0
            return f, min((d + weight * np.log(top / max(prom, 1e-9)), kk) for d, prom, kk in options)[1]
    return None


#: How much a candidate's prominence counts at re-acquisition (times the log of its ratio to
#: the most prominent), against twice the log of its size ratio to the person (see
#: :func:`follow_person`): as much as size; with 1, a cut to a closer framing beside a
#: bystander of the person's old size went to the bystander.
PROMINENCE = 2.0


def _track_size(tr: _Tracklet, people, confidences, since: int = 0, last: bool = False,
                n: int = 12) -> tuple[float, float]:
    """The median body size and prominence (size times the confidences summed) of a
    tracklet's first ``n`` frames from ``since`` on (its last ``n`` with ``last``)."""
    at = [(f, k) for f, k in zip(tr.frames, tr.picks) if f >= since]
    at = at[-n:] if last else at[:n]
    sizes, prom = [], []
    for f, k in at:
        c = people[f][k]
        seen = ~np.isnan(c[:, 0])
        sizes.append(_scale(c))
        prom.append(sizes[-1] * float(confidences[f][k][seen].sum()))
    return float(np.median(sizes)), float(np.median(prom))


def gather(per_frame: list[np.ndarray], chosen: np.ndarray, fill) -> np.ndarray:
    """Stack ``per_frame[f][chosen[f]]``, with ``fill`` where ``chosen[f]`` is -1."""
    shape = next((a.shape[1:] for a in per_frame if len(a)), None)
    out = []
    for a, k in zip(per_frame, chosen):
        out.append(a[k] if k >= 0 else np.full(shape, fill, dtype=a.dtype))
    return np.stack(out)


#: Limbs a detector confuses left for right, as (right joints, left joints) of HUMAN_JOINTS.
SIDE_GROUPS = {
    "legs": (("r_hip", "r_knee", "r_ankle"), ("l_hip", "l_knee", "l_ankle")),
    "arms": (("r_shoulder", "r_elbow", "r_wrist"), ("l_shoulder", "l_elbow", "l_wrist")),
}
#: A frame's sides are exchanged back when, exchanged, its joints lie at most this share of
#: their distance as detected from the mean of the frames either side.
SWAP_RATIO = 0.5


#: The detail joints that go with each group when a skeleton has them.
SIDE_DETAIL = {"legs": (("r_heel", "r_toe"), ("l_heel", "l_toe")),
               "arms": (("r_index", "r_thumb"), ("l_index", "l_thumb"))}


def repair_side_swaps(frames: np.ndarray, positions: np.ndarray, *arrays: np.ndarray,
                      names=HUMAN_JOINTS
                      ) -> tuple[np.ndarray, tuple[np.ndarray, ...], dict[str, np.ndarray]]:
    """Single frames in which a detector gave the left legs (or arms) for the right ones and
    the right for the left, as OpenPose does, put back.

    A frame ``t`` is compared with the mean of the frames just before and after on the
    pairs of its group (hips, knees, ankles; or shoulders, elbows, wrists) whose two joints
    are seen in all three frames, at least two pairs: when its left and right joints,
    exchanged, lie within :data:`SWAP_RATIO` of the distance they lie as detected, the whole
    group is exchanged (with the same joints of each of ``arrays``: confidences,
    visibility). Frames are taken in order, each against the one before as already
    repaired. A real movement is not taken for a swap: legs passing each other are near the
    mean either way round, and a limb moving fast is far from it either way round. Two
    swapped frames in a row are left as they are.

    ``names``: the joints of ``positions`` (the human skeleton at any level of detail: a
    group's feet or hands go with it).

    Returns the positions, the ``arrays`` and, per group, the indices of the frames repaired.
    """
    idx = {name: i for i, name in enumerate(names)}
    pos = positions.copy()
    out = [a.copy() for a in arrays]
    repaired = {}
    step = np.diff(np.asarray(frames)) == 1
    for group, (right, left) in SIDE_GROUPS.items():
        # the body's joints decide; the feet (or hands) go with their legs (or arms)
        r = np.array([idx[j] for j in right])
        l_ = np.array([idx[j] for j in left])
        both = np.r_[r, l_]
        dr, dl = SIDE_DETAIL[group]
        extra_r = [idx[j] for j in dr if j in idx]
        extra_l = [idx[j] for j in dl if j in idx]
        moved = np.r_[r, extra_r, l_, extra_l].astype(np.int64)
        moved_to = np.r_[l_, extra_l, r, extra_r].astype(np.int64)
        exchanged = np.r_[l_, r]
        done = []
        for t in range(1, len(pos) - 1):
            if not (step[t - 1] and step[t]):
                continue
            p = pos[t - 1:t + 2, both]
            seen = ~np.isnan(p[..., 0]).any(axis=0)  # each joint, in all three frames
            pairs = seen[:len(r)] & seen[len(r):]
            if pairs.sum() < 2:
                continue
            use = np.r_[pairs, pairs]
            mid = (p[0, use] + p[2, use]) / 2
            keep = np.linalg.norm(p[1, use] - mid, axis=1).sum()
            swap = np.linalg.norm(pos[t, exchanged[use]] - mid, axis=1).sum()
            if swap < SWAP_RATIO * keep:
                pos[t, moved] = pos[t, moved_to]
                for a in out:
                    a[t, moved] = a[t, moved_to]
                done.append(t)
        repaired[group] = np.array(done, dtype=np.int64)
    return pos, tuple(out), repaired
