"""Source skeletons from footage: initial joints, corrections and occlusions in, a skeleton stage out.

``track_footage`` reads the footage (:mod:`usdsprite.formats.media`), the joints
the user gave (a joints JSON, an OpenPose JSON or a skeleton stage), tracks them
(:mod:`usdsprite.track.lk`) and fills the occluded stretches.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import (FLAGGED_CONFIDENCE, HUMAN15, LEVELS, SkeletonSequence, human_topology,
                                     level_of)
from usdsprite.errors import InputError
from usdsprite.formats.media import AHEAD, CHUNK_BYTES, FootageFile, StreamedFrames, frame_bytes, open_footage
from usdsprite.track.lk import TrackSettings, fill_occlusion, track

__all__ = ["TrackSettings", "TrackResult", "track_footage", "read_joints", "parse_occlusion"]


@dataclass(frozen=True)
class TrackResult:
    sequence: SkeletonSequence
    footage: Footage
    flagged: list[tuple[int, str]]  # (frame, joint) pairs that need a look
    stats: dict = None  # with a model: model_share, side_swaps
    note: str = ""  # how a variable-rate video was placed on its grid, if it was


def read_joints(path, topology=HUMAN15) -> tuple[int | None, np.ndarray]:
    """Joints on one frame from ``path``: ``{"frame": N, "joints": {name: [x, y]}}``, an
    OpenPose JSON (frame from the file name) or a skeleton stage (its first frame with the
    whole body), as ``(J, 2)`` positions of ``topology`` (a level of the human skeleton).
    The body's 15 joints are required; a detail joint (a heel, a thumb) the file has not is
    NaN, for the landmark model to give."""
    path = Path(path)
    if path.suffix.lower() in (".usda", ".usdc", ".usd", ".usdz"):
        from usdsprite.formats.usdskel import read_skeleton_stage
        seq, _ = read_skeleton_stage(path)
        if not level_of(seq.topology):
            raise InputError("the stage's skeleton is not the human one tracking uses", path=path)
        body = seq.on(HUMAN15)
        full = np.flatnonzero(~body.missing.any(axis=1))
        if not len(full):
            raise InputError("no frame of the stage has every joint", path=path)
        pos = np.full((topology.n_joints, 2), np.nan)
        for j, name in enumerate(topology.names):
            if name in seq.topology.names:
                pos[j] = seq.positions[full[0], seq.topology.index(name)]
        return int(seq.frames[full[0]]), pos
    from usdsprite.formats.openpose import frame_number, read_json
    doc = read_json(path)
    if isinstance(doc, dict) and "people" in doc:
        from usdsprite.core.keypoints import keypoints_to_joints, layout_spec
        from usdsprite.formats.openpose import LAYOUTS, _finite_keypoints
        people = [_finite_keypoints(p.get("pose_keypoints_2d"), path, "pose_keypoints_2d")
                  for p in doc["people"] if isinstance(p, dict)]
        people = [p for p in people if len(p) in LAYOUTS]
        if not people:
            raise InputError("no person in the OpenPose file", path=path)
        best = max(people, key=lambda p: p[:, 2].sum())
        pos, conf = keypoints_to_joints(best, layout_spec(LAYOUTS[len(best)], topology))
        lost = [topology.names[j] for j in np.flatnonzero(conf[:HUMAN15.n_joints] == 0)]
        if lost:
            raise InputError(f"joints not detected: {', '.join(lost)}; give them by hand", path=path)
        return frame_number(path), pos
    return joints_from_doc(doc, topology, path)


def joints_from_doc(doc, topology=HUMAN15, path=None) -> tuple[int | None, np.ndarray]:
    """The frame and ``(J, 2)`` positions of a joints document ``{"frame": N, "joints":
    {name: [x, y]}}``: every body joint of ``topology``, two finite numbers each (a detail
    joint may be left out: NaN; one of a level above ``topology`` is not read)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("joints"), dict):
        raise InputError('expected {"frame": N, "joints": {"head": [x, y], ...}}', path=path)
    joints = doc["joints"]
    known = human_topology(list(LEVELS)[-1]).names  # a level's detail left out: not tracked
    unknown = sorted(set(joints) - set(known))
    if unknown:
        raise InputError(f"unknown joint {str(unknown[0])[:40]!r}; joints are "
                         f"{', '.join(known)}", path=path)
    missing = [n for n in HUMAN15.names if n not in joints]
    if missing:
        raise InputError(f"joints missing: {', '.join(missing)}", path=path)
    try:
        pos = np.array([[float(v) for v in joints.get(n, (np.nan, np.nan))] for n in topology.names])
    except (TypeError, ValueError, OverflowError):
        raise InputError("every joint must be [x, y] in pixels", path=path) from None
    given = [n in joints for n in topology.names]
    if pos.shape != (topology.n_joints, 2) or not np.isfinite(pos[given]).all():
        raise InputError("every joint must be two finite numbers [x, y]", path=path)
    frame = doc.get("frame")
    if frame is not None and (not isinstance(frame, int) or isinstance(frame, bool)):
        raise InputError(f"'frame' must be a whole number, got {str(frame)[:40]!r}", path=path)
    return frame, pos


def parse_occlusion(text: str, topology=HUMAN15) -> tuple[list[int], int, int]:
    """``"l_wrist:120-135"`` (one joint) or ``"120-135"`` (the whole body) -> joints, first, last."""
    m = re.fullmatch(r"(?:([A-Za-z_][\w]*):)?(-?\d+)(?:-(-?\d+))?", text.strip())
    if not m:
        raise InputError(f"occlusion {text!r}: expected JOINT:FIRST-LAST or FIRST-LAST")
    name, a, b = m.group(1), int(m.group(2)), int(m.group(3) or m.group(2))
    if b < a:
        raise InputError(f"occlusion {text!r}: the range ends before it starts")
    joints = list(range(topology.n_joints)) if name in (None, "all") else [topology.index(name)]
    return joints, a, b


def _check_inside(pos, size, where, topology=HUMAN15):
    w, h = size
    out = (pos[:, 0] < 0) | (pos[:, 0] >= w) | (pos[:, 1] < 0) | (pos[:, 1] >= h)
    if out.any():
        j = int(np.flatnonzero(out)[0])
        raise InputError(f"joint {topology.names[j]!r} at ({pos[j, 0]:g}, {pos[j, 1]:g}) lies outside "
                         f"the {w}x{h} image", where=where)


def write_mattes(footage_path, seq: SkeletonSequence, folder, first_frame: int = 0,
                 fps: float | None = None) -> str:
    """Write ``folder/matte.####.png``, one alpha matte per frame; return that pattern.

    Each file is written under a temporary name and renamed, so a matte on disk is whole.
    """
    import os

    import cv2

    from usdsprite.errors import OutputError
    from usdsprite.io.atomic import temporary_beside
    from usdsprite.formats.media import color_frames
    from usdsprite.track.matte import matte

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the matte folder: {exc.strerror}", path=folder) from None
    from concurrent.futures import ThreadPoolExecutor

    foot = open_footage(footage_path, first_frame, fps)
    height = np.nanmax(seq.positions[..., 1]) - np.nanmin(seq.positions[..., 1])
    width = max(6.0, 0.08 * float(height))

    def one(i, frame, img):
        alpha = matte(img, seq.positions[i], seq.topology, width)
        target = folder / f"matte.{frame:04d}.png"
        tmp = str(temporary_beside(target))
        try:
            if not cv2.imwrite(tmp, alpha):
                raise OutputError("cannot write the matte", path=target)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    # GrabCut lets go of the interpreter: one frame per core, a few decoded ahead
    with ThreadPoolExecutor(max(1, os.cpu_count() or 1)) as pool:
        pending = []
        for i, (frame, img) in enumerate(color_frames(foot)):
            pending.append(pool.submit(one, i, frame, img))
            if len(pending) >= 8:
                pending.pop(0).result()
        for f in pending:
            f.result()
    return str(folder / "matte.####.png")


def footage_colour_space(foot: FootageFile, given: str | None = None) -> str:
    """The colour space to record for ``foot``: ``given`` (checked), or what its first file
    declares (OpenImageIO reads it), or for a video sRGB-encoded Rec.709."""
    from usdsprite.formats import colour
    if given:
        return colour.interop_id(given)
    if foot.kind != "sequence":
        return colour.interop_id(colour.VIDEO)
    import OpenImageIO as oiio
    path = foot.files[foot.frames[0]]
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise InputError(f"cannot open frame {foot.frames[0]}: {oiio.geterror()}", path=path)
    try:
        return colour.interop_id(colour.of_image(inp.spec(), path))
    finally:
        inp.close()


def _check_box(box, size):
    x, y, w, h = box
    if not (w > 0 and h > 0):
        raise InputError(f"--init-box {x:g},{y:g},{w:g},{h:g}: width and height must be positive")
    if x >= size[0] or y >= size[1] or x + w <= 0 or y + h <= 0:
        raise InputError(f"--init-box {x:g},{y:g},{w:g},{h:g} lies outside the "
                         f"{size[0]}x{size[1]} image")


def memory_needed(foot: FootageFile, model: bool, n_joints: int = 15) -> int:
    """Bytes tracking ``foot`` holds, whatever its length: the frames decoded ahead of the
    tracker and one chunk for a pass going back (:class:`StreamedFrames`, colour too with
    a model), the per-frame tracks, and with a model the model's own (about 0.3 GiB)."""
    one = frame_bytes(foot, model)
    frames = min(len(foot.frames), AHEAD + 2 + max(8, CHUNK_BYTES // one)) * one
    per_frame = len(foot.frames) * n_joints * 8 * 12  # positions, variances, flags of every pass
    return frames + per_frame + ((300 << 20) if model else 0)


def track_footage(footage_path, init, keys=(), occluded=(), settings: TrackSettings = TrackSettings(),
                  first_frame: int = 0, fps: float | None = None, init_frame: int | None = None,
                  progress=None, init_box=None, color_space: str | None = None,
                  max_memory: str | None = None, span: tuple[int, int] | None = None,
                  threads: int = 2) -> TrackResult:
    """Track the joints of ``settings.detail`` (the body's 15, or with the feet or the hands
    too) through footage.

    ``init`` and each of ``keys`` are (frame or None, path); a None frame takes the one
    the file names. With ``init`` None the person detector finds the person on the
    first frame (``init_box`` (x, y, w, h) chooses among several) and the landmark model
    gives the joints. ``occluded`` holds ``JOINT:FIRST-LAST`` strings. ``color_space``
    (an OCIO name) is recorded with the footage; by default what its first file declares
    (a video: sRGB-encoded Rec.709). Footage whose frames would not fit in ``max_memory``
    (``8G``; by default what the system has available) is refused before any is decoded.
    ``span`` (first, last frame numbers) tracks those frames alone, as a farm chunk does
    (:mod:`usdsprite.track.chunks`): the clicks start it only if they fall in it (else the
    person detector does), and the keys and occlusions in it are honoured. ``threads``: the
    landmark model's (a farm worker's own, there).
    """
    from usdsprite.core import budget

    foot: FootageFile = open_footage(footage_path, first_frame, fps)
    topology = human_topology(settings.detail)
    if span is not None:
        foot = foot.span(*span)
        named = lambda frame, path: frame if frame is not None else read_joints(path)[0]  # noqa: E731
        if init is not None and named(init_frame, init) not in foot.frames:
            init, init_frame = None, None
        keys = [(f, p) for f, p in keys if named(f, p) in foot.frames]
        occluded = [o for o in occluded if _overlaps(parse_occlusion(o, topology), span)]
    colour_space = footage_colour_space(foot, color_space)  # a wrong name said before tracking
    use_model = settings.model != "none" or init is None  # the detector starts with the model
    w, h = foot.size
    budget.require(memory_needed(foot, use_model, topology.n_joints),
                   f"tracking {len(foot.frames)} frames of {w}x{h}",
                   "give it more memory (--max-memory) or a smaller image",
                   max_memory, path=footage_path)
    index = {f: i for i, f in enumerate(foot.frames)}
    model = None
    if use_model:
        from usdsprite.track.landmarks import LandmarkModel
        name = settings.model if settings.model != "none" else "blazepose-full"
        model = LandmarkModel(name.split("-", 1)[1], threads=threads, mirror=settings.mirror,
                              level=settings.detail)
    if init_box is not None:
        _check_box(init_box, foot.size)
    inits = [(init_frame, init)] if init is not None else []
    key_pos = _user_keys(foot, index, [*inits, *keys], topology)
    occl = _occlusions(foot, occluded, topology, cut=span is not None)
    if model is None:
        _check_whole(key_pos, foot, topology)
        frames = StreamedFrames(foot)
        tracks, stats = track(frames, key_pos, settings, progress), {}
    else:
        frames, tracks, stats = _track_with_model(foot, model, key_pos, init is not None, init_box,
                                                  settings, progress)
    frames.join()
    seq, flagged = _sequence(tracks, foot, index, key_pos, occl, settings, footage_path, topology)
    record = Footage(str(footage_path), foot.frame_range, foot.size, foot.fps,
                     color_space=colour_space,
                     decoded=tuple(foot.decoded or ()))
    flags = [(int(foot.frames[i]), topology.names[j]) for i, j in np.argwhere(flagged)]
    return TrackResult(seq, record, flags, stats, foot.note)


def _user_keys(foot: FootageFile, index: dict, given, topology=HUMAN15) -> dict[int, np.ndarray]:
    """The joints the user gave, ``{frame index: (J, 2) pixels}`` (NaN for a detail joint
    not given), from ``given``'s (frame or None, path) pairs, each checked against the
    footage."""
    key_pos: dict[int, np.ndarray] = {}
    for frame, path in given:
        named, pos = read_joints(path, topology)
        frame = frame if frame is not None else named
        if frame is None:
            raise InputError("the file does not say which frame it is; give it (--init-frame, "
                             "or FRAME=FILE for keys)", path=path)
        if frame not in index:
            raise InputError(f"frame {frame} is outside the footage ({foot.frames[0]}-{foot.frames[-1]})",
                             path=path)
        _check_inside(pos, foot.size, f"@{path}@ frame {frame}", topology)
        key_pos[index[frame]] = pos
    return key_pos


def _overlaps(occlusion, span) -> bool:
    _, a, b = occlusion
    return a <= span[1] and b >= span[0]


def _check_whole(key_pos: dict, foot: FootageFile, topology) -> None:
    """Without the landmark model every joint tracked must be given at every key."""
    for k, pos in sorted(key_pos.items()):
        lost = [topology.names[j] for j in np.flatnonzero(~np.isfinite(pos).all(axis=1))]
        if lost:
            raise InputError(f"frame {foot.frames[k]}: {', '.join(lost)} not given; without the "
                             "landmark model (--model none) every joint tracked must be clicked "
                             "on every key")


def _occlusions(foot: FootageFile, occluded, topology=HUMAN15, cut: bool = False) -> list:
    """``JOINT:FIRST-LAST`` strings as (joint indices, first, last), inside the footage (with
    ``cut``, a chunk's: cut to it)."""
    occl = [parse_occlusion(o, topology) for o in occluded]
    if cut:
        occl = [(j, max(a, foot.frames[0]), min(b, foot.frames[-1])) for j, a, b in occl]
    for _, a, b in occl:
        if a < foot.frames[0] or b > foot.frames[-1]:
            raise InputError(f"occluded range {a}-{b} lies outside the footage "
                             f"({foot.frames[0]}-{foot.frames[-1]})")
    return occl


def _track_with_model(foot: FootageFile, model, key_pos: dict, clicked: bool, init_box,
                      settings: TrackSettings, progress):
    """The landmark model fused with the flow (or, with ``--model none`` and no clicks, the
    detector's start tracked by the flow): the decoded frames, the tracks and their stats.
    Without clicks the person detector finds the person on the first frame."""
    from usdsprite.track.fuse import track_fused
    if clicked:
        start, found = min(key_pos), None
    else:
        start, found = _first_people(foot, init_box)
    frames = StreamedFrames(foot, colour=True, on_demand=settings.model != "none")
    first = frames.colour(start)
    people = None
    start_var, start_crop = 0.0, None
    if not clicked:
        from usdsprite.track.landmarks import choose_detection
        person = choose_detection(found, init_box)
        if init_box is None and len(found) > 1:  # said, with how to choose another
            people = {"frame": int(foot.frames[start]), "boxes": [d.box for d in found]}
        found = model(first, person.crop)
        found = model(first, found.crop)  # a second look, on the crop the landmarks give
        key_pos[start] = found.joints
        start_var, start_crop = settings.model_noise ** 2, found.crop
    done = [0]

    def tick(_):
        done[0] += 1
        if progress is not None:
            progress(done[0])
    fused = None if settings.model == "none" else model
    tracks, stats = track_fused(frames, frames.colour, key_pos, start, fused, settings,
                                start_var, start_crop, tick, first if clicked else None)
    if not clicked:
        del key_pos[start]  # the detection is a measurement, not a user's key
        if start:
            stats["start_frame"] = int(foot.frames[start])
        if people:
            stats["people"] = people
    return frames, tracks, stats


def _first_people(foot: FootageFile, init_box) -> tuple[int, list]:
    """The index of the frame the person detector starts from, and whom it found there: the
    first frame, or with no ``init_box`` (which names someone on the first frame) the first
    frame on which it finds anybody (footage may open on black, or before the person
    enters)."""
    from usdsprite.formats.media import color_frames
    from usdsprite.track.landmarks import detect_people
    for i, (_, img) in enumerate(color_frames(foot)):
        found = detect_people(img, region=init_box)
        if found and init_box is None:  # everyone on it, to say so when there are several
            return i, detect_people(img, everyone=True)
        if found or init_box is not None:
            return i, found
    raise InputError("the person detector finds nobody in the footage; give the joints of one "
                     "frame with --init (usdsprite annotate makes them)", path=foot.path)


def _sequence(tracks, foot: FootageFile, index: dict, key_pos: dict, occl: list,
              settings: TrackSettings, footage_path, topology=HUMAN15) -> tuple[SkeletonSequence, np.ndarray]:
    """The tracks as a skeleton sequence (occlusions filled, keys exact, confidence from the
    forward-backward error) and the joint-frames left flagged, ``bool (F, J)``."""
    n, n_j = tracks.positions.shape[:2]
    pos = tracks.positions  # filled in place: an occlusion's curve is fitted outside every one
    # an unflagged joint stays above the flagged value, which readers take for the flag (with
    # a model, a landmark confirms a joint whatever the flow's forward-backward error)
    conf = tracks.fb_error  # turned into the confidence in place (the footage's length of it)
    conf /= 4 * settings.fb_threshold
    np.subtract(1.0, conf, out=conf)
    conf = np.clip(conf, 2 * FLAGGED_CONFIDENCE, 1.0, out=conf).astype(np.float32)
    conf[tracks.flagged] = FLAGGED_CONFIDENCE
    vis = np.ones((n, n_j), dtype=bool)
    blocked = np.zeros((n, n_j), dtype=bool)
    for joints, a, b in occl:
        blocked[index[a]:index[b] + 1, joints] = True
    for joints, a, b in occl:
        for j in joints:
            pos[index[a]:index[b] + 1, j] = fill_occlusion(pos, j, index[a], index[b],
                                                           settings.support, blocked)
    conf[blocked] = settings.occluded_confidence
    vis[blocked] = False
    for k, p in key_pos.items():
        given = np.isfinite(p).all(axis=1)  # a detail joint not clicked is the tracker's
        pos[k][given], conf[k][given], vis[k][given] = p[given], 1.0, True
    w, h = foot.size
    np.clip(pos[..., 0], -w, 2 * w, out=pos[..., 0])
    np.clip(pos[..., 1], -h, 2 * h, out=pos[..., 1])
    seq = SkeletonSequence(topology, foot.frames, pos, conf, vis, foot.fps,
                           foot.size, f"track:{Path(str(footage_path)).name}")
    return seq, tracks.flagged & ~blocked


def summarise_flags(flags: list[tuple[int, str]]) -> list[str]:
    """``["l_wrist: frames 120-135, 140", ...]``, one line per joint."""
    from usdsprite.formats.media import _ranges
    by_joint: dict[str, list[int]] = {}
    for frame, joint in flags:
        by_joint.setdefault(joint, []).append(frame)
    return [f"{j}: frames {_ranges(sorted(set(fs)))}" for j, fs in by_joint.items()]

