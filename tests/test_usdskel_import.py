"""3D UsdSkel animations from DCCs projected to 2D: cameras in the file, named views, real assets."""


import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel

from conftest import SAMPLES, shared_path
from usdsprite.core.projection import OrbitCamera
from usdsprite.core.rigs import joint_map_from_dict, load_joint_map
from usdsprite.errors import InputError
from usdsprite.formats.usdcheck import check_file
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.importers import import_usdskel

TWO_JOINTS = joint_map_from_dict({"joints": {n: ("b" if n == "head" else "a") for n in (
    "head neck r_shoulder r_elbow r_wrist l_shoulder l_elbow l_wrist pelvis r_hip r_knee r_ankle "
    "l_hip l_knee l_ankle").split()}}, "two")


def two_joint_stage(path, with_camera=True):
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    UsdGeom.SetStageUpAxis(stage, "Y")
    root = UsdSkel.Root.Define(stage, "/Char")
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    skel.CreateJointsAttr(["a", "a/b"])
    skel.CreateRestTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(1, 0, 0))])
    skel.CreateBindTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(1, 0, 0))])
    anim = UsdSkel.Animation.Define(stage, "/Char/Anim")
    anim.CreateJointsAttr(["a", "a/b"])
    anim.CreateRotationsAttr([Gf.Quatf(1)] * 2)
    anim.CreateScalesAttr([Gf.Vec3h(1, 1, 1)] * 2)
    t = anim.CreateTranslationsAttr()
    t.Set([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0)], 1)
    t.Set([Gf.Vec3f(0, 0, 0), Gf.Vec3f(0, 1, 0)], 2)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    if with_camera:
        cam = UsdGeom.Camera.Define(stage, "/Cam")
        cam.AddTranslateOp().Set(Gf.Vec3d(0, 0, 10))
        cam.CreateFocalLengthAttr(50)
        cam.CreateHorizontalApertureAttr(36)
        cam.CreateVerticalApertureAttr(24)
    stage.SetDefaultPrim(root.GetPrim())
    stage.GetRootLayer().Save()
    return path


def test_camera_in_the_file_projects_like_a_pinhole(tmp_path):
    path = two_joint_stage(tmp_path / "rig.usda")
    seq = import_usdskel(path, camera="/Cam", image_size=(1920, 1280), joint_map=TWO_JOINTS)
    assert list(seq.frames) == [1, 2] and seq.fps == 24
    f, d = 50 / 18, 10  # focal length over half the aperture, in aperture units; distance
    np.testing.assert_allclose(seq.positions[0, 1], [960, 640], atol=1e-6)  # the root, on axis
    np.testing.assert_allclose(seq.positions[0, 0], [960 + 960 * f / d, 640], atol=1e-6)
    f_y = 50 / 12
    np.testing.assert_allclose(seq.positions[1, 0], [960, 640 - 640 * f_y / d], atol=1e-6)
    # A wider image than the aperture widens the view (fit), it never crops.
    wide = import_usdskel(path, camera="/Cam", image_size=(2400, 1280), joint_map=TWO_JOINTS)
    np.testing.assert_allclose(wide.positions[1, 0], seq.positions[1, 0] + [240, 0], atol=1e-6)


def test_camera_errors_name_the_prim(tmp_path):
    path = two_joint_stage(tmp_path / "rig.usda")
    with pytest.raises(InputError, match="no UsdGeom.Camera at </Nope>; cameras in the stage: /Cam"):
        import_usdskel(path, camera="/Nope", joint_map=TWO_JOINTS)
    with pytest.raises(InputError, match="no Skeleton at this path.*</Char/Anim>"):
        import_usdskel(path, skeleton="/Char/Anim", joint_map=TWO_JOINTS)


def test_orbit_view_of_a_rig(tmp_path):
    path = two_joint_stage(tmp_path / "rig.usda", with_camera=False)
    front = import_usdskel(path, camera=OrbitCamera(image_size=(1000, 1000)), joint_map=TWO_JOINTS)
    # frame 1: b is right of a; frame 2: b is above a (y down in pixels)
    assert front.positions[0, 0, 0] > front.positions[0, 1, 0]
    assert front.positions[1, 0, 1] < front.positions[1, 1, 1]
    back = import_usdskel(path, camera=OrbitCamera(azimuth=180, image_size=(1000, 1000)), joint_map=TWO_JOINTS)
    assert back.positions[0, 0, 0] < back.positions[0, 1, 0]


@pytest.mark.shared
def test_cesium_man(tmp_path):
    path = shared_path("usd", "usdwg_rigged", "CesiumMan.usdz")
    with pytest.raises(InputError, match="unknown rig"):
        import_usdskel(path)
    jmap = load_joint_map(SAMPLES / "jointmaps" / "cesium_man.json")
    seq = import_usdskel(path, joint_map=jmap, camera=OrbitCamera(azimuth=90, image_size=(1280, 720)))
    assert seq.n_frames == 48 and list(seq.frames[[0, -1]]) == [1, 48] and seq.fps == 24
    head_y, ankle_y = seq.positions[:, 0, 1], seq.positions[:, [11, 14], 1].mean(axis=1)
    assert (head_y < ankle_y).all()  # upright, though the rig is Z-up inside a Y-up stage
    # a walk seen from the side: the feet pass each other
    ankles_dx = seq.positions[:, 11, 0] - seq.positions[:, 14, 0]
    assert ankles_dx.min() < 0 < ankles_dx.max()
    out = write_skeleton_stage(seq, tmp_path / "cesium.usda")
    assert check_file(out) == []


@pytest.mark.shared
def test_openusd_humanoid_is_recognised():
    path = shared_path("usd", "openusd_usdskel",
                       "usdImaging__usdImagingGL__testUsdImagingGLSkeleton__skeleton.usda")
    seq = import_usdskel(path, camera=OrbitCamera(image_size=(1920, 1080)))
    assert seq.n_frames == 3
    p = seq.positions[0]
    assert p[0, 1] < p[1, 1] < p[8, 1] < p[10, 1] < p[11, 1]  # head, neck, pelvis, knee, ankle
    assert p[2, 0] < p[1, 0] < p[5, 0]  # right shoulder on the image's left, from the front
