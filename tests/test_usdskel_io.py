"""Skeleton stages: layout DCCs need, exact round trip, validators, silent failures."""

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel

from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence, Topology
from usdsprite.errors import InputError, OutputError
from usdsprite.formats import usdskel
from usdsprite.formats.usdcheck import check_file, usd_validation_problems


def random_seq(n=50, topo=HUMAN15, seed=0, first=1001, size=(1920, 1080)):
    rng = np.random.default_rng(seed)
    j = topo.n_joints
    pos = rng.uniform(-50, size[0] + 50, (n, j, 2))  # joints may leave the image
    pos[rng.uniform(size=(n, j)) < 0.05] = np.nan
    conf = rng.uniform(0.01, 1, (n, j)).astype(np.float32)
    vis = rng.uniform(size=(n, j)) > 0.2
    return SkeletonSequence(topo, np.arange(first, first + n), pos, conf, vis, 23.976, size, "test")


def test_round_trip_exact_to_quarter_of_a_256th(tmp_path):
    seq = random_seq()
    out = usdskel.write_skeleton_stage(seq, tmp_path / "s.usda")
    back, footage = usdskel.read_skeleton_stage(out)
    assert footage is None
    assert back.topology == seq.topology
    np.testing.assert_array_equal(back.frames, seq.frames)
    np.testing.assert_array_equal(back.missing, seq.missing)
    err = np.nanmax(np.abs(back.positions - seq.positions))
    assert err <= 1 / 512  # quantised to the 1/256 px grid
    np.testing.assert_array_equal(back.positions, usdskel.quantise(seq.positions))
    np.testing.assert_array_equal(back.confidence, seq.confidence)
    np.testing.assert_array_equal(back.visible, seq.visible)
    assert back.fps == pytest.approx(23.976) and back.image_size == (1920, 1080)
    assert back.origin == "test"
    # and a second trip changes nothing at all
    again, _ = usdskel.read_skeleton_stage(usdskel.write_skeleton_stage(back, tmp_path / "t.usdc"))
    np.testing.assert_array_equal(again.positions, back.positions)


def test_confidence_blocked_at_some_frames_reads_as_unset_there(tmp_path):
    """A DCC may block a per-frame attribute at some frames (no value there): those frames
    read the default (confidence 1, visible), the others their own values."""
    seq = random_seq(12)
    out = usdskel.write_skeleton_stage(seq, tmp_path / "s.usda")
    stage = Usd.Stage.Open(str(out))
    anim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    for name in (usdskel.ATTR_CONFIDENCE, usdskel.ATTR_VISIBILITY):
        for t in (1003, 1008):
            anim.GetAttribute(name).Set(Sdf.ValueBlock(), t)
    stage.Save()
    back, _ = usdskel.read_skeleton_stage(out)
    blocked = np.isin(back.frames, (1003, 1008))
    np.testing.assert_array_equal(back.confidence[blocked], 1.0)
    np.testing.assert_array_equal(back.confidence[~blocked], seq.confidence[~blocked])
    np.testing.assert_array_equal(back.visible[~blocked], seq.visible[~blocked])
    assert back.visible[blocked].all()


def test_layout_dccs_need(tmp_path):
    seq = random_seq(10)
    stage = Usd.Stage.Open(str(usdskel.write_skeleton_stage(seq, tmp_path / "s.usda")))
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root) and root.HasAPI("SpriteSkeletonAPI")
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Sprite/Skel"))
    assert skel.GetPrim().HasAPI(UsdSkel.BindingAPI)
    anim_path = UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()[0]
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_path))
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        assert attr.HasAuthoredValue()
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == pytest.approx(23.976)
    assert anim.GetTranslationsAttr().GetTimeSamples() == list(range(1001, 1011))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1001, 1010)
    for m in skel.GetBindTransformsAttr().Get():
        assert Gf.Matrix4d(m).GetDeterminant() > 0
        assert Gf.Matrix4d(m).ExtractRotationMatrix() == Gf.Matrix3d(1)
    # The prim transform flips pixels into the scene: (0, 0) is the image's top left.
    xf = UsdGeom.Xformable(skel).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    assert xf.GetDeterminant() > 0
    h = seq.image_size[1]
    k = usdskel.SCENE_HEIGHT / h
    top_left = xf.Transform(Gf.Vec3d(0, 0, 0))
    bottom_right = xf.Transform(Gf.Vec3d(1920, h, 0))
    assert top_left == pytest.approx(Gf.Vec3d(0, usdskel.SCENE_HEIGHT, 0), abs=1e-6)
    assert bottom_right == pytest.approx(Gf.Vec3d(1920 * k, 0, 0), abs=1e-6)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"


def test_usd_validators_report_nothing(tmp_path):
    path = usdskel.write_skeleton_stage(random_seq(), tmp_path / "s.usda")
    assert usd_validation_problems(Usd.Stage.Open(str(path))) == []
    assert check_file(path) == []


def test_world_positions_through_usdskel_match_pixels(tmp_path):
    """What a DCC evaluates (skel space * prim transform) is the flipped pixel position."""
    seq = random_seq(5)
    stage = Usd.Stage.Open(str(usdskel.write_skeleton_stage(seq, tmp_path / "s.usda")))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Sprite/Skel"))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    to_world = np.array(UsdGeom.Xformable(skel).ComputeLocalToWorldTransform(1003))
    world = np.array(query.ComputeJointSkelTransforms(1003))[:, 3, :] @ to_world
    k = usdskel.SCENE_HEIGHT / seq.image_size[1]
    known = ~seq.missing[2]
    expected = usdskel.quantise(seq.positions[2, known])
    np.testing.assert_allclose(world[known, 0] / k, expected[:, 0], atol=1e-3)
    np.testing.assert_allclose((usdskel.SCENE_HEIGHT - world[known, 1]) / k, expected[:, 1],
                               atol=1e-3)


def test_other_tree_topology_round_trips(tmp_path):
    topo = Topology(("root", "root/spine", "root/spine/head", "root/tail", "root/tail/tip",
                     "root/spine/l_fin", "root/spine/r_fin"))
    seq = random_seq(7, topo=topo)
    back, _ = usdskel.read_skeleton_stage(usdskel.write_skeleton_stage(seq, tmp_path / "fish.usda"))
    assert back.topology == topo
    np.testing.assert_array_equal(back.positions, usdskel.quantise(seq.positions))


def test_footage_round_trip(tmp_path):
    (tmp_path / "plates").mkdir()
    footage = Footage("plates/plate.####.exr", (1001, 1050), (1920, 1080), 24.0, "mattes/m.####.png")
    usdskel.write_skeleton_stage(random_seq(), tmp_path / "s.usda", footage=footage)
    _, back = usdskel.read_skeleton_stage(tmp_path / "s.usda")
    assert back.frame_range == (1001, 1050) and back.resolution == (1920, 1080)
    assert back.fps == 24.0
    assert back.path.endswith("plate.####.exr") and back.matte_path.endswith("m.####.png")


def _edit(path, fn):
    stage = Usd.Stage.Open(str(path))
    fn(stage)
    stage.GetRootLayer().Save()


@pytest.mark.parametrize("attr", ["scales", "rotations", "translations"])
def test_animation_without_all_three_arrays_is_refused_not_read_as_rest_pose(tmp_path, attr):
    path = usdskel.write_skeleton_stage(random_seq(5), tmp_path / "s.usda")
    _edit(path, lambda s: s.GetPrimAtPath("/Sprite/Skel/Anim").RemoveProperty(attr))
    with pytest.raises(InputError, match=f"no {attr} authored"):
        usdskel.read_skeleton_stage(path)
    assert any(f"{attr} is not authored" in p for p in check_file(path))


def test_missing_binding_api_is_refused(tmp_path):
    path = usdskel.write_skeleton_stage(random_seq(5), tmp_path / "s.usda")
    _edit(path, lambda s: s.GetPrimAtPath("/Sprite/Skel").RemoveAPI(UsdSkel.BindingAPI))
    with pytest.raises(InputError, match="SkelBindingAPI"):
        usdskel.read_skeleton_stage(path)
    assert any("SkelBindingAPI" in p for p in check_file(path))


def test_array_size_mismatch_is_found_by_check(tmp_path):
    path = usdskel.write_skeleton_stage(random_seq(5), tmp_path / "s.usda")

    def shrink(stage):
        attr = stage.GetPrimAtPath("/Sprite/Skel/Anim").GetAttribute("sprite:confidence")
        attr.Set([0.5] * 14, 1003)

    _edit(path, shrink)
    problems = check_file(path)
    assert any("sprite:confidence has 14 entries at frame 1003" in p for p in problems)
    with pytest.raises(InputError, match="14 entries at frame 1003"):
        usdskel.read_skeleton_stage(path)


def test_nan_translation_is_found(tmp_path):
    path = usdskel.write_skeleton_stage(random_seq(5), tmp_path / "s.usda")

    def poison(stage):
        attr = stage.GetPrimAtPath("/Sprite/Skel/Anim").GetAttribute("translations")
        value = list(attr.Get(1002))
        value[3] = Gf.Vec3f(float("nan"), 0, 0)
        attr.Set(value, 1002)

    _edit(path, poison)
    assert any("NaN" in p and "frame 1002" in p for p in check_file(path))
    with pytest.raises(InputError, match="frame 1002"):
        usdskel.read_skeleton_stage(path)


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = usdskel.write_skeleton_stage(random_seq(5), tmp_path / "s.usda")
    before = path.read_bytes()
    monkeypatch.setattr(Sdf.Layer, "Export", lambda self, p: False)
    with pytest.raises(OutputError):
        usdskel.write_skeleton_stage(random_seq(6, seed=3), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.usda"]


def test_output_suffix_and_folder_are_checked(tmp_path):
    with pytest.raises(OutputError, match="must end in"):
        usdskel.write_skeleton_stage(random_seq(2), tmp_path / "s.txt")
    (tmp_path / "nope").write_text("a file")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        usdskel.write_skeleton_stage(random_seq(2), tmp_path / "nope" / "s.usda")
    usdskel.write_skeleton_stage(random_seq(2), tmp_path / "made" / "s.usda")  # a folder is made
    assert (tmp_path / "made" / "s.usda").is_file()


def test_same_input_gives_byte_identical_files(tmp_path):
    seq = random_seq()
    a = usdskel.write_skeleton_stage(seq, tmp_path / "a.usda").read_bytes()
    b = usdskel.write_skeleton_stage(seq, tmp_path / "b.usda").read_bytes()
    assert a == b


def test_outputs_get_ordinary_permissions(tmp_path):
    import os
    import stat
    path = usdskel.write_skeleton_stage(random_seq(2), tmp_path / "s.usda")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask  # not mkstemp's 0600


def _usdskel_positions(path):
    """What UsdSkel itself evaluates for the stage's frames (the reference the reader's own
    sums of translations must equal)."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Sprite/Skel"))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    times = list(UsdSkel.Animation(stage.GetPrimAtPath("/Sprite/Skel/Anim")).GetTranslationsAttr().GetTimeSamples())
    return usdskel.quantise(usdskel.skel_space_positions(query, times, 15))


@pytest.mark.parametrize("suffix", ["usda", "usdc"])
def test_plain_translations_are_summed_as_usdskel_evaluates_them(tmp_path, monkeypatch, suffix):
    seq = random_seq(40)
    path = usdskel.write_skeleton_stage(seq, tmp_path / f"s.{suffix}")
    ref = _usdskel_positions(path)
    ref[seq.missing] = np.nan
    calls = []
    real = usdskel.skel_space_positions
    monkeypatch.setattr(usdskel, "skel_space_positions", lambda *a: calls.append(1) or real(*a))
    back, _ = usdskel.read_skeleton_stage(path)
    assert calls == []  # no rotation or scale anywhere: the translations are summed
    np.testing.assert_array_equal(back.positions, ref)
    np.testing.assert_array_equal(back.confidence, seq.confidence)
    np.testing.assert_array_equal(back.visible, seq.visible)


def test_a_rotation_or_a_layer_over_the_samples_is_resolved_by_usd(tmp_path):
    """The short cuts hold only for one layer's samples and no rotation: a turned joint goes
    through UsdSkel, and samples a stronger layer overrides (the stage a sublayer under the
    edits) read as USD resolves them."""
    seq = random_seq(12)
    base = usdskel.write_skeleton_stage(seq, tmp_path / "base.usda")
    top = Sdf.Layer.CreateNew(str(tmp_path / "top.usda"))
    top.subLayerPaths.append("base.usda")
    top.timeCodesPerSecond = top.framesPerSecond = 23.976
    top.Save()
    stage = Usd.Stage.Open(str(tmp_path / "top.usda"))
    stage.SetEditTarget(stage.GetRootLayer())
    anim = stage.GetPrimAtPath("/Sprite/Skel/Anim")
    turned = [Gf.Quatf(1.0)] * 15
    turned[2] = Gf.Quatf(0.8, 0, 0, 0.6)  # r_shoulder turned about z: its children move
    anim.GetAttribute("rotations").Set(turned)
    conf = anim.GetAttribute("sprite:confidence")
    conf.Set([0.25] * 15, 1005)  # one sample of confidence in the stronger layer
    stage.GetRootLayer().Save()
    back, _ = usdskel.read_skeleton_stage(tmp_path / "top.usda")
    ref = _usdskel_positions(tmp_path / "top.usda")
    # a stronger layer's time samples replace the weaker one's whole (USD does not merge
    # them): 0.25 at every frame, so no joint reads as missing
    np.testing.assert_array_equal(back.positions, ref)
    plain, _ = usdskel.read_skeleton_stage(base)
    assert not np.allclose(back.positions[:, 3], plain.positions[:, 3], equal_nan=True)
    np.testing.assert_array_equal(back.positions[:, :2], _usdskel_positions(base)[:, :2])
    np.testing.assert_array_equal(back.confidence, np.full((12, 15), 0.25, np.float32))
