"""Importers: motion capture, detector keypoints and DCC skeletons to 2D skeleton sequences.

Every importer returns a :class:`~usdsprite.core.skeleton.SkeletonSequence` on
the human skeleton at the most detailed level its input gives (the 15 joints, and the feet
and hands where the format has them: :data:`~usdsprite.core.skeleton.LEVELS`), which the CLI
writes as the same kind of skeleton stage (:func:`usdsprite.formats.usdskel.write_skeleton_stage`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from usdsprite.core.keypoints import (follow_person, gather, keypoints_to_joints, layout_level,
                                      layout_spec, repair_side_swaps)
from usdsprite.core.motion3d import Motion3D
from usdsprite.core.projection import OrbitCamera, project_orbit, project_pinhole
from usdsprite.core.rigs import JointMap, detect_joint_map, level_for, mapped_positions
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence, human_topology, level_of
from usdsprite.errors import InputError


def _sequence_from_motion(motion: Motion3D, jmap: JointMap | None, frames, project, image_size,
                          origin: str, source) -> SkeletonSequence:
    jmap = jmap or detect_joint_map(motion.names, source=str(source))
    try:  # every level of detail the map gives of the rig (toes, fingers, thumbs)
        topology = human_topology(level_for(jmap, motion.names))
        pts = mapped_positions(motion, jmap, topology)
    except InputError as exc:
        exc.path = exc.path or str(source)
        raise
    px = project(pts)
    missing = np.isnan(px).any(axis=2)
    try:
        return SkeletonSequence(topology, frames, px, np.where(missing, 0.0, 1.0),
                                ~missing, motion.fps, image_size, origin)
    except InputError as exc:
        exc.path = exc.path or str(source)
        raise


def import_bvh(path, camera: OrbitCamera = OrbitCamera(), *, fps: float | None = None,
               joint_map: JointMap | None = None, first_frame: int = 0,
               frame_range: tuple[int, int] | None = None,
               max_memory: str | None = None, notes: dict | None = None) -> SkeletonSequence:
    """A BVH file seen through an orbit camera, as 2D skeletons.

    ``frame_range`` picks BVH frames (0-based, inclusive) before resampling to ``fps``; a
    range that runs past the file is cut to the part inside it (``notes["range_cut"]``, the
    range used, says so); output frames are numbered from ``first_frame``.
    """
    from usdsprite.formats.bvh import read_bvh

    motion = read_bvh(path, max_memory)
    if frame_range is not None:
        a, b = frame_range
        last = motion.n_frames - 1
        if a > b or b < 0 or a > last:
            raise InputError(f"frame range {a}-{b} lies outside the file's 0-{last}", path=path)
        if a < 0 or b > last:
            a, b = max(a, 0), min(b, last)
            if notes is not None:
                notes["range_cut"] = (a, b)
        motion = Motion3D(motion.names, motion.parents, motion.positions[a:b + 1], motion.fps,
                          motion.up_axis)
    if fps is not None:
        motion = motion.resampled(fps)
    frames = np.arange(motion.n_frames) + int(first_frame)
    return _sequence_from_motion(
        motion, joint_map, frames, lambda p: project_orbit(p, camera, motion.up_axis),
        camera.image_size, f"bvh:{Path(path).name}", path)


def import_usdskel(path, *, camera: OrbitCamera | str = OrbitCamera(), image_size=None,
                   joint_map: JointMap | None = None, skeleton: str | None = None,
                   fps: float | None = None) -> SkeletonSequence:
    """A 3D UsdSkel animation projected to 2D.

    ``camera`` is an orbit camera, or the prim path of a UsdGeom.Camera in
    the file (then ``image_size`` gives the resolution). Frames keep the
    stage's own frame numbers unless ``fps`` resamples them.
    """
    from usdsprite.formats.usdskel3d import camera_matrices, read_scene_motion

    scene = read_scene_motion(path, skeleton)
    motion, frames = scene.motion, scene.frames
    if fps is not None and fps != motion.fps:
        motion = motion.resampled(fps)
        frames = np.arange(motion.n_frames) + int(frames[0])
    if isinstance(camera, str):
        size = tuple(image_size or (1920, 1080))
        # Resampled frames fall between stage frames; evaluate the camera there.
        times = frames if fps is None else scene.frames[0] + np.arange(motion.n_frames) * (
            scene.motion.fps / motion.fps)
        views, projs = camera_matrices(scene.stage, camera, times, size, path)

        def project(p):
            return project_pinhole(p, views, projs, size)
    else:
        size = camera.image_size

        def project(p):
            return project_orbit(p, camera, motion.up_axis)
    return _sequence_from_motion(motion, joint_map, frames, project, size,
                                 f"usdskel:{Path(path).name}", path)


def _detected_level(topology, mapped) -> str:
    """The most detailed level, up to ``topology``'s, whose last part a detector found at
    least once in the file (BODY_25 files whose foot keypoints are all zero are the body's)."""
    from usdsprite.core.skeleton import DETAIL, LEVELS
    order = list(LEVELS)
    level = "body"
    for name in order[1:order.index(level_of(topology)) + 1]:
        joints = [topology.names.index(j) for j, _ in DETAIL[LEVELS[name][-1]]]
        if any((c[..., joints] > 0).any() for _, c in mapped):
            level = name
    return level


def _mapped(layout, people) -> tuple:
    """(topology, spec, each frame's (positions, confidence)): the keypoints of ``people`` on
    the most detailed level the layout has and the file detected (a level's joints are the
    next one's first, so a lower level is a cut of the higher's arrays)."""
    topology = human_topology(layout_level(layout))
    spec = layout_spec(layout, topology)
    mapped = [keypoints_to_joints(p, spec) for p in people]
    topology = human_topology(_detected_level(topology, mapped))
    n = topology.n_joints
    return topology, spec[:n], [(pos[..., :n, :], conf[..., :n]) for pos, conf in mapped]


def _keypoint_sequence(frames, pos, conf, hidden, person, ids, fps, image_size, origin,
                       source, repair_swaps: bool, notes: dict | None, topology=HUMAN15) -> SkeletonSequence:
    chosen = follow_person(pos, conf, ids, person)
    positions = gather(pos, chosen, np.nan)
    confidence = gather(conf, chosen, 0.0)
    hid = gather(hidden, chosen, False)
    if repair_swaps:
        positions, (confidence, hid), swaps = repair_side_swaps(frames, positions, confidence, hid,
                                                                names=topology.names)
        if notes is not None:  # frame numbers
            notes["side_swaps"] = {group: np.asarray(frames)[i] for group, i in swaps.items()}
    visible = (confidence > 0) & ~hid
    if not visible.any():
        raise InputError("no joint of the followed person is ever detected", path=source)
    if image_size is None or min(image_size) <= 0:
        hi = np.nanmax(positions.reshape(-1, 2), axis=0)
        image_size = (int(np.ceil(hi[0])) + 1, int(np.ceil(hi[1])) + 1)
    try:
        return SkeletonSequence(topology, frames, positions, confidence, visible, fps, image_size,
                                origin)
    except InputError as exc:
        exc.path = exc.path or str(source)
        raise


def import_openpose(folder, *, fps: float = 30.0, image_size=None,
                    person: int | None = None, repair_swaps: bool = True,
                    notes: dict | None = None) -> SkeletonSequence:
    """A folder of OpenPose JSON files, following one person throughout.

    OpenPose files carry neither the frame rate nor the image size: pass
    them (``image_size`` defaults to the extent of the keypoints). Single frames with the
    legs (or arms) given left for right are put back unless ``repair_swaps`` is False
    (:func:`~usdsprite.core.keypoints.repair_side_swaps`); their frame numbers, per group
    (``legs``, ``arms``), go into ``notes["side_swaps"]`` when ``notes`` is given.
    """
    from usdsprite.formats.openpose import read_folder

    frames, people, ids, layout = read_folder(folder)
    topology, _, mapped = _mapped(layout, people)  # BODY_25: the feet too, if detected
    hidden = [np.zeros(m[1].shape, dtype=bool) for m in mapped]
    return _keypoint_sequence(frames, [m[0] for m in mapped], [m[1] for m in mapped], hidden,
                              person, ids, fps, image_size, f"openpose:{Path(folder).name}", folder,
                              repair_swaps, notes, topology)


def import_coco(path, *, fps: float = 30.0, image_size=None, person: int | None = None,
                video: str | None = None, repair_swaps: bool = True,
                notes: dict | None = None) -> SkeletonSequence:
    """One video of a COCO keypoint file (COCO-17, PoseTrack or JHMDB names).

    Keypoints labelled as hidden (flag 1) keep their position and are marked
    not visible. ``repair_swaps`` and ``notes`` as for :func:`import_openpose`.
    """
    from usdsprite.formats.coco import read_coco

    frames, people, ids, names, hidden, size = read_coco(path, video)
    topology, spec, mapped = _mapped(names, people)  # COCO-WholeBody: the feet and hands too
    hid = [np.stack([h[:, list(idx)].any(axis=1) if idx else np.zeros(len(h), bool) for idx in spec], axis=1)
           for h in hidden]
    return _keypoint_sequence(frames, [m[0] for m in mapped], [m[1] for m in mapped], hid,
                              person, ids, fps, image_size or size, f"coco:{Path(path).name}", path,
                              repair_swaps, notes, topology)
