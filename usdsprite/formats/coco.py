"""COCO-style keypoint annotation JSON (COCO, PoseTrack, JHMDB, COCO-WholeBody layouts).

``images`` give file names (the frame number is the last number in the
name), ``annotations`` flat ``keypoints`` triples with visibility flags
(0 not labelled, 1 labelled but hidden, 2 visible) and optionally a
``track_id``, ``categories`` the keypoint names. One file can hold several
videos (``vid_id``, or the image's folder); pick one with ``video``.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

import numpy as np

from usdsprite.core.keypoints import COCO_17, wholebody_names
from usdsprite.errors import InputError
from usdsprite.formats.openpose import _finite_keypoints, frame_number, read_json


def read_coco(path, video: str | None = None):
    """Read the frames of one video from a COCO keypoint file.

    Returns ``(frames, people, ids, layout_names, hidden, image_size)`` where
    ``people[f]`` is ``(P, K, 3)`` with confidence 1 for labelled keypoints,
    ``hidden[f]`` ``(P, K)`` marks labelled-but-hidden ones (flag 1, unless
    the file never uses flag 2, as PoseTrack's does not) and
    ``ids[f]`` holds track ids (or None).
    """
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict) or not all(isinstance(doc.get(k), list) for k in ("images", "annotations")):
        if isinstance(doc, dict) and "people" in doc:
            raise InputError("this is one OpenPose file, not a COCO keypoint file: give the folder "
                             f"it is in (`usdsprite import keypoints {path.parent.name} -o ...`)", path=path)
        raise InputError("not a COCO keypoint file (needs 'images' and 'annotations' lists)", path=path)
    cats = doc.get("categories") or [{}]
    names = tuple(cats[0].get("keypoints") or COCO_17)
    # COCO-WholeBody keeps the feet and hands in fields of their own beside the body's 17
    anns_list = [a for a in doc["annotations"] if isinstance(a, dict)]
    feet = any(a.get("foot_kpts") for a in anns_list)
    hands = any(a.get("lefthand_kpts") or a.get("righthand_kpts") for a in anns_list)
    body = len(names)
    names = wholebody_names(names, feet, hands)
    images = {}
    for img in doc["images"]:
        if not isinstance(img, dict) or "id" not in img or "file_name" not in img:
            raise InputError("an image entry lacks 'id' or 'file_name'", path=path)
        fname = PurePosixPath(str(img["file_name"]))
        vid = str(img.get("vid_id") or fname.parent)
        images[img["id"]] = (vid, fname, img)
    videos = sorted({v for v, _, _ in images.values()})
    if not videos:
        raise InputError("the file lists no images", path=path)
    if video is None:
        if len(videos) > 1:
            raise InputError(f"{len(videos)} videos in one file; choose one with --video: "
                             + ", ".join(videos), path=path)
        video = videos[0]
    elif video not in videos:
        raise InputError(f"no video {video!r}; the file has " + ", ".join(videos), path=path)
    chosen = {iid: (fname, img) for iid, (v, fname, img) in images.items() if v == video}
    by_frame = {}
    for iid, (fname, img) in chosen.items():
        frame = frame_number(Path(fname.name))
        if frame in by_frame:
            raise InputError(f"frame {frame} appears twice in video {video!r}", path=path)
        by_frame[frame] = (iid, img)
    frames = sorted(by_frame)
    anns: dict = {iid: [] for iid in chosen}
    for n, ann in enumerate(doc["annotations"]):
        if isinstance(ann, dict) and ann.get("image_id") in anns:
            anns[ann["image_id"]].append((n, ann))
    people, ids, hidden, flags_seen = [], [], [], []
    for frame in frames:
        iid, _ = by_frame[frame]
        poses, pids, hid, flag_list = [], [], [], []
        for n, ann in anns[iid]:
            kp = _finite_keypoints(ann.get("keypoints"), path, f"annotation {n}'s keypoints")
            if len(kp) != body:
                raise InputError(f"annotation {n} has {len(kp)} keypoints, the category names "
                                 f"{body}", path=path)
            for field, count, wanted in (("foot_kpts", 6, feet), ("lefthand_kpts", 21, hands),
                                         ("righthand_kpts", 21, hands)):
                if not wanted:
                    continue
                more = (_finite_keypoints(ann[field], path, f"annotation {n}'s {field}")
                        if ann.get(field) else np.zeros((count, 3)))
                if len(more) != count:
                    raise InputError(f"annotation {n}'s {field} has {len(more)} keypoints, "
                                     f"COCO-WholeBody's {count}", path=path)
                kp = np.concatenate([kp, more])
            flags = kp[:, 2].copy()
            kp[:, 2] = np.where(flags > 0, 1.0, 0.0)
            poses.append(kp)
            hid.append(flags == 1)
            flag_list.append(flags)
            tid = ann.get("track_id")
            pids.append(int(tid) if isinstance(tid, (int, float)) else None)
        people.append(np.array(poses).reshape(len(poses), len(names), 3))
        hidden.append(np.array(hid, dtype=bool).reshape(len(poses), len(names)))
        ids.append(pids)
        flags_seen.append(flag_list)
    if not any((f == 2).any() for frame in flags_seen for f in frame):
        # PoseTrack marks every labelled keypoint 1: the file does not tell hidden from seen.
        hidden = [np.zeros_like(h) for h in hidden]
    first_img = by_frame[frames[0]][1]
    size = (int(first_img.get("width") or 0), int(first_img.get("height") or 0))
    return frames, people, ids, names, hidden, size
