"""3D UsdSkel animations from DCCs, evaluated to world-space joint positions.

The skeleton is evaluated by UsdSkel itself (``UsdSkel.Cache`` skeleton
queries), at every whole frame from the animation's first to its last time
sample, and placed in the world with the Skeleton prim's transform, so a
``Z_UP`` group above the rig (as in glTF conversions) is honoured. A
``UsdGeom.Camera`` in the same stage can be used for the projection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdSkel

import usdsprite.formats.usd_schema  # noqa: F401  (the schema, known before any stage opens)
from usdsprite.core.motion3d import Motion3D, snap_rate
from usdsprite.errors import InputError
from usdsprite.formats.usdskel import open_stage


@dataclass(frozen=True)
class SceneMotion:
    """A rig's motion plus what the projection needs from the stage."""

    motion: Motion3D
    frames: np.ndarray  # int64 (F,): stage frame numbers
    stage: Usd.Stage
    skeleton_path: str


def _skeletons(stage: Usd.Stage) -> list[Usd.Prim]:
    return [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]


def read_scene_motion(path, skeleton: str | None = None) -> SceneMotion:
    """Evaluate the (only, or named) Skeleton of a USD file to world positions per frame."""
    path = Path(path)
    stage = open_stage(path)
    if skeleton:
        prim = stage.GetPrimAtPath(skeleton)
        if not prim or not prim.IsA(UsdSkel.Skeleton):
            raise InputError("no Skeleton at this path", path=path, where=f"<{skeleton}>")
    else:
        skels = _skeletons(stage)
        if not skels:
            raise InputError("the stage has no Skeleton", path=path)
        if len(skels) > 1:
            names = ", ".join(f"<{p.GetPath()}>" for p in skels)
            raise InputError(f"several Skeletons ({names}); choose one with --skeleton", path=path)
        prim = skels[0]
    where = f"<{prim.GetPath()}>"
    skel = UsdSkel.Skeleton(prim)
    query = UsdSkel.Cache().GetSkelQuery(skel)
    if not query:
        raise InputError("UsdSkel cannot evaluate this Skeleton", path=path, where=where)
    joints = [str(j) for j in query.GetJointOrder()]
    topo = query.GetTopology()
    ok, why = topo.Validate()
    if not ok:
        raise InputError(f"invalid joint topology: {why}", path=path, where=where)
    parents = np.array([topo.GetParent(i) for i in range(len(joints))], dtype=np.int64)

    times = []
    anim_q = query.GetAnimQuery()
    if anim_q:
        times = list(anim_q.GetJointTransformTimeSamples())
    if times:
        frames = np.arange(math.floor(times[0]), math.ceil(times[-1]) + 1, dtype=np.int64)
    else:
        start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        frames = (np.arange(math.floor(start), math.ceil(end) + 1, dtype=np.int64)
                  if stage.HasAuthoredTimeCodeRange() else np.array([0], dtype=np.int64))
    xf_cache = UsdGeom.XformCache()
    pos = np.empty((len(frames), len(joints), 3))
    for i, frame in enumerate(frames.tolist()):
        t = Usd.TimeCode(frame)
        xforms = query.ComputeJointSkelTransforms(t)
        if len(xforms) != len(joints):
            raise InputError(f"{len(xforms)} joint transforms for {len(joints)} joints at frame "
                             f"{frame}", path=path, where=where)
        xf_cache.SetTime(t)
        to_world = np.array(xf_cache.GetLocalToWorldTransform(prim))
        m = np.array(xforms)[:, 3, :]  # homogeneous joint origins in skeleton space (row vectors)
        pos[i] = (m @ to_world)[:, :3]
    if not np.isfinite(pos).all():
        f = int(np.argwhere(~np.isfinite(pos))[0][0])
        raise InputError(f"non-finite joint position at frame {int(frames[f])}", path=path, where=where)
    up = str(UsdGeom.GetStageUpAxis(stage))
    fps = snap_rate(stage.GetTimeCodesPerSecond())
    return SceneMotion(Motion3D(tuple(joints), parents, pos, fps, up), frames, stage, str(prim.GetPath()))


def _conformed(frustum: Gf.Frustum, aspect: float) -> Gf.Frustum:
    """The frustum with its window widened (never cropped) to ``aspect`` (CameraUtil's Fit)."""
    window = frustum.GetWindow()
    lo, hi = window.GetMin(), window.GetMax()
    width, height = hi[0] - lo[0], hi[1] - lo[1]
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    if width / height < aspect:
        width = height * aspect
    else:
        height = width / aspect
    out = Gf.Frustum(frustum)
    out.SetWindow(Gf.Range2d(Gf.Vec2d(cx - width / 2, cy - height / 2),
                             Gf.Vec2d(cx + width / 2, cy + height / 2)))
    return out


def camera_matrices(stage: Usd.Stage, camera: str, frames, image_size, path) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera and projection matrices ``(F, 4, 4)`` of a UsdGeom.Camera.

    The camera's aperture is conformed to the image's aspect ratio (fit), as
    a renderer does when the resolution and the aperture disagree.
    """
    prim = stage.GetPrimAtPath(camera)
    if not prim or not prim.IsA(UsdGeom.Camera):
        cams = [str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Camera)]
        hint = f"; cameras in the stage: {', '.join(cams)}" if cams else "; the stage has no camera"
        raise InputError(f"no UsdGeom.Camera at <{camera}>{hint}", path=path)
    cam = UsdGeom.Camera(prim)
    w, h = image_size
    views, projs = [], []
    for frame in np.asarray(frames).tolist():
        gf = cam.GetCamera(Usd.TimeCode(frame))
        frustum = _conformed(gf.frustum, w / h)
        views.append(np.array(frustum.ComputeViewMatrix()))
        projs.append(np.array(frustum.ComputeProjectionMatrix()))
    return np.array(views), np.array(projs)

