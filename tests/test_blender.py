"""Blender (PyPI ``bpy`` 5.0.1, in its own virtual environment) reads the demo's skeleton and
remap stages as usd-core does, frame by frame."""

import json
import subprocess

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from conftest import ROOT, blender_python
from usdsprite.formats.remap import read_remap_stage


def _blender(stage_path, tmp_path):
    out = tmp_path / f"{stage_path.stem}.json"
    run = subprocess.run([str(blender_python()), str(ROOT / "tests" / "blender" / "dump_usd.py"),
                          str(stage_path), str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(out.read_text())


def _usd_positions(stage_path, frames, names):
    """World positions of the joints at each frame, as usd-core evaluates them."""
    stage = Usd.Stage.Open(str(stage_path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Sprite/Skel"))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    order = [str(j).rsplit("/", 1)[-1] for j in query.GetJointOrder()]
    index = [order.index(n) for n in names]
    out = []
    for f in frames:
        t = Usd.TimeCode(float(f))
        world = np.array(UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(t))
        joints = np.array(query.ComputeJointSkelTransforms(t))[:, 3, :]  # row-vector translations
        out.append((joints @ world)[index, :3])
    return np.array(out)


def _fit(a, b):
    """The rotation, scale and shift taking points ``a`` (N, 3) onto ``b`` (least squares)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, s, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1, 1, d]) @ vt
    k = (s * [1, 1, d]).sum() / ((a - ca) ** 2).sum()
    return lambda p: (p - ca) @ r * k + cb


def _frame_exact(doc, stage_path, frames):
    """(usd-core's joint positions at ``frames``, the figure's size, and per frame whether
    Blender's ``doc`` shows the same to 1e-5 of the size, Blender's Z up fitted away)."""
    got = np.array([doc["frames"][str(f)] for f in frames])
    want = _usd_positions(stage_path, frames, doc["bones"])
    to_blender = _fit(want.reshape(-1, 3), got.reshape(-1, 3))  # Blender turns Y up into Z up
    err = np.linalg.norm(to_blender(want.reshape(-1, 3)).reshape(got.shape) - got, axis=2)
    size = np.ptp(got.reshape(-1, 3), axis=0).max()
    return want, size, err.max(axis=1) < 1e-5 * size


@pytest.mark.slow
@pytest.mark.parametrize("name", ["source.usda", "target.usda", "remap.usda"])
def test_blender_plays_the_demo_stages_frame_exact(demo_output, tmp_path, name):
    out, code, _, err = demo_output
    assert code == 0, err
    doc = _blender(out / name, tmp_path)
    assert doc["usd"] and doc["blender"].startswith("5.0")
    stage = Usd.Stage.Open(str(out / name))
    assert (doc["frame_start"], doc["frame_end"]) == (stage.GetStartTimeCode(), stage.GetEndTimeCode())
    frames = list(range(doc["frame_start"], doc["frame_end"] + 1))
    _, size, exact = _frame_exact(doc, out / name, frames)
    assert exact.sum() == len(frames), f"{exact.sum()} of {len(frames)} frames exact in Blender"
    if name == "target.usda":  # the rig's feet and hands: bones below the ankles and wrists
        assert {"l_toe", "r_toe", "l_index", "r_thumb"} <= set(doc["bones"]), doc["bones"]
    if name == "remap.usda":
        remap = read_remap_stage(out / name)
        assert len(frames) == len(remap.target_frames) == 221
        # every frame shows the remap's pick: the source's joints at that source frame
        src = _usd_positions(out / "source.usda", remap.source_frames.tolist(), doc["bones"])
        src_world = _usd_positions(out / name, remap.target_frames.tolist(), doc["bones"])
        np.testing.assert_allclose(src_world, src, atol=1e-6 * size)
