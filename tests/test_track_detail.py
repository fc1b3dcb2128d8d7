"""Tracking the feet and the hands (``track --detail``): the detail's own steps, its landmarks,
the body left as it is, on constructed footage with known feet and on the real treadmill clips."""

import json

import cv2
import numpy as np
import pytest

from conftest import MOCAP, shared_path
from usdsprite.core.skeleton import HUMAN15, human_topology
from usdsprite.errors import InputError
from usdsprite.track import TrackSettings, read_joints, track_footage
from usdsprite.track.fuse import JointBias, fix_sides
from usdsprite.track.lk import BODY, _steps
from usdsprite.track.landmarks import Crop, Landmarks

FEET = human_topology("body+feet")
FULL = human_topology("body+feet+hands")


def _joints_json(path, frame, pos, topology=FEET):
    path.write_text(json.dumps({"frame": frame, "joints": {
        n: [float(x), float(y)] for n, (x, y) in zip(topology.names, pos) if np.isfinite(x)}}))
    return path


def _standing(scale=1.0):
    """15 joints of a figure standing at (400, 300), shins 90 px, plus its four foot points."""
    body = np.array([[400, 100], [400, 150], [370, 150], [360, 200], [355, 250], [430, 150],
                     [440, 200], [445, 250], [400, 300], [380, 300], [380, 400], [380, 490],
                     [420, 300], [420, 400], [420, 490]], float)
    feet = np.array([[370, 522], [410, 526], [410, 522], [450, 526]], float)
    return np.vstack([body, feet]) * scale


def _textured(seed, h=700, w=800):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (h // 4, w // 4)).astype(np.float32)
    return cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 255).astype(np.uint8)


def test_a_toe_on_a_moving_belt_goes_with_its_ankle():
    """The image moves 4 px right, but below y = 508 (the belt) it moves 15 px left: the
    toes' and heels' own flow follows the belt, far from their ankles' motion, so each is
    carried where its ankle went and the step is suspect. The body's steps are those of the
    body tracked alone."""
    a = _textured(1)
    m = np.float32([[1, 0, 4], [0, 1, 0]])
    b = cv2.warpAffine(a, m, (a.shape[1], a.shape[0]), borderMode=cv2.BORDER_REFLECT)
    belt = cv2.warpAffine(a, np.float32([[1, 0, -15], [0, 1, 0]]), (a.shape[1], a.shape[0]),
                          borderMode=cv2.BORDER_REFLECT)
    b[508:] = belt[508:]
    x = _standing()
    settings = TrackSettings()
    scale = np.full(4, 100.0)
    nxt, fb, bad = _steps(a, b, x, settings, scale)
    body, fb_body, bad_body = _steps(a, b, x[:BODY], settings, scale)
    assert np.array_equal(nxt[:BODY], body) and np.array_equal(fb[:BODY], fb_body)
    assert np.array_equal(bad[:BODY], bad_body)
    parents = [FEET.parents[j] for j in range(BODY, FEET.n_joints)]
    np.testing.assert_allclose(nxt[BODY:] - x[BODY:], nxt[parents] - x[parents], atol=1e-9)
    assert bad[BODY:].all()
    np.testing.assert_array_equal(fb[BODY:], fb[parents])  # the step taken is the ankle's
    np.testing.assert_allclose(nxt[11] - x[11], [4, 0], atol=0.3)  # the ankles: the image's motion
    # with no belt the feet follow their own flow, and it is trusted
    nxt, _, bad = _steps(a, cv2.warpAffine(a, m, (a.shape[1], a.shape[0]),
                                           borderMode=cv2.BORDER_REFLECT), x, settings, scale)
    np.testing.assert_allclose(nxt[BODY:] - x[BODY:], np.tile([4, 0], (4, 1)), atol=0.3)
    assert not bad[BODY:].any()


def test_a_foot_farther_than_any_foot_is_long_is_suspect():
    """A toe whose flow holds but which lies farther from its ankle than 0.75 of a shin."""
    a = _textured(2)
    m = np.float32([[1, 0, 3], [0, 1, 2]])
    b = cv2.warpAffine(a, m, (a.shape[1], a.shape[0]), borderMode=cv2.BORDER_REFLECT)
    x = _standing()
    x[16] = x[11] + [90, 0]  # r_toe 90 px from r_ankle
    nxt, _, bad = _steps(a, b, x, TrackSettings(), np.full(4, 100.0))
    assert bad[16] and not bad[15]
    nxt, _, bad = _steps(a, b, x, TrackSettings(), np.full(4, 130.0))
    assert not bad[16]


def test_side_swaps_move_the_feet_and_hands_with_their_limbs():
    x = np.vstack([_standing(), [[350, 260], [360, 255], [450, 260], [440, 255]]])
    swapped = x.copy()
    for r, l in (((2, 3, 4, 19, 20), (5, 6, 7, 21, 22)), ((9, 10, 11, 15, 16), (12, 13, 14, 17, 18))):
        swapped[list(r)], swapped[list(l)] = x[list(l)], x[list(r)]
    fixed, swaps = fix_sides(swapped, x)
    assert swaps == 2
    np.testing.assert_array_equal(fixed, x)
    # the decision is the body's: the same for the 15 joints alone
    body, body_swaps = fix_sides(swapped[:BODY], x[:BODY])
    np.testing.assert_array_equal(body, fixed[:BODY])
    assert body_swaps == swaps


def test_a_key_without_feet_teaches_the_feet_nothing():
    """The body's correction is what a 15-joint key teaches; a foot is moved only by keys
    that gave it."""
    crop = Crop(np.array([400.0, 300.0]), 600.0, 0.1)
    model = _standing() + np.array([3.0, -2.0])
    lm = Landmarks(model, np.ones(19), 1.0, crop)
    lm15 = Landmarks(model[:BODY], np.ones(BODY), 1.0, crop)
    key = _standing()
    no_feet = key.copy()
    no_feet[BODY:] = np.nan
    bias, bias15 = JointBias(FEET.n_joints), JointBias(BODY)
    bias.learn(lm, no_feet, crop)
    bias15.learn(lm15, key[:BODY], crop)
    out = bias.correct(model, crop)
    np.testing.assert_array_equal(out[:BODY], bias15.correct(model[:BODY], crop))
    np.testing.assert_array_equal(out[BODY:], model[BODY:])
    bias.learn(lm, key, crop)  # now with the feet: half way there (one key, shrunk)
    np.testing.assert_allclose(bias.correct(model, crop)[BODY:], model[BODY:] - [1.5, -1.0], atol=1e-9)


def test_init_files_at_a_level(tmp_path):
    """The body is required, a detail joint may be left for the model; a level's joints
    above the one tracked are not read."""
    pos = _standing()
    path = _joints_json(tmp_path / "feet.json", 7, pos)
    frame, got = read_joints(path, FEET)
    assert frame == 7
    np.testing.assert_array_equal(got, pos)
    _, body = read_joints(path)  # tracking the body: the feet are not read
    np.testing.assert_array_equal(body, pos[:BODY])
    _, full = read_joints(path, FULL)
    assert np.isnan(full[BODY + 4:]).all() and np.isfinite(full[:BODY + 4]).all()
    del_body = json.loads(path.read_text())
    del del_body["joints"]["l_knee"]
    (tmp_path / "nobody.json").write_text(json.dumps(del_body))
    with pytest.raises(InputError, match="joints missing: l_knee"):
        read_joints(tmp_path / "nobody.json", FEET)
    # an OpenPose BODY_25 file gives its big toes and heels
    op = shared_path("video", "treadmill", "openpose_json_32", "000.json")
    _, got = read_joints(op, FEET)
    assert np.isfinite(got).all()
    assert np.hypot(*(got[FEET.index("r_toe")] - got[FEET.index("r_ankle")])) < 80


@pytest.fixture(scope="module")
def walking_feet(tmp_path_factory):
    """A rendered walker (CMU 131_01 through its joint map: toes from the rig, drawn twice
    as long so a foot is more than the ankle's disk; heels made behind the ankles) at
    960x540, 48 frames as PNGs, and its true joints."""
    from usdsprite.core.rigs import joints15
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.synthetic import render, write_png_sequence
    pts = joints15(read_bvh(MOCAP / "131_01.bvh").resampled(60), topology=FEET)[:48]
    for heel, toe, ankle in ((15, 16, 11), (17, 18, 14)):
        assert np.isfinite(pts[:, toe]).all() and np.isnan(pts[:, heel]).all()
        foot = pts[:, toe] - pts[:, ankle]
        pts[:, toe], pts[:, heel] = pts[:, ankle] + 2 * foot, pts[:, ankle] - foot
    frames, truth, covered, _ = render(pts, size=(960, 540), azimuth=35.0, topology=FEET)
    folder = tmp_path_factory.mktemp("walker")
    pattern = write_png_sequence(frames, folder / "plates", first=1001)
    return pattern, truth, covered, folder


def test_feet_tracked_on_a_constructed_walker(walking_feet, cli):
    """By the flow (the landmark model does not read a drawn figure) from the first frame's
    joints with the feet: the feet stay on the true feet, the body is exactly the body
    tracked alone, the stage is at body+feet and says so."""
    pattern, truth, covered, folder = walking_feet
    init = _joints_json(folder / "init.json", 1001, truth[0])
    feet = track_footage(pattern, init, settings=TrackSettings(model="none", detail="body+feet"))
    body = track_footage(pattern, init, settings=TrackSettings(model="none"))
    assert feet.sequence.topology == FEET
    np.testing.assert_array_equal(feet.sequence.positions[:, :BODY], body.sequence.positions)
    err = np.linalg.norm(feet.sequence.positions - truth, axis=2)
    seen = [j for j in range(BODY, FEET.n_joints) if covered[:, j].mean() < 0.1]
    assert len(seen) >= 2  # the feet the figure does not hide behind a limb
    for j in seen:
        assert np.median(err[:, j]) <= 6 and np.percentile(err[:, j], 90) <= 8, (FEET.names[j], err[:, j])
    out = folder / "feet.usda"
    code, stdout, err_text = cli("track", pattern, "--init", init, "--detail", "body+feet", "--model", "none",
                                 "--occluded", "l_toe:1010-1014", "-o", out)
    assert code == 0, err_text
    code, text, _ = cli("inspect", out)
    assert code == 0 and "level body+feet" in text
    from usdsprite.formats.usdskel import read_skeleton_stage
    seq, _ = read_skeleton_stage(out)
    toe = seq.topology.index("l_toe")
    assert not seq.visible[9:14, toe].any() and seq.visible[9:14, toe - 1].all()


def test_feet_not_given_start_from_the_model_or_are_refused(walking_feet, cli):
    """A body-only init: with the model its landmarks start the feet; with the flow alone
    one line naming the joints, exit 3 (bad input), nothing written (a stage already there
    kept)."""
    pattern, truth, covered, folder = walking_feet
    init = _joints_json(folder / "body.json", 1001, truth[0], HUMAN15)
    out = folder / "kept.usda"
    out.write_text("#usda 1.0\n")
    code, _, err = cli("track", pattern, "--init", init, "--detail", "body+feet", "--model", "none",
                       "-o", out)
    assert code == 3 and len(err.strip().splitlines()) == 1
    assert "frame 1001: r_heel, r_toe, l_heel, l_toe not given" in err
    assert out.read_text() == "#usda 1.0\n"
    code, _, err = cli("track", pattern, "--init", init, "--detail", "feet", "-o", out)
    assert code == 2 and "invalid choice" in err
    result = track_footage(pattern, init, settings=TrackSettings(detail="body+feet"))
    assert np.isfinite(result.sequence.positions).all()
    assert result.sequence.topology == FEET


@pytest.mark.slow
def test_treadmill_feet_against_openpose(tmp_path):
    """Clip 32 from the first detection's joints with its feet, no key: heels and big toes
    within the issue's goals of OpenPose's, the body the body tracked alone to the bit."""
    from usdsprite.importers import import_openpose
    root = shared_path("video", "treadmill")
    lag = 4
    det = import_openpose(root / "openpose_json_32", fps=23.976, image_size=(720, 720)).on(FEET)
    init = _joints_json(tmp_path / "init.json", lag, det.positions[0])
    video = root / "32_SCUBA_Diver.mp4"
    feet = track_footage(video, init, settings=TrackSettings(detail="body+feet")).sequence.positions
    body = track_footage(video, init).sequence.positions
    np.testing.assert_array_equal(feet[:, :BODY], body)
    for names in (("r_heel", "l_heel"), ("r_toe", "l_toe")):
        j = [FEET.index(n) for n in names]
        e = np.concatenate([np.linalg.norm(feet[i + lag, j] - det.positions[i, j], axis=1)
                            for i in range(1, det.n_frames) if i + lag < len(feet)])
        e = e[np.isfinite(e)]
        assert np.median(e) <= 8 and np.percentile(e, 90) <= 20, (names, np.median(e), np.percentile(e, 90))


@pytest.mark.slow
def test_treadmill_feet_with_a_key_of_the_body(tmp_path):
    """Clip 27 with a body-only key in the middle (the feet there come from the model, and
    both passes run again with what the key taught): the body is the body tracked alone with
    the same key, the feet stay near OpenPose's."""
    from usdsprite.importers import import_openpose
    root = shared_path("video", "treadmill")
    lag = 3
    det = import_openpose(root / "openpose_json_27", fps=23.976, image_size=(720, 720)).on(FEET)
    init = _joints_json(tmp_path / "init.json", lag, det.positions[0])
    mid = next(i for i in range(45, det.n_frames) if not det.missing[i, :BODY].any())
    key = _joints_json(tmp_path / "key.json", mid + lag, det.positions[mid, :BODY], HUMAN15)
    video = root / "27_Tennage_Hooligan.mp4"
    feet = track_footage(video, init, keys=[(None, key)],
                         settings=TrackSettings(detail="body+feet")).sequence
    body = track_footage(video, init, keys=[(None, key)]).sequence
    np.testing.assert_array_equal(feet.positions[:, :BODY], body.positions)
    assert feet.confidence[mid + lag, BODY:].max() < 1  # the feet at the key are the tracker's
    e = np.concatenate([np.linalg.norm(feet.positions[i + lag, BODY:] - det.positions[i, BODY:], axis=1)
                        for i in range(1, det.n_frames) if i + lag < feet.n_frames])
    e = e[np.isfinite(e)]
    assert np.median(e) <= 10 and np.percentile(e, 90) <= 22, (np.median(e), np.percentile(e, 90))


@pytest.mark.slow
def test_treadmill_hands_stay_on_their_arms(tmp_path):
    """At body+feet+hands on clip 27 the far hand is hidden behind the body for stretches
    (BlazePose's guesses at it wander): every tracked index and thumb tip stays within a
    forearm of its wrist on every frame, and the body is the body tracked alone."""
    from usdsprite.importers import import_openpose
    root = shared_path("video", "treadmill")
    det = import_openpose(root / "openpose_json_27", fps=23.976, image_size=(720, 720)).on(FEET)
    init = _joints_json(tmp_path / "init.json", 3, det.positions[0])
    video = root / "27_Tennage_Hooligan.mp4"
    seq = track_footage(video, init, settings=TrackSettings(detail="body+feet+hands")).sequence
    assert seq.topology == FULL
    p = seq.positions
    np.testing.assert_array_equal(p[:, :BODY], track_footage(video, init).sequence.positions)
    for side in "rl":
        wrist, elbow = FULL.index(f"{side}_wrist"), FULL.index(f"{side}_elbow")
        forearm = np.median(np.hypot(*(p[:, wrist] - p[:, elbow]).T))
        for tip in ("index", "thumb"):
            d = np.hypot(*(p[:, FULL.index(f"{side}_{tip}")] - p[:, wrist]).T)
            assert d.max() <= forearm, (side, tip, d.max(), forearm)
