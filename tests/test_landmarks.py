"""Tracking with BlazePose's landmark model: the shipped models, the crop geometry, the fusion
with Lucas-Kanade and keys, the real treadmill clips, the synthetic figure, bad input."""

import hashlib
from dataclasses import replace
import json
import shutil

import cv2
import numpy as np
import pytest

from conftest import MOCAP, shared_path
from usdsprite import errors
from usdsprite.core.skeleton import HUMAN15
from usdsprite.errors import InputError
from usdsprite.formats.usdskel import read_skeleton_stage
from usdsprite.track import TrackSettings, track_footage
from usdsprite.track import landmarks as lm
from usdsprite.track.fuse import fix_sides, track_fused
from usdsprite.track.lk import track

TREADMILL = {"27": "27_Tennage_Hooligan.mp4", "32": "32_SCUBA_Diver.mp4", "95": "95_Collapsing.mp4"}


def test_shipped_models_are_the_published_files():
    listed = json.loads((lm.MODEL_DIR / "MODELS.json").read_text())
    assert "@mediapipe/pose 0.5.1675469404" in listed["source"]
    assert (lm.MODEL_DIR / "LICENSE").read_text().lstrip().startswith("Apache License")
    for name, info in listed["files"].items():
        assert hashlib.sha256((lm.MODEL_DIR / name).read_bytes()).hexdigest() == info["sha256"], name
    assert set(listed["files"]) == {f"pose_landmark_{m}.tflite" for m in lm.MODELS} | {"pose_detection.tflite"}


def test_a_corrupt_model_file_is_refused(tmp_path, monkeypatch):
    broken = tmp_path / "models"
    shutil.copytree(lm.MODEL_DIR, broken)
    data = bytearray((broken / "pose_landmark_lite.tflite").read_bytes())
    data[5000] ^= 0xFF
    (broken / "pose_landmark_lite.tflite").write_bytes(bytes(data))
    monkeypatch.setattr(lm, "MODEL_DIR", broken)
    lm._interpreter.cache_clear()
    with pytest.raises(InputError, match="model file is damaged"):
        lm.LandmarkModel("lite")
    (broken / "pose_landmark_lite.tflite").unlink()
    with pytest.raises(InputError, match="cannot read the model file"):
        lm.LandmarkModel("lite")
    lm._interpreter.cache_clear()
    with pytest.raises(InputError, match="unknown landmark model 'medium'"):
        lm.model_file("medium")


def test_detector_anchors_are_mediapipes():
    a = lm._anchors()
    assert a.shape == (2254, 2)
    assert np.allclose(a[0], [0.5 / 28, 0.5 / 28]) and np.allclose(a[-1], [6.5 / 7, 6.5 / 7])
    assert np.allclose(a[1568], [0.5 / 14, 0.5 / 14])  # 28 x 28 cells x 2 anchors, then stride 16


def test_crop_geometry():
    # a body leaning 30 degrees to the right: the crop turns with it
    centre = np.array([400.0, 300.0])
    up = centre + 100 * np.array([np.sin(np.radians(30)), -np.cos(np.radians(30))])
    crop = lm.crop_from_points(centre, up)
    assert crop.rotation == pytest.approx(np.radians(30)) and crop.side == pytest.approx(250)
    m = crop.matrix(256)
    into = m[:, :2] @ up + m[:, 2]
    assert np.allclose(into, [128, 128 - 100 * 256 / 250])  # up in the image is up in the crop
    pts = np.array([[10.0, 20.0], [200.0, 100.0]])
    assert np.allclose(crop.to_image(pts @ m[:, :2].T + m[:, 2], 256), pts)


def test_side_swaps_are_put_back():
    pose = np.array([[0, -60], [0, -40], [-15, -40], [-20, -20], [-22, 0], [15, -40], [20, -20],
                     [22, 0], [0, 0], [-10, 0], [-10, 30], [-10, 60], [10, 0], [10, 30], [10, 60]], float)
    swapped = pose.copy()
    swapped[[9, 10, 11, 12, 13, 14]] = pose[[12, 13, 14, 9, 10, 11]]
    fixed, n = fix_sides(swapped + 1.0, pose)
    assert n == 1 and np.allclose(fixed, pose + 1.0)
    same, n = fix_sides(pose + 1.0, pose)
    assert n == 0 and np.allclose(same, pose + 1.0)


@pytest.mark.slow
def test_the_model_cannot_make_the_synthetic_figure_worse():
    """The demo's textured figure does not look human to BlazePose: the presence probation
    turns the model off and the flow alone tracks it, as well as Lucas-Kanade alone."""
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.core.rigs import joints15
    from usdsprite.synthetic import render
    pts = joints15(read_bvh(MOCAP / "131_01.bvh").resampled(60))[:300]
    frames, truth, _, _ = render(pts, size=(1920, 1080), azimuth=35.0)
    frames = list(frames)
    fused, stats = track_fused(frames, lambda i: cv2.cvtColor(frames[i], cv2.COLOR_GRAY2BGR),
                               {0: truth[0]}, 0, lm.LandmarkModel("full", 2),
                               TrackSettings(model="blazepose-full"))
    alone = track(frames, {0: truth[0]})
    e_fused = np.median(np.linalg.norm(fused.positions - truth, axis=2))
    e_alone = np.median(np.linalg.norm(alone.positions - truth, axis=2))
    assert e_fused <= 1.0 and e_fused <= e_alone + 0.05
    assert stats["model_share"] < 0.01


# --- the real treadmill clips, against their OpenPose detections -------------------------------

def _detections(clip):
    from usdsprite.importers import import_openpose
    return import_openpose(shared_path("video", "treadmill") / f"openpose_json_{clip}",
                           fps=23.976, image_size=(720, 720)).on(HUMAN15)  # the body the tracker tracks


def _errors(seq, det, lag, skip=()):
    errs = [np.linalg.norm(seq.positions[i + lag] - det.positions[i], axis=1)
            for i in range(det.n_frames) if i + lag < seq.n_frames and i not in skip]
    e = np.concatenate(errs)
    return e[np.isfinite(e)]


def _find_lag(seq, det):
    """The detector's frame offset: the lag at which the tracked joints agree best."""
    return min(range(0, 16), key=lambda lag: np.median(_errors(seq, det, lag)))


def _init(tmp_path, det, i, lag):
    path = tmp_path / f"k{i}.json"
    path.write_text(json.dumps({"frame": i + lag, "joints": {
        n: [float(x), float(y)] for n, (x, y) in zip(HUMAN15.names, det.positions[i])}}))
    return path


def _every_third(video, lag, folder, count=None):
    """Decoded frames lag, lag + 3, ... of a treadmill clip as ``folder/f.####.png``."""
    cap = cv2.VideoCapture(str(shared_path("video", "treadmill") / video))
    i = n = 0
    while count is None or n < count:
        ok, img = cap.read()
        if not ok:
            break
        if i >= lag and (i - lag) % 3 == 0:
            cv2.imwrite(str(folder / f"f.{n:04d}.png"), img)
            n += 1
        i += 1


@pytest.fixture(scope="module")
def lags():
    """Found from a start with no clicks (the detector), so no lag is assumed anywhere."""
    out, results = {}, {}
    for clip, video in TREADMILL.items():
        det = _detections(clip)
        r = track_footage(shared_path("video", "treadmill") / video, None,
                          settings=TrackSettings(model="blazepose-full"))
        out[clip] = _find_lag(r.sequence, det)
        results[clip] = (r, det)
    return out, results


@pytest.mark.shared
@pytest.mark.slow
def test_treadmill_lags_are_found(lags):
    assert lags[0] == {"27": 3, "32": 4, "95": 9}  # the lags the clips were published with


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("clip", sorted(TREADMILL))
def test_treadmill_with_no_clicks_at_all(lags, clip):
    r, det = lags[1][clip]
    e = _errors(r.sequence, det, lags[0][clip])
    assert np.median(e) <= 8.0 and np.percentile(e, 90) <= 20.0, (np.median(e), np.percentile(e, 90))


@pytest.mark.shared
@pytest.mark.slow
def test_the_stage_flags_what_the_tracker_flagged(lags, tmp_path):
    """What `inspect`, `match`'s warning and the report read as flagged (the stage's
    confidence) is what `track` listed: a joint a landmark confirmed is not flagged however
    far its flow's forward-backward check missed (it read as flagged when that miss passed
    3.6 px: 431 joint-frames of clip 27 against the 40 the command listed)."""
    from usdsprite.formats.usdskel import read_skeleton_stage, write_skeleton_stage
    r, _ = lags[1]["27"]
    assert 0 < len(r.flagged) < 0.1 * r.sequence.positions[..., 0].size
    back, _ = read_skeleton_stage(write_skeleton_stage(r.sequence, tmp_path / "s.usda"))
    names = HUMAN15.names
    assert sorted((int(back.frames[i]), names[j]) for i, j in np.argwhere(back.flagged)) == sorted(r.flagged)


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("clip", sorted(TREADMILL))
def test_treadmill_from_the_first_frames_joints_no_keys(lags, clip, tmp_path):
    det, lag = _detections(clip), lags[0][clip]
    video = shared_path("video", "treadmill") / TREADMILL[clip]
    fused = track_footage(video, _init(tmp_path, det, 0, lag)).sequence
    e = _errors(fused, det, lag, skip={0})
    assert np.median(e) <= 8.0 and np.percentile(e, 90) <= 20.0, (np.median(e), np.percentile(e, 90))
    lk = track_footage(video, _init(tmp_path, det, 0, lag), settings=TrackSettings(model="none")).sequence
    assert np.median(_errors(lk, det, lag, skip={0})) > 2 * np.median(e)  # the flow alone loses the legs


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("clip", sorted(TREADMILL))
def test_treadmill_with_one_key_in_the_middle(lags, clip, tmp_path):
    det, lag = _detections(clip), lags[0][clip]
    mid = next(i for i in range(45 - lag, det.n_frames) if not det.missing[i].any())
    video = shared_path("video", "treadmill") / TREADMILL[clip]
    seq = track_footage(video, _init(tmp_path, det, 0, lag),
                        keys=[(None, _init(tmp_path, det, mid, lag))]).sequence
    e = _errors(seq, det, lag, skip={0, mid})
    assert np.median(e) <= 6.0, np.median(e)


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("clip", sorted(TREADMILL))
def test_the_mirrored_look_lowers_the_treadmill_error(lags, clip, tmp_path):
    """Averaging the model's answers on a crop and on its mirror is what brings the one-key
    case under 6 px (clip 95 was at 6.44 with one look); it must lower the error on every clip."""
    det, lag = _detections(clip), lags[0][clip]
    video = shared_path("video", "treadmill") / TREADMILL[clip]
    e = [np.median(_errors(track_footage(video, _init(tmp_path, det, 0, lag),
                                         settings=TrackSettings(mirror=m)).sequence, det, lag, skip={0}))
         for m in (False, True)]
    assert e[1] <= e[0] - 0.3, e


@pytest.mark.shared
def test_the_mirrored_crops_landmarks_are_put_back_in_place():
    """The model on a crop and on the same crop mirrored: the mirrored answer, its x mirrored
    and left and right exchanged (``MIRRORED``), lands on the first answer's landmarks; without
    the exchange the arms and legs land on the other side's."""
    cap = cv2.VideoCapture(str(shared_path("video", "treadmill") / TREADMILL["32"]))
    det = _detections("32")
    model = lm.LandmarkModel("full", 2, mirror=False)
    crop = lm.crop_from_joints(det.positions[0])
    put_back, not_exchanged, centre = [], [], []
    for i in range(40):
        ok, img = cap.read()
        assert ok
        patch = cv2.warpAffine(img, crop.matrix(lm.CROP), (lm.CROP, lm.CROP), flags=cv2.INTER_LINEAR)
        raw = []
        for p in (patch, patch[:, ::-1]):
            x = cv2.cvtColor(np.ascontiguousarray(p), cv2.COLOR_BGR2RGB).astype(np.float32)[None] / 255
            model._it.set_tensor(model._in, x)
            model._it.invoke()
            raw.append(model._it.get_tensor(model._lm).reshape(39, 5)[:33, :2].astype(float))
        a, b = raw
        for perm, out in ((lm.MIRRORED[:33], put_back), (np.arange(33), not_exchanged)):
            back = b[perm].copy()
            back[:, 0] = lm.CROP - back[:, 0]
            out.append(np.median(np.hypot(*(a - back).T)))
        centre.append(np.median(a[:, 0] + b[lm.MIRRORED[:33], 0]))
        crop = model(img, crop).crop
    assert abs(np.median(centre) - lm.CROP) < 0.5  # x mirrors as CROP - x
    assert np.median(put_back) < 3 and np.median(not_exchanged) > 3 * np.median(put_back), (
        np.median(put_back), np.median(not_exchanged))


@pytest.mark.shared
@pytest.mark.slow
def test_treadmill_at_a_third_of_its_frame_rate(lags, tmp_path):
    """Fast motion with ground truth: every 3rd frame of clip 27 (8 frames/s) from the
    detector's first, the detections kept. The flow loses joints within the model's four
    frames of probation; those frames are filtered again with the landmarks once the model
    passes (before: 90th percentile 26.9 px from the first frame's joints, 29.6 with no
    clicks)."""
    lag, det = lags[0]["27"], _detections("27")
    _every_third(TREADMILL["27"], lag, tmp_path)
    truth = det.positions[::3]
    n = min(len(truth), len(list(tmp_path.glob("*.png"))))
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"frame": 0, "joints": {
        name: [float(x), float(y)] for name, (x, y) in zip(HUMAN15.names, truth[0])}}))
    for start in (init, None):
        seq = track_footage(str(tmp_path / "f.####.png"), start, fps=23.976 / 3).sequence
        e = np.linalg.norm(seq.positions[1:n] - truth[1:n], axis=2)
        e = e[np.isfinite(e)]
        assert np.median(e) <= 8.0 and np.percentile(e, 90) <= 20.0, (start, np.median(e), np.percentile(e, 90))


@pytest.mark.shared
@pytest.mark.slow
def test_an_arm_the_flow_loses_behind_the_body_follows_the_model():
    """12 frames/s of fast dribbling: the far arm swings behind the body, its flow window
    follows the background, and BlazePose, which sees it hidden (visibility 0.05-0.3), still
    places it from the rest of the body. The fused joint must follow that guess, not stay
    on the background (it did, 85-160 px off, for 12 frames in a row while landmarks under
    a visibility of 0.3 were dropped)."""
    video = shared_path("video", "single_person") / "single_person_demo.mp4"
    seq = track_footage(video, None).sequence
    model = lm.LandmarkModel("full", 2)
    cap = cv2.VideoCapture(str(video))
    alone, crop = [seq.positions[0]], lm.crop_from_joints(seq.positions[0])
    ok, img = cap.read()
    while True:
        ok, img = cap.read()
        if not ok:
            break
        r = model(img, crop)
        alone.append(r.joints)
        crop = r.crop
    d = np.linalg.norm(seq.positions - np.array(alone), axis=2)
    arm = d[TrackSettings().agreement_frames + 1:, [HUMAN15.index("r_elbow"), HUMAN15.index("r_wrist")]]
    assert (arm > 80).mean() <= 0.1, np.round(arm).astype(int).T.tolist()
    assert np.median(d) < 8


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("clip", ["27", "32"])
def test_a_key_teaches_the_frames_before_it_too(lags, clip, tmp_path):
    """What a key teaches about the model's joints (where the user puts a hip) is used on
    every frame, not only on those the pass reaches after it: the frames between the start
    and the key gain as the frames after it do (they gained 0.1 px when it was not; 0.65-0.77
    with one look of the model a frame; 0.68 and 0.40 with the mirrored look too, which leaves
    less to gain)."""
    det, lag = _detections(clip), lags[0][clip]
    mid = next(i for i in range(45 - lag, det.n_frames) if not det.missing[i].any())
    video = shared_path("video", "treadmill") / TREADMILL[clip]
    init = _init(tmp_path, det, 0, lag)
    plain = track_footage(video, init).sequence
    keyed = track_footage(video, init, keys=[(None, _init(tmp_path, det, mid, lag))]).sequence
    before = set(range(mid, det.n_frames)) | {0}
    gain = np.median(_errors(plain, det, lag, before)) - np.median(_errors(keyed, det, lag, before))
    assert gain >= 0.3, gain


# --- the command line ----------------------------------------------------------------------------

@pytest.mark.shared
def test_footage_shorter_than_the_probation_never_uses_the_model(tmp_path):
    """Four frames (clip 27 at a third of its rate), the start and a key at the ends: the
    model's four frames of probation never finish, so no landmark is used, in the first
    run or in the one after the key taught the bias (which used 20 of the 30 joint-frames
    between them)."""
    det = _detections("27")
    _every_third(TREADMILL["27"], 3, tmp_path, count=4)
    for frame, d in ((0, 0), (3, 9)):
        (tmp_path / f"k{frame}.json").write_text(json.dumps({"frame": frame, "joints": {
            name: [float(x), float(y)] for name, (x, y) in zip(HUMAN15.names, det.positions[d])}}))
    r = track_footage(str(tmp_path / "f.####.png"), tmp_path / "k0.json",
                      keys=[(None, tmp_path / "k3.json")], fps=8)
    assert r.stats["model_share"] == 0.5  # the start and the key, nothing else


@pytest.mark.shared
def test_init_box_chooses_the_person_inside_it(tmp_path, cli):
    """Two people in a 1080p frame: the detector, on the whole frame, finds the one on the
    right (0.97) and scores the one on the left 0.37, under its threshold; a box around the
    left one used to start the right one (the boxes overlapped). It is looked for inside
    the box now; a box around nobody is one line."""
    from usdsprite.formats.usdskel import read_skeleton_stage
    cap = cv2.VideoCapture(str(shared_path("video", "two_people") / "demo_skeleton.mp4"))
    for i in range(4):
        cv2.imwrite(str(tmp_path / f"f.{i:04d}.png"), cap.read()[1])
    for name, box in (("left", (600, 250, 300, 700)), ("right", (900, 150, 350, 850))):
        out = tmp_path / f"{name}.usda"
        code, _, err = cli("track", tmp_path / "f.####.png", "--fps", "24", "-o", out,
                           "--init-box", ",".join(map(str, box)))
        assert code == 0, err
        seq, _ = read_skeleton_stage(out)
        x, y, w, h = box
        head, pelvis = seq.positions[0, HUMAN15.index("head")], seq.positions[0, HUMAN15.index("pelvis")]
        for p in (head, pelvis):
            assert x <= p[0] <= x + w and y <= p[1] <= y + h, (name, p)
    out = tmp_path / "wall.usda"
    code, _, err = cli("track", tmp_path / "f.####.png", "--fps", "24", "-o", out, "--init-box", "1400,100,200,300")
    assert code == 3 and "--init-box 1400,100,200,300: the person detector finds nobody inside it" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.shared
def test_no_mirror_runs_one_look_and_says_so(tmp_path, cli):
    """``--no-mirror`` reaches the model (its joints are the one-look ones, not the default's)
    and the stage records which it was."""
    from pxr import Sdf

    from usdsprite.formats.usdskel import read_skeleton_stage
    cap = cv2.VideoCapture(str(shared_path("video", "two_people") / "demo_skeleton.mp4"))
    for i in range(6):
        cv2.imwrite(str(tmp_path / f"f.{i:04d}.png"), cap.read()[1])
    runs = {}
    for name, flags in (("two", ()), ("one", ("--no-mirror",))):
        out = tmp_path / f"{name}.usda"
        code, _, err = cli("track", tmp_path / "f.####.png", "--fps", "24", "-o", out, *flags)
        assert code == 0, err
        runs[name] = read_skeleton_stage(out)[0].positions
        assert Sdf.Layer.FindOrOpen(str(out)).customLayerData["usdsprite"]["track"]["mirror"] is (name == "two")
    one = track_footage(str(tmp_path / "f.####.png"), None, fps=24, settings=TrackSettings(mirror=False))
    assert np.allclose(runs["one"], one.sequence.positions, atol=1e-3)
    assert np.abs(runs["one"] - runs["two"]).max() > 0.5


def test_bad_model_and_box_are_one_line(tmp_path, cli):
    from test_track import _write_sequence
    img = np.full((120, 160, 3), 90, np.uint8)
    _write_sequence(tmp_path / "plates", [img] * 3)
    out = tmp_path / "src.usda"
    code, _, err = cli("track", tmp_path / "plates" / "plate.####.png", "-o", out, "--init-box", "500,10,40,40")
    assert code == 3 and "--init-box 500,10,40,40 lies outside the 160x120 image" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    code, _, err = cli("track", tmp_path / "plates" / "plate.####.png", "-o", out)
    assert code == 3 and "the person detector finds nobody in the footage" in err
    assert not out.exists()
    code, _, err = cli("track", tmp_path / "plates" / "plate.####.png", "-o", out, "--model", "blazepose-tiny")
    assert code == 2 and "did you mean blazepose-" in err and not out.exists()
    code, _, err = cli("track", tmp_path / "plates" / "plate.####.png", "-o", out, "--model", "none")
    assert code == 2 and "--init FILE" in err


@pytest.mark.shared
def test_with_no_clicks_the_detector_looks_forward_past_black_frames(cli, tmp_path):
    """Footage that opens on black (or before the person enters): the no-click start looks
    forward to the first frame with somebody and says which."""
    video = shared_path("video", "treadmill", "27_Tennage_Hooligan.mp4")
    cap = cv2.VideoCapture(str(video))
    folder = tmp_path / "plates"
    folder.mkdir()
    for i in range(28):
        ok, img = cap.read()
        assert ok
        cv2.imwrite(str(folder / f"p.{i:04d}.png"), np.zeros_like(img) if i < 4 else img)
    code, out, err = cli("track", folder / "p.####.png", "-o", tmp_path / "s.usda")
    assert code == 0, err
    assert "the person detector found nobody before frame 4: tracking starts there" in out, out
    seq, _ = read_skeleton_stage(tmp_path / "s.usda")
    assert seq.n_frames == 28
    for i in range(28):
        cv2.imwrite(str(folder / f"p.{i:04d}.png"), np.zeros((720, 720, 3), np.uint8))
    code, _, err = cli("track", folder / "p.####.png", "-o", tmp_path / "t.usda")
    assert code == errors.EXIT_INPUT and "finds nobody in the footage" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "t.usda").exists()


def _placed_small(tmp_path, size, height, corner):
    """Treadmill clip 27 shrunk to ``height`` pixels and placed at ``corner`` of a grey frame
    of ``size``: a person a quarter of the frame high, far from its centre."""
    cap = cv2.VideoCapture(str(shared_path("video", "treadmill") / TREADMILL["27"]))
    path = tmp_path / f"small_{size[1]}.mp4"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 23.976, size)
    x, y = corner
    while True:
        ok, img = cap.read()
        if not ok:
            break
        canvas = np.full((size[1], size[0], 3), 60, np.uint8)
        canvas[y:y + height, x:x + height] = cv2.resize(img, (height, height), interpolation=cv2.INTER_AREA)
        out.write(canvas)
    out.release()
    return path


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("size", [(1920, 1080), (3840, 2160)])
def test_a_person_a_quarter_of_the_frame_high_is_found_anywhere(lags, size, tmp_path):
    """The whole frame finds nobody; the tiles do, and the track from there is as good as on
    the clip itself (in the clip's own pixels)."""
    from usdsprite.track.landmarks import _detect_in, detect_people
    height = size[1] // 4
    corner = (size[0] - height - 20, size[1] - height - 20)
    video = _placed_small(tmp_path, size, height, corner)
    cap = cv2.VideoCapture(str(video))
    first = cap.read()[1]
    cap.release()
    assert _detect_in(first) == []  # the detector's one look at the whole frame finds nobody
    found = detect_people(first)
    assert len(found) == 1
    cx, cy = found[0].box[0] + found[0].box[2] / 2, found[0].box[1] + found[0].box[3] / 2
    assert corner[0] <= cx <= corner[0] + height and corner[1] <= cy <= corner[1] + height
    seq = track_footage(video, None).sequence
    back = (seq.positions - np.asarray(corner)) * (720 / height)  # in the clip's own pixels
    det = _detections("27")
    e = _errors(replace(seq, positions=back), det, lags[0]["27"])
    assert np.median(e) <= 8.0 and np.percentile(e, 90) <= 20.0, (np.median(e), np.percentile(e, 90))


@pytest.mark.shared
def test_everyone_on_the_first_frame_is_found_and_nobody_twice():
    """The whole frame and the tiles together: the two people of the shared clip (one of them
    small), one person on every other clip (a tile's look at a hand is not somebody else)."""
    from usdsprite.track.landmarks import detect_people
    counts = {}
    for path in sorted(shared_path("video").glob("*/*.mp4")):
        cap = cv2.VideoCapture(str(path))
        img = cap.read()[1]
        cap.release()
        counts[path.name] = len(detect_people(img, everyone=True))
    assert counts.pop("demo_skeleton.mp4") == 2 and set(counts.values()) == {1}, counts


@pytest.mark.shared
@pytest.mark.slow
def test_several_people_are_said_with_how_to_choose(cli, tmp_path):
    video = shared_path("video", "two_people") / "demo_skeleton.mp4"
    code, out, err = cli("track", video, "-o", tmp_path / "s.usda")
    assert code == 0, err
    line = [x for x in out.splitlines() if "people on frame" in x]
    assert len(line) == 1 and "found 2 people on frame 0" in line[0] and "--init-box" in line[0], out
    box = line[0].split("e.g. --init-box ")[1].split(")")[0]
    code, out, err = cli("track", video, "-o", tmp_path / "other.usda", "--init-box", box)
    assert code == 0 and "people on frame" not in out, err
