"""Detector keypoints: OpenPose folders, COCO files, following one person, the way back."""

import json

import numpy as np
import pytest

from conftest import shared_path
from usdsprite.core.keypoints import BODY_25, COCO_17, follow_person, keypoints_to_joints, layout_spec
from usdsprite.core.skeleton import HUMAN_JOINTS
from usdsprite.errors import InputError
from usdsprite.formats.openpose import frame_number, read_folder, write_folder
from usdsprite.formats.usdskel import read_skeleton_stage, write_skeleton_stage
from usdsprite.importers import import_coco, import_openpose
from pathlib import Path


def body25(xy, conf=None):
    """A BODY_25 keypoint list from 15 (x, y) joints."""
    kp = np.zeros((25, 3))
    kp[:15, :2] = xy
    kp[:15, 2] = 0.9 if conf is None else conf
    return kp.ravel().tolist()


def pose(cx, cy, s=1.0):
    base = np.array([[0, -60], [0, -40], [-15, -40], [-20, -20], [-22, 0], [15, -40], [20, -20],
                     [22, 0], [0, 0], [-10, 0], [-10, 30], [-10, 60], [10, 0], [10, 30], [10, 60]], float)
    return base * s + [cx, cy]


def write_frames(folder, frames):
    folder.mkdir()
    for n, people in frames.items():
        doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": p} for p in people]}
        (folder / f"clip_{n:012d}_keypoints.json").write_text(json.dumps(doc))
    return folder


def test_frame_number_is_the_last_number_in_the_name():
    assert frame_number(Path("clip_000000000012_keypoints.json")) == 12
    assert frame_number(Path("take2_0042.json")) == 42
    assert frame_number(Path("007.json")) == 7


def test_body25_maps_in_order_and_zero_confidence_is_missing(tmp_path):
    xy = pose(300, 200)
    conf = np.full(15, 0.8)
    conf[4] = 0.0  # r_wrist not detected: OpenPose writes (0, 0, 0)
    kp = np.array(body25(xy, conf)).reshape(25, 3)
    kp[4, :2] = 0.0
    folder = write_frames(tmp_path / "op", {3: [kp.ravel().tolist()], 4: [body25(xy + 2)]})
    seq = import_openpose(folder, fps=25)
    assert list(seq.frames) == [3, 4] and seq.fps == 25
    assert seq.missing[0, 4] and not seq.visible[0, 4] and seq.confidence[0, 4] == 0
    assert np.isnan(seq.positions[0, 4]).all()  # never a joint at (0, 0)
    known = np.arange(15) != 4
    np.testing.assert_allclose(seq.positions[0, known], xy[known])
    np.testing.assert_allclose(seq.confidence[1], 0.9, rtol=1e-6)


def test_follows_one_person_when_others_come_and_go(tmp_path):
    a = [pose(200 + 3 * t, 300) for t in range(6)]
    b = [pose(500 - 4 * t, 310, 1.1) for t in range(6)]
    tiny = pose(50, 50, 0.3)
    frames = {0: [body25(a[0]), body25(tiny)], 1: [body25(b[1]), body25(a[1])], 2: [body25(b[2])],
              3: [body25(a[3]), body25(b[3]), body25(tiny)], 4: [], 5: [body25(b[5]), body25(a[5])]}
    seq = import_openpose(write_frames(tmp_path / "op", frames))
    assert seq.n_frames == 6
    for t in (0, 1, 3, 5):
        np.testing.assert_allclose(seq.positions[t], a[t], atol=1e-6)
    assert seq.missing[2].all() and seq.missing[4].all()  # only the other person, or nobody
    seq_b = import_openpose(write_frames(tmp_path / "op2", {1: frames[1], 2: frames[2]}), person=0)
    np.testing.assert_allclose(seq_b.positions[1], b[2], atol=1e-6)


def test_track_ids_are_followed_when_present():
    people = [np.array([pose(0, 0), pose(100, 0)]), np.array([pose(100, 0), pose(0, 0)])]
    conf = [np.ones((2, 15)), np.ones((2, 15))]
    chosen = follow_person(people, conf, ids=[[7, 8], [8, 7]], person=7)
    assert list(chosen) == [0, 1]
    with pytest.raises(InputError, match="track id 9"):
        follow_person(people, conf, ids=[[7, 8], [8, 7]], person=9)


def test_coco17_layout_derives_neck_and_pelvis():
    spec = layout_spec(COCO_17)
    assert spec[HUMAN_JOINTS.index("neck")] == (COCO_17.index("left_shoulder"), COCO_17.index("right_shoulder"))
    assert spec[HUMAN_JOINTS.index("pelvis")] == (COCO_17.index("left_hip"), COCO_17.index("right_hip"))
    assert spec[HUMAN_JOINTS.index("r_wrist")] == (COCO_17.index("right_wrist"),)
    kp = np.zeros((17, 3))
    kp[COCO_17.index("left_shoulder")] = [10, 10, 1]
    pos, conf = keypoints_to_joints(kp, spec)
    assert np.isnan(pos[1]).all() and conf[1] == 0  # neck needs both shoulders
    assert layout_spec(BODY_25)[8] == (BODY_25.index("MidHip"),)
    with pytest.raises(InputError, match="has no"):
        layout_spec(("nose", "tail"))


@pytest.mark.parametrize("doc, message", [
    ("{", "not valid JSON"),
    ('{"people": 3}', "no 'people' list"),
    ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "triples"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, 1, 4, 5, 1]}]}', "2 keypoints per person"),
    ('{"people": [{"pose_keypoints_2d": ["a", 2, 1]}]}', "not a list of numbers"),
    ('{"people": [{"pose_keypoints_2d": [NaN, 2, 1]}]}', "NaN"),
    ('{"people": []}', "no person is detected"),
])
def test_bad_openpose_files(tmp_path, doc, message):
    folder = tmp_path / "op"
    folder.mkdir()
    (folder / "f_000001_keypoints.json").write_text(doc)
    with pytest.raises(InputError, match=message) as info:
        import_openpose(folder)
    assert "op" in str(info.value)


def test_empty_and_duplicate_folders(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no \\*.json"):
        read_folder(tmp_path / "empty")
    dup = write_frames(tmp_path / "dup", {1: [body25(pose(1, 1))]})
    (dup / "other_01.json").write_text((dup / "clip_000000000001_keypoints.json").read_text())
    with pytest.raises(InputError, match="frame 1 appears twice"):
        read_folder(dup)


def test_export_and_import_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    pos = np.stack([pose(400 + t, 300) for t in range(5)]) + rng.normal(0, 1, (5, 15, 2))
    pos[2, 6] = np.nan
    from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
    seq = SkeletonSequence(HUMAN15, np.arange(10, 15), pos, rng.uniform(0.2, 1, (5, 15)),
                           np.ones((5, 15), bool), 24, (800, 600), "t")
    stage = write_skeleton_stage(seq, tmp_path / "s.usda")
    back_seq, _ = read_skeleton_stage(stage)
    files = write_folder(back_seq, tmp_path / "out", prefix="shot")
    assert files[0].name == "shot_000000000010_keypoints.json"
    again = import_openpose(tmp_path / "out", fps=24, image_size=(800, 600))
    np.testing.assert_array_equal(again.frames, seq.frames)
    np.testing.assert_array_equal(again.missing, seq.missing)
    np.testing.assert_allclose(again.positions, back_seq.positions, atol=1e-5, equal_nan=True)
    np.testing.assert_allclose(again.confidence, back_seq.confidence, atol=1e-5)


@pytest.mark.shared
@pytest.mark.parametrize("clip", ["27", "32", "95"])
def test_treadmill_detections(clip):
    folder = shared_path("video", "treadmill", f"openpose_json_{clip}")
    frames, people, _, layout = read_folder(folder)
    seq = import_openpose(folder, fps=23.976, image_size=(720, 720))
    assert list(seq.frames) == list(range(90)) and layout == BODY_25
    # The walker is followed through spurious detections: the neck never jumps.
    neck = seq.positions[:, 1]
    assert np.nanmax(np.linalg.norm(np.diff(neck, axis=0), axis=1)) < 30
    assert seq.visible.mean() > 0.95
    # Joints the detector missed are missing, never at (0, 0).
    assert not (seq.positions == 0).all(axis=2).any()
    raw_zero = sum(int((p[:, :15, 2] == 0).any()) for p in people if len(p))
    if clip != "95":
        assert raw_zero > 0 and seq.missing.any()


@pytest.mark.shared
def test_treadmill_missing_wrist_matches_the_file():
    folder = shared_path("video", "treadmill", "openpose_json_27")
    doc = json.loads((folder / "010.json").read_text())
    kp = np.array(doc["people"][0]["pose_keypoints_2d"]).reshape(25, 3)
    assert kp[4, 2] == 0  # r_wrist undetected in frame 10
    seq = import_openpose(folder)
    assert seq.missing[10, 4]


@pytest.mark.shared
def test_posetrack_coco_file():
    path = shared_path("keypoints", "posetrack18_gt", "annotations", "test_posetrack18_val.json")
    with pytest.raises(InputError, match="3 videos in one file; choose one with --video"):
        import_coco(path)
    seq = import_coco(path, video="012834")
    assert seq.image_size == (1920, 1080) and seq.n_frames == 1
    # head = nose; neck = mid-shoulders (PoseTrack has no neck keypoint)
    doc = json.loads(path.read_text())
    img = next(i for i in doc["images"] if str(i["vid_id"]) == "012834")
    anns = [a for a in doc["annotations"] if a["image_id"] == img["id"]]
    chosen = [a for a in anns if np.allclose(np.array(a["keypoints"]).reshape(17, 3)[0, :2], seq.positions[0, 0])]
    assert len(chosen) == 1
    kp = np.array(chosen[0]["keypoints"]).reshape(17, 3)
    np.testing.assert_allclose(seq.positions[0, 1], (kp[5, :2] + kp[6, :2]) / 2)
    for j in np.flatnonzero(seq.missing[0]):
        assert j in (HUMAN_JOINTS.index(n) for n in HUMAN_JOINTS)


@pytest.mark.shared
def test_jhmdb_named_layout():
    path = shared_path("keypoints", "jhmdb_gt", "test_jhmdb_sub1.json")
    seq = import_coco(path, video="00228")
    doc = json.loads(path.read_text())
    names = doc["categories"][0]["keypoints"]
    kp = np.array(doc["annotations"][0]["keypoints"]).reshape(-1, 3)
    assert seq.image_size == (320, 240)
    for joint, name in (("head", "head"), ("neck", "neck"), ("r_wrist", "right_wrist"), ("l_ankle", "left_ankle")):
        np.testing.assert_allclose(seq.positions[0, HUMAN_JOINTS.index(joint)], kp[names.index(name), :2])
    mid_hips = (kp[names.index("right_hip"), :2] + kp[names.index("left_hip"), :2]) / 2
    np.testing.assert_allclose(seq.positions[0, HUMAN_JOINTS.index("pelvis")], mid_hips)


def test_coco_hidden_keypoints_are_kept_but_not_visible(tmp_path):
    kp = np.zeros((17, 3))
    for i in range(17):
        kp[i] = [100 + i, 200 + i, 2]
    kp[COCO_17.index("left_knee"), 2] = 1   # labelled, hidden
    kp[COCO_17.index("right_ankle")] = 0    # not labelled
    doc = {"images": [{"id": 1, "file_name": "v/000005.jpg", "width": 640, "height": 480}],
           "annotations": [{"image_id": 1, "keypoints": kp.ravel().tolist()}],
           "categories": [{"keypoints": list(COCO_17)}]}
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    seq = import_coco(path)
    assert list(seq.frames) == [5]
    lk, ra = HUMAN_JOINTS.index("l_knee"), HUMAN_JOINTS.index("r_ankle")
    assert not seq.visible[0, lk] and not seq.missing[0, lk]
    assert seq.missing[0, ra]
    assert seq.visible[0, HUMAN_JOINTS.index("r_knee")]


SIZE = float(np.hypot(44, 120))  # the extent of pose(): one body size


def _walk(t, cx, cy, s=1.0):
    p = pose(cx + 2 * t, cy, s)
    p[4, 0] += 8 * np.sin(t / 3)  # a swinging wrist, so the poses are not all alike
    return p


@pytest.mark.parametrize("move", [0.6, 1.0, 2.0, 3.0])
def test_a_cut_where_the_only_person_moves_loses_nobody(tmp_path, move):
    before = [_walk(t, 200, 300) for t in range(10)]
    after = [_walk(t, 200 + move * SIZE, 300 - 0.3 * move * SIZE) for t in range(10, 20)]
    truth = before + after
    seq = import_openpose(write_frames(tmp_path / "op", {t: [body25(p)] for t, p in enumerate(truth)}))
    assert not seq.missing.any()
    np.testing.assert_allclose(seq.positions, np.array(truth), atol=1e-6)
    assert seq.empty_summary() == "every one of the 20 frames has a person"


def test_two_people_with_a_cut_follows_the_same_one(tmp_path):
    """Both people are elsewhere after the cut; the followed one is told by size and shape."""
    a = [_walk(t, 200, 300) for t in range(10)] + [_walk(t, 700, 250) for t in range(10, 20)]
    b = [pose(600, 320, 0.7) for _ in range(10)] + [pose(250, 330, 0.7) for _ in range(10)]
    frames = {t: ([body25(a[t]), body25(b[t])] if t % 2 else [body25(b[t]), body25(a[t])])
              for t in range(20)}
    seq = import_openpose(write_frames(tmp_path / "op", frames))
    np.testing.assert_allclose(seq.positions, np.array(a), atol=1e-6)
    # asked for the other one, that one is followed across the cut
    seq_b = import_openpose(write_frames(tmp_path / "op2", frames), person=0)  # b is first in frame 0
    np.testing.assert_allclose(seq_b.positions, np.array(b), atol=1e-6)


def _arms_up(cx, cy, s):
    """Ten frames of pose() with elbows and wrists raised: another moment of a shot."""
    out = [pose(cx, cy, s) for _ in range(10)]
    for p in out:
        p[[3, 4, 6, 7], 1] -= 50 * s
    return out


def _imported_across_a_cut(tmp_path, person, bystander, alternate=False):
    """Ten frames of a walk, then a cut to ``person`` and ``bystander`` (ten frames each; in
    alternating order with ``alternate``), imported; returns the walk and the joints."""
    a = [_walk(t, 200, 300) for t in range(10)]
    frames = {t: [body25(p)] for t, p in enumerate(a)}
    for t, (p, b) in enumerate(zip(person, bystander), start=10):
        frames[t] = [body25(b), body25(p)] if t % 2 or not alternate else [body25(p), body25(b)]
    return a, import_openpose(write_frames(tmp_path / "op", frames)).positions


def test_at_a_cut_between_two_alike_in_size_the_more_prominent_is_followed(tmp_path):
    """After the cut the person is a third larger and in another moment of the shot (arms
    up), a bystander a quarter smaller stands as the person stood before: size does not
    tell them apart (as far off either way), shape points to the bystander, and the shot is
    about the person (found in the benchmark's edited case with its jitter taken out, where
    the bystander was followed for the whole last shot: 18 degrees off, a fifth of the
    frames from the wrong clip)."""
    person = _arms_up(800, 300, 1.35)
    bystander = [_walk(t, 300, 330, 0.74) for t in range(10, 20)]
    a, got = _imported_across_a_cut(tmp_path, person, bystander, alternate=True)
    np.testing.assert_allclose(got, np.array(a + person), atol=1e-6)


def test_a_bystander_where_the_person_stood_at_a_cut_is_not_taken_for_the_person(tmp_path):
    """At the cut a bystander a fifth smaller, walking too, stands a third of a body size
    from where the person was, and the person is elsewhere, framed larger: no person moves
    that far or shrinks that much in a frame, so the tracklet ends there and the person is
    re-acquired (the benchmark's edits did this in 2 of 40 shots with a bystander)."""
    person = [_walk(t, 900, 280, 1.5) for t in range(10, 20)]
    bystander = [_walk(t, 200 + 0.33 * SIZE - 2 * t, 300, 0.8) for t in range(10, 20)]
    a, got = _imported_across_a_cut(tmp_path, person, bystander)
    np.testing.assert_allclose(got, np.array(a + person), atol=1e-6)


def test_a_cut_to_a_closer_framing_beside_a_bystander_of_the_old_size(tmp_path):
    """After the cut the person is framed half as large again, in another moment (arms up),
    and a bystander of nearly the person's old size walks as the person walked, far from
    where the person stood: by size and shape the bystander is nearer, and the shot is
    about the larger one (the benchmark's edit, Xia clips with everything at once, seed
    115: the bystander followed for 44 frames)."""
    person = _arms_up(900, 280, 1.5)
    bystander = [_walk(t, 550, 330, 0.9) for t in range(10, 20)]
    a, got = _imported_across_a_cut(tmp_path, person, bystander)
    np.testing.assert_allclose(got, np.array(a + person), atol=1e-6)


def test_a_person_leaving_and_coming_back_elsewhere(tmp_path):
    frames = {t: [body25(_walk(t, 200, 300))] for t in range(10)}
    frames.update({t: [] for t in range(10, 30)})
    frames[15] = [body25(pose(600, 100, 0.3), np.full(15, 0.1))]  # a faint speck: not a person
    frames.update({t: [body25(_walk(t, 900, 420))] for t in range(30, 40)})
    seq = import_openpose(write_frames(tmp_path / "op", frames))
    empty = seq.missing.all(axis=1)
    assert not empty[:10].any() and empty[10:30].all() and not empty[30:].any()
    np.testing.assert_allclose(seq.positions[30:], np.array([_walk(t, 900, 420) for t in range(30, 40)]),
                               atol=1e-6)
    assert seq.empty_summary() == "20 of 40 frames have no person (50.0 %), longest gap 20 frames (10-29)"


def test_import_and_inspect_say_how_many_frames_have_no_person(tmp_path, capsys):
    from usdsprite.cli import main
    frames = {t: [body25(_walk(t, 200, 300))] for t in range(6)}
    frames.update({6: [], 7: [], 8: [body25(_walk(8, 200, 300))]})
    folder = write_frames(tmp_path / "op", frames)
    assert main(["import", "keypoints", str(folder), "--format", "openpose", "-o", str(tmp_path / "t.usda")]) == 0
    out = capsys.readouterr().out
    assert "2 of 9 frames have no person (22.2 %), longest gap 2 frames (6-7)" in out
    assert main(["inspect", str(tmp_path / "t.usda")]) == 0
    assert "people      2 of 9 frames have no person" in capsys.readouterr().out


# --- left and right given the wrong way round for single frames (repair_side_swaps) --------

LEGS = [HUMAN_JOINTS.index(f"{s}_{p}") for s in ("r", "l") for p in ("hip", "knee", "ankle")]
ARMS = [HUMAN_JOINTS.index(f"{s}_{p}") for s in ("r", "l") for p in ("shoulder", "elbow", "wrist")]


def _striding(n, jitter=0.0, seed=0, period=30.0):
    """A figure walking on the spot, seen from the side: legs and arms swing against each
    other (the legs pass each other twice a stride), 2D pixels, with optional jitter."""
    t = np.arange(n)[:, None]
    swing = 0.5 * np.sin(2 * np.pi * t / period)
    out = np.broadcast_to(pose(300, 300, 2.0), (n, 15, 2)).copy()
    for side, sign in (("r", 1), ("l", -1)):
        hip = out[:, HUMAN_JOINTS.index(f"{side}_hip")]
        hip[:, 0] = 300 + 8 * sign  # seen from nearly the side
        knee = hip + 60 * np.hstack([np.sin(sign * swing), np.cos(sign * swing)])
        ankle = knee + 60 * np.hstack([np.sin(sign * swing - 0.3), np.cos(sign * swing - 0.3)])
        out[:, HUMAN_JOINTS.index(f"{side}_knee")] = knee
        out[:, HUMAN_JOINTS.index(f"{side}_ankle")] = ankle
        sh = out[:, HUMAN_JOINTS.index(f"{side}_shoulder")]
        sh[:, 0] = 300
        elbow = sh + 50 * np.hstack([np.sin(-sign * swing), np.cos(-sign * swing)])
        out[:, HUMAN_JOINTS.index(f"{side}_elbow")] = elbow
        out[:, HUMAN_JOINTS.index(f"{side}_wrist")] = elbow + 45 * np.hstack(
            [np.sin(-sign * swing + 0.4), np.cos(-sign * swing + 0.4)])
    return out + np.random.default_rng(seed).normal(0, jitter, out.shape)


def _exchanged(pos, t, joints):
    half = len(joints) // 2
    pos[t, joints] = pos[t, joints[half:] + joints[:half]]


def test_single_frames_with_left_and_right_exchanged_are_put_back():
    from usdsprite.core.keypoints import repair_side_swaps
    clean = _striding(120, jitter=2.0)
    conf = np.random.default_rng(1).uniform(0.4, 0.9, (120, 15))
    noisy, noisy_conf = clean.copy(), conf.copy()
    legs_at, arms_at = [7, 22, 38, 68, 99], [52, 83]  # strides where the limbs are apart
    for t in legs_at:
        _exchanged(noisy, t, LEGS)
        _exchanged(noisy_conf, t, LEGS)
    for t in arms_at:
        _exchanged(noisy, t, ARMS)
        _exchanged(noisy_conf, t, ARMS)
    fixed, (fixed_conf,), repaired = repair_side_swaps(np.arange(1001, 1121), noisy, noisy_conf)
    np.testing.assert_array_equal(fixed, clean)
    np.testing.assert_array_equal(fixed_conf, conf)
    assert repaired["legs"].tolist() == legs_at and repaired["arms"].tolist() == arms_at
    # the input is left as it was
    assert not np.array_equal(noisy, clean)


def test_limbs_passing_each_other_or_moving_fast_are_not_taken_for_a_swap():
    from usdsprite.core.keypoints import repair_side_swaps
    for seed in range(5):  # the legs pass each other 8 times in 120 frames, with 3 px jitter
        walk = _striding(120, jitter=3.0, seed=seed)
        fixed, _, repaired = repair_side_swaps(np.arange(120), walk)
        assert all(len(v) == 0 for v in repaired.values()), (seed, repaired)
        np.testing.assert_array_equal(fixed, walk)
    # a kick: the right leg thrown across the left and back within three frames
    kick = _striding(40, jitter=1.0, period=400.0)
    for t, dx in ((19, 40.0), (20, 80.0), (21, 40.0)):
        kick[t, LEGS[1:3]] += [dx, -dx / 2]
    _, _, repaired = repair_side_swaps(np.arange(40), kick)
    assert len(repaired["legs"]) == 0


def test_a_swap_is_judged_only_between_seen_neighbours():
    from usdsprite.core.keypoints import repair_side_swaps
    walk = _striding(60, jitter=1.0)
    for t in (7, 22, 37):
        _exchanged(walk, t, LEGS)
    walk[21, LEGS[1:3]] = np.nan  # the right knee and ankle unseen just before 22: one pair left
    frames = np.r_[0:37, 38:61]  # the frame at 37 follows a gap in the numbers
    _, _, repaired = repair_side_swaps(frames, walk)
    assert repaired["legs"].tolist() == [7]
    _, _, repaired = repair_side_swaps(np.arange(60), walk)
    assert repaired["legs"].tolist() == [7, 37]


@pytest.mark.shared
def test_the_treadmill_detections_swaps_are_put_back(tmp_path, capsys):
    from usdsprite.cli import main
    from usdsprite.core.keypoints import repair_side_swaps
    from harness import evaluation as ev
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.core.projection import OrbitCamera
    # OpenPose on clip 32 gives both legs the wrong way round at frames 12 and 66 (the knees
    # and ankles jump 150 px and back); clips 27 and 95 have none
    for clip, expected in (("27", []), ("32", [12, 66]), ("95", [])):
        folder = shared_path("video", "treadmill", f"openpose_json_{clip}")
        notes = {}
        seq = import_openpose(folder, fps=23.976, notes=notes)
        raw = import_openpose(folder, fps=23.976, repair_swaps=False)
        assert notes["side_swaps"]["legs"].tolist() == expected and len(notes["side_swaps"]["arms"]) == 0
        changed = np.flatnonzero((np.nan_to_num(seq.positions) != np.nan_to_num(raw.positions)).any(axis=(1, 2)))
        assert (seq.frames[changed]).tolist() == expected
    out, folder = tmp_path / "t.usda", shared_path("video", "treadmill", "openpose_json_32")
    raw = import_openpose(folder, fps=23.976, repair_swaps=False)
    assert main(["import", "keypoints", str(folder), "--fps", "23.976",
                 "--first-frame", "1001", "-o", str(out)]) == 0
    assert "legs at 2 frames (1013, 1067)" in capsys.readouterr().out
    assert main(["import", "keypoints", str(folder), "--fps", "23.976", "--keep-swaps", "-o", str(out)]) == 0
    assert "put back" not in capsys.readouterr().out
    kept, _ = read_skeleton_stage(out)
    np.testing.assert_allclose(kept.positions, raw.positions, atol=0.01)  # the stage keeps 1/256 px
    # no real motion in the shared motion capture is taken for a swap: every clip, three views
    for path in sorted(shared_path("mocap").glob("*/*.bvh")):
        if "pymo" in path.name:
            continue
        pts = ev.joints15(read_bvh(path).resampled(ev.FPS))
        for azimuth in (0, 45, 90):
            px = ev.project(pts, OrbitCamera(azimuth=azimuth, image_size=(1280, 720)), noise_px=3.0,
                            rng=np.random.default_rng(0))
            _, _, repaired = repair_side_swaps(np.arange(len(px)), px)
            assert all(len(v) == 0 for v in repaired.values()), (path.name, azimuth)
