"""Levels of detail: feet and hands below the 15 joints, imported where a format has them
(never guessed where it has not), recorded in the stage, matched where both sides have them,
exported, and refused in one line when a map or a stage gets them wrong."""

import json
from dataclasses import replace

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from conftest import ROOT, shared_path
from usdsprite import errors
from usdsprite.core.projection import OrbitCamera
from usdsprite.core.rigs import load_joint_map
from usdsprite.core.skeleton import (HUMAN15, HUMAN_FEET, HUMAN_FULL, LEVELS, SkeletonSequence,
                                     check_detail, human_topology, level_of, shared_level)
from usdsprite.demo import MOCAP
from usdsprite.formats.usdskel import read_skeleton_stage, write_skeleton_stage
from usdsprite.importers import import_bvh, import_coco, import_openpose, import_usdskel

SAMPLES = ROOT / "samples"


def test_a_level_is_the_body_and_its_detail_below_the_ankles_and_wrists():
    assert list(LEVELS) == ["body", "body+feet", "body+feet+hands"]
    assert human_topology("body") == HUMAN15
    for topo in (HUMAN_FEET, HUMAN_FULL):
        assert topo.paths[:15] == HUMAN15.paths  # a reader of the body finds every body joint
        for name, parent in (("l_toe", "l_ankle"), ("r_heel", "r_ankle")):
            assert topo.names[topo.parents[topo.index(name)]] == parent
    assert HUMAN_FULL.names[topo.parents[HUMAN_FULL.index("l_thumb")]] == "l_wrist"
    assert [level_of(t) for t in (HUMAN15, HUMAN_FEET, HUMAN_FULL)] == list(LEVELS)
    assert shared_level(HUMAN_FULL, HUMAN_FEET) == "body+feet" and shared_level(HUMAN_FULL, HUMAN15) == "body"
    with pytest.raises(errors.InputError, match="unknown skeleton level"):
        human_topology("body+tail")


def _feet_walk(n=30):
    walk = import_bvh(MOCAP / "131_01.bvh", OrbitCamera(image_size=(640, 360)), fps=24)
    return walk.take(np.arange(n))


def test_a_stage_records_its_level_and_usd_sees_the_body_where_it_was(tmp_path, cli):
    seq = _feet_walk()
    assert level_of(seq.topology) == "body+feet+hands"
    path = write_skeleton_stage(seq, tmp_path / "walk.usda")
    stage = Usd.Stage.Open(str(path))
    assert stage.GetPrimAtPath("/Sprite").GetAttribute("sprite:level").Get() == "body+feet+hands"
    joints = list(UsdSkel.Skeleton(stage.GetPrimAtPath("/Sprite/Skel")).GetJointsAttr().Get())
    assert joints[:15] == list(HUMAN15.paths) and "head/neck/pelvis/l_hip/l_knee/l_ankle/l_toe" in joints
    back, _ = read_skeleton_stage(path)
    assert back.topology == seq.topology
    np.testing.assert_allclose(back.positions, seq.positions, atol=1 / 256, equal_nan=True)
    code, out, _ = cli("inspect", path)
    assert code == 0 and "joints      23, level body+feet+hands" in out
    assert cli("check", path)[0] == 0
    # what reads only the body (the tracker's start, a body-only match) reads it
    from usdsprite.track import read_joints
    frame, pos = read_joints(path)
    assert pos.shape == (15, 2) and frame == 0


def test_a_detail_joint_not_below_its_parent_is_one_line(tmp_path, cli):
    path = write_skeleton_stage(_feet_walk(), tmp_path / "walk.usda")
    text = path.read_text().replace("l_ankle/l_toe", "l_knee/l_toe")
    bad = tmp_path / "bad.usda"
    bad.write_text(text)
    code, _, err = cli("inspect", bad)
    assert code == errors.EXIT_INPUT and "detail joint 'l_toe' is below 'l_knee', not 'l_ankle'" in err
    assert len(err.strip().splitlines()) == 1
    code, out, err = cli("check", bad)
    assert code == errors.EXIT_CHECK and "detail joint 'l_toe' is below 'l_knee'" in out + err
    with pytest.raises(errors.TopologyError):
        check_detail(replace(HUMAN15).__class__(HUMAN15.paths + ("head/neck/r_shoulder/l_thumb",)))
    # a level the joints are not
    lie = tmp_path / "lie.usda"
    lie.write_text(path.read_text().replace('sprite:level = "body+feet+hands"', 'sprite:level = "body"'))
    code, _, err = cli("inspect", lie)
    assert code == errors.EXIT_INPUT and "sprite:level says 'body'" in err
    code, out, err = cli("check", lie)
    assert code == errors.EXIT_CHECK and "sprite:level says 'body'" in out + err


def test_a_joint_map_naming_a_detail_joint_the_rig_lacks_is_one_line(tmp_path, cli):
    jmap = json.loads((ROOT / "usdsprite" / "rigs" / "cmu_3dsmax.json").read_text())
    jmap["joints"]["l_heel"] = "LeftHeel"
    (tmp_path / "map.json").write_text(json.dumps(jmap))
    code, _, err = cli("import", "bvh", MOCAP / "131_01.bvh", "-o", tmp_path / "out.usda",
                       "--joint-map", tmp_path / "map.json")
    assert code == errors.EXIT_INPUT and "l_heel -> LeftHeel (a detail joint the rig lacks)" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "out.usda").exists()
    # the map's own detail joints that the rig has: imported, the heel it does not name missing
    del jmap["joints"]["l_heel"]
    (tmp_path / "map.json").write_text(json.dumps(jmap))
    assert cli("import", "bvh", MOCAP / "131_01.bvh", "-o", tmp_path / "out.usda",
               "--joint-map", tmp_path / "map.json")[0] == 0
    seq, _ = read_skeleton_stage(tmp_path / "out.usda")
    assert seq.missing[:, seq.topology.index("l_heel")].all()
    assert not seq.missing[:, seq.topology.index("l_toe")].any()


@pytest.mark.shared
def test_openpose_body25_brings_the_feet_and_exports_them_back(tmp_path):
    from usdsprite.formats.openpose import write_folder
    det = import_openpose(shared_path("video", "treadmill", "openpose_json_27"), fps=23.976,
                          image_size=(720, 720))
    assert level_of(det.topology) == "body+feet"
    for joint in ("l_toe", "r_toe", "l_heel", "r_heel"):
        assert (~det.missing[:, det.topology.index(joint)]).mean() > 0.8, joint
    # the heel lies below the ankle's knee side and near the ankle, the big toe in front
    a, h = det.topology.index("l_ankle"), det.topology.index("l_heel")
    assert np.nanmedian(np.linalg.norm(det.positions[:, a] - det.positions[:, h], axis=1)) < 40
    write_folder(det, tmp_path / "op", prefix="clip")
    back = import_openpose(tmp_path / "op", fps=23.976, image_size=(720, 720), repair_swaps=False)
    assert back.topology == det.topology
    np.testing.assert_allclose(back.positions, det.positions, atol=1e-4, equal_nan=True)
    # BODY_25 files whose feet are all zero are the body's: nothing guessed
    for f in (tmp_path / "op").glob("*.json"):
        doc = json.loads(f.read_text())
        kp = np.array(doc["people"][0]["pose_keypoints_2d"]).reshape(25, 3)
        kp[19:] = 0
        doc["people"][0]["pose_keypoints_2d"] = kp.ravel().tolist()
        f.write_text(json.dumps(doc))
    assert import_openpose(tmp_path / "op", fps=23.976).topology == HUMAN15


def _wholebody(tmp_path):
    rng = np.random.default_rng(3)
    body = rng.uniform(100, 500, (17, 2))
    feet = rng.uniform(100, 500, (6, 2))
    left, right = rng.uniform(100, 500, (21, 2)), rng.uniform(100, 500, (21, 2))
    tri = lambda p: np.c_[p, np.full(len(p), 2)].ravel().tolist()  # noqa: E731
    doc = {"images": [{"id": k, "file_name": f"clip/{k:04d}.jpg", "width": 640, "height": 640}
                      for k in range(3)],
           "annotations": [{"image_id": k, "keypoints": tri(body + k), "foot_kpts": tri(feet + k),
                            "lefthand_kpts": tri(left + k), "righthand_kpts": tri(right + k)}
                           for k in range(3)],
           "categories": [{"keypoints": ["nose", "left_eye", "right_eye", "left_ear", "right_ear",
                                         "left_shoulder", "right_shoulder", "left_elbow",
                                         "right_elbow", "left_wrist", "right_wrist", "left_hip",
                                         "right_hip", "left_knee", "right_knee", "left_ankle",
                                         "right_ankle"]}]}
    path = tmp_path / "wholebody.json"
    path.write_text(json.dumps(doc))
    return path, feet, left, right


def test_coco_wholebody_brings_the_feet_and_hands(tmp_path):
    path, feet, left, right = _wholebody(tmp_path)
    seq = import_coco(path, repair_swaps=False)
    assert level_of(seq.topology) == "body+feet+hands"
    at = lambda name: seq.positions[:, seq.topology.index(name)]  # noqa: E731
    # COCO-WholeBody's feet: left big toe, small toe, heel, then the right's; a hand's 21
    # points: the thumb's tip is 4, the index's 8
    for k in range(3):
        np.testing.assert_allclose(at("l_toe")[k], feet[0] + k)
        np.testing.assert_allclose(at("l_heel")[k], feet[2] + k)
        np.testing.assert_allclose(at("r_toe")[k], feet[3] + k)
        np.testing.assert_allclose(at("r_heel")[k], feet[5] + k)
        np.testing.assert_allclose(at("l_thumb")[k], left[4] + k)
        np.testing.assert_allclose(at("l_index")[k], left[8] + k)
        np.testing.assert_allclose(at("r_index")[k], right[8] + k)
    doc = json.loads(path.read_text())
    doc["annotations"][1]["foot_kpts"] = doc["annotations"][1]["foot_kpts"][:9]
    path.write_text(json.dumps(doc))
    with pytest.raises(errors.InputError, match="foot_kpts has 3 keypoints, COCO-WholeBody's 6"):
        import_coco(path)


@pytest.mark.shared
def test_dcc_rigs_bring_their_toes_and_fingers_through_their_joint_maps():
    cesium = import_usdskel(shared_path("usd", "usdwg_rigged", "CesiumMan.usdz"),
                            joint_map=load_joint_map(SAMPLES / "jointmaps" / "cesium_man.json"),
                            camera=OrbitCamera(azimuth=90, image_size=(1280, 720)))
    assert level_of(cesium.topology) == "body+feet"
    toe, ankle = cesium.topology.index("l_toe"), cesium.topology.index("l_ankle")
    assert not cesium.missing[:, toe].any()
    assert (cesium.positions[:, toe, 1] > cesium.positions[:, 0, 1]).all()  # the toes below the head
    assert np.linalg.norm(cesium.positions[:, toe] - cesium.positions[:, ankle], axis=1).min() > 1
    humanoid = import_usdskel(shared_path("usd", "openusd_usdskel",
                                          "usdImaging__usdImagingGL__testUsdImagingGLSkeleton__skeleton.usda"),
                              camera=OrbitCamera(image_size=(1920, 1080)))
    assert level_of(humanoid.topology) == "body+feet+hands"
    assert not humanoid.missing[:, [humanoid.topology.index(j) for j in
                                    ("l_toe", "r_toe", "l_thumb", "l_index", "r_thumb", "r_index")]].any()


def test_matching_uses_the_detail_both_sides_have_and_says_when_one_lacks_it(tmp_path, cli):
    cam = OrbitCamera(image_size=(640, 360))
    source = import_bvh(MOCAP / "131_01.bvh", cam, fps=24)
    target = import_bvh(MOCAP / "131_03.bvh", cam, fps=24, first_frame=1001).take(np.arange(60))
    write_skeleton_stage(source, tmp_path / "src.usda")
    write_skeleton_stage(source.on(HUMAN15), tmp_path / "body.usda")
    write_skeleton_stage(target, tmp_path / "tgt.usda")
    code, _, err = cli("match", "--source", tmp_path / "src.usda", "--target", tmp_path / "tgt.usda",
                       "-o", tmp_path / "both.usda")
    assert code == 0 and "matched on" not in err
    from usdsprite.formats.remap import read_remap_stage
    assert read_remap_stage(tmp_path / "both.usda").stats["level"] == "body+feet+hands"
    # the remap carries the source's detail: its skeleton plays the picks' feet and hands
    played, _ = read_skeleton_stage(tmp_path / "both.usda")
    assert level_of(played.topology) == "body+feet+hands"
    picks = read_remap_stage(tmp_path / "both.usda").source_frames
    np.testing.assert_allclose(played.positions, source.positions[np.searchsorted(source.frames, picks)],
                               atol=1 / 128, equal_nan=True)
    code, _, err = cli("match", "--source", tmp_path / "body.usda", "--target", tmp_path / "tgt.usda",
                       "-o", tmp_path / "body_remap.usda")
    assert code == 0
    assert "the target's skeleton is body+feet+hands, the other side's body: matched on body alone" in err
    assert read_remap_stage(tmp_path / "body_remap.usda").stats["level"] == "body"
    # the feet's weight moves the picks only through the feet
    from usdsprite.match import MatchSettings
    from usdsprite.match.takes import match_takes
    off, _ = match_takes([("src", source)], target, MatchSettings(foot_weight=0, hand_weight=0))
    body, _ = match_takes([("src", source.on(HUMAN15))], target.on(HUMAN15), MatchSettings())
    np.testing.assert_array_equal(off.source_frames, body.source_frames)


def test_a_sequence_seen_at_a_lower_level_keeps_its_body():
    seq = _feet_walk(5)
    body = seq.on(HUMAN15)
    assert body.topology == HUMAN15
    np.testing.assert_array_equal(body.positions, seq.positions[:, :15])
    assert isinstance(body, SkeletonSequence) and body.on(HUMAN15) is body


def test_openpose_export_writes_the_hands_wrist_thumb_and_index(tmp_path):
    from usdsprite.formats.openpose import write_folder
    seq = _feet_walk(3)
    write_folder(seq, tmp_path / "op", prefix="walk")
    doc = json.loads(sorted((tmp_path / "op").glob("*.json"))[1].read_text())
    person = doc["people"][0]
    for side in ("left", "right"):
        hand = np.array(person[f"hand_{side}_keypoints_2d"]).reshape(21, 3)
        s = side[0]
        for part, slot in (("wrist", 0), ("thumb", 4), ("index", 8)):
            np.testing.assert_allclose(hand[slot, :2], seq.positions[1, seq.topology.index(f"{s}_{part}")],
                                       atol=1e-4)
            assert hand[slot, 2] > 0
        assert (hand[[k for k in range(21) if k not in (0, 4, 8)], 2] == 0).all()  # not guessed
    body25 = np.array(person["pose_keypoints_2d"]).reshape(25, 3)
    np.testing.assert_allclose(body25[19, :2], seq.positions[1, seq.topology.index("l_toe")], atol=1e-4)
    assert body25[21, 2] == 0  # no heel in the rig: OpenPose's (0, 0, 0)


def test_takes_of_different_levels_are_refused_in_one_line(tmp_path, cli):
    """The remap bakes every take's animation onto one skeleton: takes must share it."""
    seq = _feet_walk(40)
    write_skeleton_stage(seq, tmp_path / "feet.usda")
    write_skeleton_stage(seq.on(HUMAN15).renumbered(500), tmp_path / "body.usda")
    write_skeleton_stage(seq.take(np.arange(20)).renumbered(1001), tmp_path / "tgt.usda")
    code, _, err = cli("match", "--source", tmp_path / "feet.usda", "--source", tmp_path / "body.usda",
                       "--target", tmp_path / "tgt.usda", "-o", tmp_path / "r.usda")
    assert code == errors.EXIT_MATCH and "another skeleton layout" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "r.usda").exists()
