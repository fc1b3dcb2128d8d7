"""The remap as USD (schema, the retimed animation at whole frames) and JSON; the match command."""

import json

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from conftest import MOCAP
from usdsprite import errors
from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.usdcheck import check_file, usd_validation_problems
from usdsprite.formats.usdskel import read_skeleton_stage

WALK, HOP = MOCAP / "131_01.bvh", MOCAP / "131_03.bvh"


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    from usdsprite.cli import main
    d = tmp_path_factory.mktemp("remap")
    assert main(["-q", "import", "bvh", str(WALK), "-o", str(d / "src.usda"), "--fps", "30"]) == 0
    assert main(["-q", "import", "bvh", str(HOP), "-o", str(d / "tgt.usda"), "--fps", "24",
                 "--first-frame", "1001", "--view", "three-quarter"]) == 0
    return d


def _match(cli, d, *extra):
    return cli("match", "--source", d / "src.usda", "--target", d / "tgt.usda", "-o", d / "remap.usda",
               "--json", d / "remap.json", *extra)


def test_match_writes_a_valid_remap_stage(cli, stages):
    code, out, err = _match(cli, stages)
    assert code == 0, err
    assert "jumps" in out and "remap.usda" in out
    stage = Usd.Stage.Open(str(stages / "remap.usda"))
    root = stage.GetDefaultPrim()
    assert root.HasAPI("SpriteRemapAPI")
    assert usd_validation_problems(stage) == []
    assert check_file(stages / "remap.usda") == []
    remap = read_remap_stage(stages / "remap.usda")
    target, _ = read_skeleton_stage(stages / "tgt.usda")
    source, _ = read_skeleton_stage(stages / "src.usda")
    np.testing.assert_array_equal(remap.target_frames, target.frames)
    assert set(remap.source_frames.tolist()) <= set(source.frames.tolist())
    assert remap.settings["freeze_penalty"] == 0.2 and remap.fps == 24
    assert "usdsprite match" in (stages / "remap.usda").read_text()  # command line kept
    assert json.loads(root.GetCustomDataByKey("usdsprite:settings")) == remap.settings


def test_retimed_skeleton_plays_the_chosen_frames_at_whole_frames(cli, stages):
    assert _match(cli, stages)[0] == 0
    remap = read_remap_stage(stages / "remap.usda")
    retimed = Usd.Stage.Open(str(stages / "remap.usda"))
    src = Usd.Stage.Open(str(stages / "src.usda"))
    q = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(retimed.GetPrimAtPath("/Sprite/Skel")))
    sq = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(src.GetPrimAtPath("/Sprite/Skel")))
    anim = retimed.GetPrimAtPath("/Sprite/Skel/Anim")
    conf, sconf = (p.GetAttribute("sprite:confidence") for p in (anim, src.GetPrimAtPath("/Sprite/Skel/Anim")))
    tr = anim.GetAttribute("translations")
    # samples at whole frames only (no sub-frame keys for a DCC to round onto frames)
    assert tr.GetTimeSamples() == [float(t) for t in remap.target_frames]
    pairs = list(zip(remap.target_frames.tolist(), remap.source_frames.tolist()))
    for t, s in pairs:
        want = np.array(sq.ComputeJointSkelTransforms(Usd.TimeCode(float(s))))
        got = np.array(q.ComputeJointSkelTransforms(Usd.TimeCode(float(t))))
        np.testing.assert_array_equal(got, want, err_msg=f"target {t}, source {s}")
        assert list(conf.Get(t)) == list(sconf.Get(s))
    # between frames: halfway between the two picks
    (t0, _), (t1, _) = pairs[10], pairs[11]
    mid = (np.array(tr.Get(t0)) + np.array(tr.Get(t1))) / 2
    np.testing.assert_allclose(np.array(tr.Get(t0 + 0.5)), mid, atol=1e-5)


def test_usdsprite_reads_its_remap_as_a_skeleton_stage(cli, stages):
    """inspect, check and match --source take a remap stage (a retimed skeleton)."""
    assert _match(cli, stages)[0] == 0
    code, out, err = cli("inspect", stages / "remap.usda")
    assert code == 0, err
    assert "1001-" in out
    code, _, err = cli("check", stages / "remap.usda")
    assert code == 0, err
    retimed, _ = read_skeleton_stage(stages / "remap.usda")
    remap = read_remap_stage(stages / "remap.usda")
    source, _ = read_skeleton_stage(stages / "src.usda")
    index = {int(f): i for i, f in enumerate(source.frames)}
    np.testing.assert_array_equal(retimed.frames, remap.target_frames)
    np.testing.assert_array_equal(retimed.positions,
                                  source.positions[[index[int(s)] for s in remap.source_frames]])
    code, _, err = cli("match", "--source", stages / "remap.usda", "--target", stages / "tgt.usda",
                       "-o", stages / "again.usda")
    assert code == 0, err


def test_json_remap(cli, stages):
    assert _match(cli, stages)[0] == 0
    doc = json.loads((stages / "remap.json").read_text())
    for key in ("target_frames", "source_frames", "cost", "segments", "settings", "stats"):
        assert key in doc
    n = len(doc["target_frames"])
    assert len(doc["source_frames"]) == len(doc["cost"]) == n
    assert doc["target_frames"][0] == 1001
    assert set(doc["stats"]) >= {"jumps", "longest_freeze", "stutters"}
    assert all(a <= b for a, b in doc["segments"])
    remap = read_remap_stage(stages / "remap.usda")
    assert doc["source_frames"] == remap.source_frames.tolist()
    assert set(doc["stats"]["passes"]) == {"global", "refine", "smooth"}


def test_same_inputs_give_identical_outputs(cli, stages):
    assert _match(cli, stages)[0] == 0
    first = (stages / "remap.usda").read_bytes(), (stages / "remap.json").read_bytes()
    assert _match(cli, stages)[0] == 0
    assert ((stages / "remap.usda").read_bytes(), (stages / "remap.json").read_bytes()) == first


def test_every_setting_has_an_option(cli, stages):
    code, _, err = _match(cli, stages, "--no-refine", "--smoothing-window", "0", "--pin", "1010=40",
                          "--exclude", "0-5", "--weight", "l_ankle=0", "--jump-candidates", "2",
                          "--max-freeze", "3")
    assert code == 0, err
    remap = read_remap_stage(stages / "remap.usda")
    assert remap.source_frames[remap.target_frames.tolist().index(1010)] == 40
    assert (remap.source_frames > 5).all()
    assert remap.settings["refine"] is False and remap.settings["pins"] == [[1010, 40]]
    assert remap.settings["joint_weights"] == [["l_ankle", 0.0]]


@pytest.mark.parametrize("extra, message", [
    (["--pin", "5=40"], "target frame 5 is not in the target"),
    (["--pin", "1010=99999"], "source frame 99999 is not in the source"),
    (["--max-skip", "0"], "max_skip must lie in 1..8"),
    (["--weight", "tail=0"], "unknown joint 'tail'"),
])
def test_bad_match_requests(cli, stages, extra, message):
    before = (stages / "remap.usda").read_bytes() if (stages / "remap.usda").exists() else None
    code, _, err = _match(cli, stages, *extra)
    assert code == errors.EXIT_MATCH, err
    assert message in err and len(err.strip().splitlines()) == 1
    after = (stages / "remap.usda").read_bytes() if (stages / "remap.usda").exists() else None
    assert after == before


def test_different_topologies_are_refused(cli, stages, tmp_path):
    other = tmp_path / "other.usda"
    text = (stages / "src.usda").read_text()
    # rename one joint: a different skeleton
    other.write_text(text.replace('"head/neck/pelvis', '"head/neck/hips').replace('"pelvis"', '"hips"')
                     .replace('uniform token sprite:level = "body+feet+hands"', ''))
    code, _, err = cli("match", "--source", other, "--target", stages / "tgt.usda", "-o", tmp_path / "r.usda")
    assert code == errors.EXIT_MATCH and "skeletons differ" in err
    assert not (tmp_path / "r.usda").exists()


def test_match_checks_every_output_first_and_writes_both_or_neither(cli, stages):
    assert _match(cli, stages)[0] == 0
    before = (stages / "remap.usda").read_bytes()
    (stages / "afile").write_text("in the way")
    code, _, err = cli("match", "--source", stages / "src.usda", "--target", stages / "tgt.usda",
                       "-o", stages / "remap.usda", "--json", stages / "afile" / "remap.json",
                       "--freeze-penalty", "0.7")
    assert code == 4 and "afile" in err and len(err.strip().splitlines()) == 1
    assert (stages / "remap.usda").read_bytes() == before  # the good file is kept
    # a missing folder is made, as every command makes its output folders
    code, _, err = cli("match", "--source", stages / "src.usda", "--target", stages / "tgt.usda",
                       "-o", stages / "nodir" / "deeper" / "remap.usda")
    assert code == 0 and (stages / "nodir" / "deeper" / "remap.usda").is_file(), err


def _edited(stages, tmp_path, edit):
    """A copy of the match's remap beside the sources, with ``edit(root)`` applied."""
    import shutil
    from pxr import Sdf, Vt
    from usdsprite.formats.remap import ATTRS
    out = stages / f"edited_{tmp_path.name}.usda"
    shutil.copy(stages / "remap.usda", out)
    stage = Usd.Stage.Open(str(out))
    edit(stage.GetDefaultPrim(), ATTRS, Vt, Sdf)
    stage.GetRootLayer().Save()
    return out


def _set(name, values, kind="IntArray"):
    def edit(root, attrs, vt, sdf):
        root.GetAttribute(attrs[name]).Set(getattr(vt, kind)(values))
    return edit


def test_check_reports_a_hand_edited_remap(cli, stages, tmp_path):
    code, _, err = _match(cli, stages)
    assert code == 0, err
    remap = read_remap_stage(stages / "remap.usda")
    n = len(remap.source_frames)
    picks = remap.source_frames.tolist()
    cost = remap.cost.tolist()
    cases = {
        "out of the footage": (_set("source_frames", [-4] + picks[1:-1] + [99999]),
                               "2 frames are not in the source"),
        "different lengths": (_set("source_frames", picks[:-3]), "remap arrays disagree"),
        "NaN costs": (_set("cost", [float("nan")] + cost[1:], "FloatArray"), "costs are NaN"),
        "a source outside the project": (
            lambda root, attrs, vt, sdf: root.GetAttribute(attrs["source"]).Set(
                sdf.AssetPath(str(stages / "src.usda"))), "points outside the project"),
        "picks that disagree with the animation": (
            _set("source_frames", picks[::-1]), "disagrees with sprite:remap:sourceFrames"),
    }
    for what, (edit, message) in cases.items():
        path = _edited(stages, tmp_path / what.replace(" ", "_"), edit)
        problems = check_file(path)
        assert any(message in p for p in problems), (what, problems)
        code, out, err = cli("check", path)
        assert code == errors.EXIT_CHECK and message in out + err, (what, out, err)
    assert n > 3 and check_file(stages / "remap.usda") == []
