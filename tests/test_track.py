"""Tracking: synthetic footage with known joints, the real treadmill clips, footage reading, bad input."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import MOCAP, shared_path
from usdsprite import errors
from usdsprite.core.skeleton import HUMAN15
from usdsprite.errors import InputError
from usdsprite.formats.usdskel import read_skeleton_stage
from usdsprite.synthetic import render
from usdsprite.track import parse_occlusion, track_footage
from usdsprite.track.lk import TrackSettings, fill_occlusion, track

TREADMILL = {"27": ("27_Tennage_Hooligan.mp4", 3), "32": ("32_SCUBA_Diver.mp4", 4),
             "95": ("95_Collapsing.mp4", 9)}


@pytest.fixture(scope="module")
def synthetic():
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.core.rigs import joints15
    pts = joints15(read_bvh(MOCAP / "131_01.bvh").resampled(60))[:300]
    return render(pts, size=(1920, 1080), azimuth=35.0)


def _events(covered):
    """(joint, first, last) of every stretch where something covers a joint."""
    out = []
    for j in range(covered.shape[1]):
        t = 0
        while t < len(covered):
            if covered[t, j]:
                u = t
                while u + 1 < len(covered) and covered[u + 1, j]:
                    u += 1
                out.append((j, t, u))
                t = u + 1
            else:
                t += 1
    return out


@pytest.mark.slow
def test_synthetic_1080p_figure(synthetic):
    frames, truth, covered, _ = synthetic
    assert frames.shape == (300, 1080, 1920)
    tracks = track(list(frames), {0: truth[0]})
    err = np.linalg.norm(tracks.positions - truth, axis=2)
    assert np.median(err) <= 1.5
    # the forward-backward and window checks flag limbs passing in front of joints
    events = _events(covered)
    assert len(events) >= 10
    hit = sum(tracks.flagged[max(0, a - 2):b + 3, j].any() for j, a, b in events)
    assert hit >= 0.6 * len(events)
    assert tracks.flagged[covered].mean() >= 2.5 * tracks.flagged[~covered].mean()


@pytest.mark.slow
def test_synthetic_keys_fix_drift_on_both_sides(synthetic):
    frames, truth, _, _ = synthetic
    alone = track(list(frames), {0: truth[0]})
    keyed = track(list(frames), {0: truth[0], 150: truth[150], 299: truth[299]})
    e_alone = np.linalg.norm(alone.positions - truth, axis=2)
    e_keyed = np.linalg.norm(keyed.positions - truth, axis=2)
    assert np.percentile(e_keyed, 90) < 0.5 * np.percentile(e_alone, 90)
    assert np.median(e_keyed[100:150]) <= np.median(e_alone[100:150]) + 0.1  # before the key too


def test_translation_is_tracked_to_a_tenth_of_a_pixel():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (400, 600)).astype(np.float32), (5, 5), 1.5)
    frames, truth = [], []
    for t in range(20):
        shift = np.array([1.7 * t, 0.6 * t])
        M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
        frames.append(np.clip(cv2.warpAffine(tex, M, (600, 400)), 0, 255).astype(np.uint8))
        truth.append(np.array([[200.0, 150.0], [300.0, 200.0]]) + shift)
    truth = np.array(truth)
    tr = track(frames, {0: truth[0]})
    assert np.abs(tr.positions - truth).max() < 0.1
    back = track(frames, {19: truth[19]})  # tracked backwards from the last frame
    assert np.abs(back.positions - truth).max() < 0.1


def test_occlusions_are_interpolated_from_both_sides():
    t = np.arange(40, dtype=float)
    pos = np.zeros((40, 1, 2))
    pos[:, 0, 0] = 0.05 * t ** 2
    pos[:, 0, 1] = 3 * t
    blocked = np.zeros((40, 1), bool)
    blocked[15:25] = True
    bad = pos.copy()
    bad[15:25] = 999.0
    filled = fill_occlusion(bad, 0, 15, 24, 6, blocked)
    np.testing.assert_allclose(filled, pos[15:25, 0], atol=1e-6)  # a quadratic is exact


def test_occlusion_spec():
    assert parse_occlusion("l_wrist:120-135") == ([HUMAN15.index("l_wrist")], 120, 135)
    assert parse_occlusion("7-9") == (list(range(15)), 7, 9)
    with pytest.raises(InputError, match="unknown joint 'tail'"):
        parse_occlusion("tail:1-4")
    with pytest.raises(InputError, match="ends before it starts"):
        parse_occlusion("l_wrist:9-4")


def _write_sequence(folder, frames, pattern="plate.{:04d}.png", first=1001):
    folder.mkdir(exist_ok=True)
    for i, img in enumerate(frames):
        cv2.imwrite(str(folder / pattern.format(first + i)), img)


def _joints_json(path, frame, pos):
    path.write_text(json.dumps({"frame": frame, "joints": {n: [float(x), float(y)]
                                                          for n, (x, y) in zip(HUMAN15.names, pos)}}))
    return path


@pytest.mark.parametrize("pattern", ["plate.####.png", "plate.%04d.png", "plate.$F4.png"])
def test_image_sequence_patterns_keep_their_numbers(synthetic, tmp_path, cli, pattern):
    frames, truth, _, _ = synthetic
    small = [cv2.resize(f, (960, 540)) for f in frames[:12]]
    _write_sequence(tmp_path / "plates", small)
    init = _joints_json(tmp_path / "init.json", 1001, truth[0] / 2)
    code, out, err = cli("track", tmp_path / "plates" / pattern, "--init", init, "-o", tmp_path / "src.usda")
    assert code == 0, err
    seq, footage = read_skeleton_stage(tmp_path / "src.usda")
    assert list(seq.frames) == list(range(1001, 1013))
    assert footage.frame_range == (1001, 1012) and footage.resolution == (960, 540)
    assert footage.path.endswith(pattern)
    assert np.median(np.linalg.norm(seq.positions - truth[:12] / 2, axis=2)) < 1.0


def test_video_numbering_and_keys(synthetic, tmp_path, cli):
    frames, truth, _, _ = synthetic
    path = tmp_path / "clip.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (960, 540), False)
    for f in frames[:30]:
        vw.write(cv2.resize(f, (960, 540)))
    vw.release()
    init = _joints_json(tmp_path / "init.json", 100, truth[0] / 2)
    key = _joints_json(tmp_path / "key.json", None, truth[20] / 2)
    code, out, err = cli("track", path, "--init", init, "--first-frame", "100", "--key",
                         f"120={key}", "--occluded", "l_wrist:110-112", "-o", tmp_path / "src.usda")
    assert code == 0, err
    seq, footage = read_skeleton_stage(tmp_path / "src.usda")
    assert list(seq.frames[[0, -1]]) == [100, 129] and seq.fps == 25
    np.testing.assert_allclose(seq.positions[20], truth[20] / 2, atol=1 / 256)
    lw = HUMAN15.index("l_wrist")
    assert not seq.visible[10:13, lw].any() and seq.visible[13, lw]
    assert (seq.confidence[10:13, lw] == pytest.approx(0.3))


@pytest.mark.shared
@pytest.mark.parametrize("clip", sorted(TREADMILL))
def test_treadmill_against_the_detector(clip, tmp_path):
    """Initialised from the first detection and given a key every 8 frames (the walker's arms
    and legs cross every step), the tracked joints agree with OpenPose."""
    from usdsprite.importers import import_openpose
    video, lag = TREADMILL[clip]
    root = shared_path("video", "treadmill")
    det = import_openpose(root / f"openpose_json_{clip}", fps=23.976, image_size=(720, 720)).on(HUMAN15)
    keys = []
    for i in range(8, 90 - lag, 8):
        if not det.missing[i].any():
            keys.append((None, _joints_json(tmp_path / f"k{i}.json", i + lag, det.positions[i])))
    result = track_footage(root / video, root / f"openpose_json_{clip}" / "000.json", keys=keys,
                           init_frame=lag, settings=TrackSettings(window=31))
    seq = result.sequence
    assert seq.n_frames == 90
    key_frames = {lag} | {int(json.loads(p.read_text())["frame"]) for _, p in keys}
    errs = [np.linalg.norm(seq.positions[f + lag] - det.positions[i], axis=1)
            for i, f in enumerate(det.frames) if f + lag < 90 and f + lag not in key_frames]
    assert np.nanmedian(np.array(errs)) <= 10.0


def _garbage_video(tmp_path):
    path = tmp_path / "bad.mp4"
    path.write_bytes(b"\0" * 5000)
    return path


@pytest.mark.parametrize("make, message", [
    (lambda tp: (tp / "none.mp4", None), "does not exist"),
    (lambda tp: (_garbage_video(tp), None), "cannot open the video|no decodable"),
    (lambda tp: (tp / "plates" / "plate.####.png", "gap"), "gaps: frames 1003"),
    (lambda tp: (tp / "plates" / "plate.####.png", "outside"), "lies outside the 960x540 image"),
    (lambda tp: (tp / "plates" / "plate.####.png", "unknown"), "unknown joint 'tail'"),
    (lambda tp: (tp / "plates" / "plate.####.png", "keyframe"), "frame 5000 is outside the footage"),
])
def test_bad_footage_and_init(synthetic, tmp_path, cli, make, message):
    frames, truth, _, _ = synthetic
    _write_sequence(tmp_path / "plates", [cv2.resize(f, (960, 540)) for f in frames[:6]])
    footage, case = make(tmp_path)
    init = _joints_json(tmp_path / "init.json", 1001, truth[0] / 2)
    argv = ["track", footage, "--init", init, "-o", tmp_path / "out.usda"]
    if case == "gap":
        (tmp_path / "plates" / "plate.1003.png").unlink()
    elif case == "outside":
        _joints_json(init, 1001, truth[0] / 2 + [2000, 0])
    elif case == "unknown":
        doc = json.loads(init.read_text())
        doc["joints"]["tail"] = [1, 1]
        init.write_text(json.dumps(doc))
    elif case == "keyframe":
        argv += ["--key", f"5000={init}"]
    code, _, err = cli(*argv)
    assert code == errors.EXIT_INPUT, err
    assert len(err.strip().splitlines()) == 1 and __import__("re").search(message, err), err
    assert not (tmp_path / "out.usda").exists()


def test_mattes_follow_the_figure(synthetic, tmp_path, cli):
    frames, truth, _, masks = synthetic
    small = [cv2.cvtColor(cv2.resize(f, (960, 540)), cv2.COLOR_GRAY2BGR) for f in frames[:8]]
    _write_sequence(tmp_path / "plates", small)
    init = _joints_json(tmp_path / "init.json", 1001, truth[0] / 2)
    code, out, err = cli("track", tmp_path / "plates" / "plate.####.png", "--init", init,
                         "--matte", tmp_path / "mattes", "-o", tmp_path / "src.usda")
    assert code == 0, err
    _, footage = read_skeleton_stage(tmp_path / "src.usda")
    assert footage.matte_path.endswith("matte.####.png")
    ious = []
    for i in range(8):
        got = cv2.imread(str(tmp_path / "mattes" / f"matte.{1001 + i:04d}.png"), cv2.IMREAD_GRAYSCALE) > 127
        want = cv2.resize(masks[i].astype(np.uint8), (960, 540), interpolation=cv2.INTER_NEAREST) > 0
        ious.append((got & want).sum() / (got | want).sum())
    assert np.median(ious) >= 0.7, ious


def test_matte_iou_is_reported(synthetic, tmp_path):
    """The IoU of GrabCut's matte against the rendered figure, frame by frame (for the log)."""
    from usdsprite.track.matte import matte
    frames, truth, _, masks = synthetic
    ious = []
    for i in range(0, 300, 60):
        img = cv2.cvtColor(frames[i], cv2.COLOR_GRAY2BGR)
        got = matte(img, truth[i], HUMAN15, 40.0) > 0
        ious.append((got & masks[i]).sum() / (got | masks[i]).sum())
    print("matte IoU", np.round(ious, 3))
    assert min(ious) >= 0.6


@pytest.mark.shared
def test_truncated_video_is_one_line(tmp_path, cli):
    src = shared_path("video", "treadmill", "27_Tennage_Hooligan.mp4")
    cut = tmp_path / "cut.mp4"
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    init = shared_path("video", "treadmill", "openpose_json_27", "000.json")
    import subprocess
    import sys
    exe = Path(sys.executable).with_name("usdsprite")  # a real process: FFmpeg writes to fd 2
    run = subprocess.run([str(exe), "track", str(cut), "--init", str(init), "--init-frame", "3",
                          "-o", str(tmp_path / "o.usda")], capture_output=True, text=True)
    assert run.returncode == errors.EXIT_INPUT, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and "cut.mp4" in run.stderr, run.stderr
    assert not (tmp_path / "o.usda").exists()


def test_init_from_a_skeleton_stage(synthetic, tmp_path, cli):
    from usdsprite.core.skeleton import SkeletonSequence
    from usdsprite.formats.usdskel import write_skeleton_stage
    frames, truth, _, _ = synthetic
    _write_sequence(tmp_path / "plates", [cv2.resize(f, (960, 540)) for f in frames[:6]])
    seq = SkeletonSequence(HUMAN15, [1003], truth[2:3] / 2, np.ones((1, 15)), np.ones((1, 15), bool),
                           24, (960, 540))
    write_skeleton_stage(seq, tmp_path / "init.usda")
    code, out, err = cli("track", tmp_path / "plates" / "plate.####.png", "--init", tmp_path / "init.usda",
                         "-o", tmp_path / "src.usda")
    assert code == 0, err
    got, _ = read_skeleton_stage(tmp_path / "src.usda")
    np.testing.assert_allclose(got.positions[2], truth[2] / 2, atol=1 / 256)
    assert np.median(np.linalg.norm(got.positions - truth[:6] / 2, axis=2)) < 1.0


def test_footage_too_large_for_memory_is_refused_before_decoding(tmp_path, cli, monkeypatch):
    """What tracking holds does not grow with the footage (frames are streamed): footage
    whose frames would not fit is one line naming the figure and the footage, exit 3, no
    output, and a stage already there is left as it was."""
    from dataclasses import replace

    from usdsprite.formats import media as footage_io
    from usdsprite.track import memory_needed
    img = np.full((1080, 1920, 3), 90, np.uint8)
    _write_sequence(tmp_path / "plates", [img] * 3)
    pattern = tmp_path / "plates" / "plate.####.png"
    init = _joints_json(tmp_path / "init.json", 1001, np.tile([[900.0, 500.0]], (15, 1)))
    foot = footage_io.open_footage(str(pattern))
    one = 1920 * 1080
    assert memory_needed(foot, False) == 3 * one + 3 * 15 * 8 * 12
    assert memory_needed(foot, True) == 3 * 4 * one + 3 * 15 * 8 * 12 + (300 << 20)
    long = [replace(foot, frames=list(range(n))) for n in (1000, 20000)]
    for model in (False, True):
        short_need, long_need = (memory_needed(f, model) for f in long)
        assert long_need <= 1.1 * short_need and long_need < 1.5 * (1 << 30)
        k4 = replace(long[1], size=(3840, 2160))
        assert memory_needed(k4, model) < 3 * (1 << 30)
    out = tmp_path / "src.usda"
    out.write_text("#usda 1.0\n")
    decoded = []
    monkeypatch.setattr(footage_io, "grey_frames", lambda *a, **k: decoded.append(1) or iter(()))
    code, _, err = cli("track", pattern, "--init", init, "--model", "none", "-o", out, "--max-memory", "4M")
    assert code == 3, err
    assert "tracking 3 frames of 1920x1080 needs about 6 MiB, more than the 4 MiB --max-memory" in err
    assert str(pattern) in err and len(err.strip().splitlines()) == 1
    assert out.read_text() == "#usda 1.0\n" and not decoded
    monkeypatch.setenv("USDSPRITE_MAX_MEMORY", "200M")  # with the model: its frames and itself
    code, _, err = cli("track", pattern, "-o", out)
    assert code == 3 and "needs about 324 MiB, more than the 200 MiB --max-memory" in err, err


def test_the_model_path_decodes_a_frame_only_when_it_is_asked_for(tmp_path, monkeypatch):
    """With the landmark model the decoder does not run beside it: a frame is decoded when
    the tracker asks for it (``on_demand``); without, it runs ahead, never more than
    ``ahead`` frames."""
    import time

    from usdsprite import track as track_mod
    from usdsprite.formats import media as footage_io
    frames = [np.full((64, 96, 3), 10 * i, np.uint8) for i in range(12)]
    _write_sequence(tmp_path / "plates", frames)
    foot = footage_io.open_footage(str(tmp_path / "plates" / "plate.####.png"))

    def decoded_after_asking_for(n, **kw):
        dec = footage_io.StreamedFrames(foot, colour=True, **kw)
        for i in range(n):
            assert dec.colour(i).mean() == pytest.approx(10 * i)
        time.sleep(0.3)  # room for a decoder running ahead
        have = dec.decoded
        dec.join()
        return have

    assert decoded_after_asking_for(3, on_demand=True) == 3
    assert decoded_after_asking_for(3, ahead=4) == 3 + 4  # up to 4 past the last asked for
    seen = []
    real = footage_io.StreamedFrames

    class Spy(real):
        def __init__(self, *a, **kw):
            seen.append(kw.get("on_demand", False))
            super().__init__(*a, **kw)
    monkeypatch.setattr(track_mod, "StreamedFrames", Spy)
    init = _joints_json(tmp_path / "init.json", 1001, np.tile([[48.0, 32.0]], (15, 1)) + np.arange(15)[:, None])
    pattern = tmp_path / "plates" / "plate.####.png"
    track_footage(pattern, init, settings=TrackSettings(model="blazepose-full"))
    track_footage(pattern, init, settings=TrackSettings(model="none"))
    assert seen == [True, False]

def test_a_span_tracks_its_frames_with_the_keys_and_occlusions_in_it(synthetic, tmp_path):
    """A farm chunk: only its frames; the clicks start it where they fall in it, a key in it
    is exact, keys and occlusions outside it are left out (not refused)."""
    frames, truth, _, _ = synthetic
    _write_sequence(tmp_path / "plates", frames)
    pattern = tmp_path / "plates" / "plate.####.png"
    init = _joints_json(tmp_path / "init.json", 1001, truth[0])
    key = _joints_json(tmp_path / "k.json", 1010, truth[9] + 3.0)  # a key 3 px off the truth
    far = _joints_json(tmp_path / "far.json", 1001 + len(frames) - 1, truth[-1])
    flow = TrackSettings(model="none")
    whole = track_footage(pattern, init, keys=[(None, key)], settings=flow).sequence
    part = track_footage(pattern, init, keys=[(None, key), (None, far)], settings=flow, span=(1001, 1015),
                         occluded=["l_wrist:1012-1100"]).sequence
    assert part.frames.tolist() == list(range(1001, 1016))
    assert np.array_equal(part.positions[9], truth[9] + 3.0)  # the key, exactly
    assert not part.visible[11:, HUMAN15.index("l_wrist")].any() and part.visible[:11].all()
    assert np.abs(part.positions[:9] - whole.positions[:9]).max() < 1e-9  # before the key: as one process
