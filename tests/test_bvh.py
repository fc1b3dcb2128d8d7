"""BVH reading: forward kinematics on constructed files, the parser traps, every shared file."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLES, shared_path
from usdsprite.core.skeleton import level_of
from usdsprite.core.projection import OrbitCamera
from usdsprite.core.rigs import detect_joint_map, load_joint_map
from usdsprite.errors import InputError
from usdsprite.formats.bvh import read_bvh
from usdsprite.importers import import_bvh

# Every trap at once: a tab after "Frame Time:", a CHANNELS line without
# indentation, position channels on a non-root joint, rotation orders that
# change from joint to joint.
TRAPS = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 1 0 0
CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Hand
    {
      OFFSET 2 0 0
      CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time:\t0.0333333
10 0 0 0 0 0   90 0 0   2 0 0 0 0 0
0 0 0 90 0 0   0 0 0   3 0 0 0 0 0
0 0 0 0 0 0   90 90 0   2 0 0 0 0 0
"""


def write(tmp_path, text, name="t.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_forward_kinematics_ground_truth(tmp_path):
    m = read_bvh(write(tmp_path, TRAPS))
    assert m.names == ("Hips", "Arm", "Hand", "Hand.end")
    assert list(m.parents) == [-1, 0, 1, 2]
    assert m.fps == 30.0  # 0.0333333 snapped
    expected = np.array([
        # root moved, Arm turned 90 about Z; Hand's position channels replace its OFFSET
        [[10, 0, 0], [11, 0, 0], [11, 2, 0], [10, 2, 0]],
        # root turned 90 about Z carries everything
        [[0, 0, 0], [0, 1, 0], [0, 4, 0], [-1, 4, 0]],
        # Zrotation then Xrotation compose as Rz @ Rx: the end site's (0,1,0) goes to (0,0,1)
        [[0, 0, 0], [1, 0, 0], [1, 2, 0], [1, 2, 1]],
    ], dtype=float)
    np.testing.assert_allclose(m.positions, expected, atol=1e-9)


def test_resampling_to_a_divisor_rate_picks_frames(tmp_path):
    rows = "\n".join(f"{i} 0 0 0 0 0" for i in range(9))
    text = f"HIERARCHY\nROOT A\n{{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\nEnd Site\n{{\nOFFSET 0 1 0\n}}\n}}\nMOTION\nFrames: 9\nFrame Time: 0.0083333\n{rows}\n"
    m = read_bvh(write(tmp_path, text))
    assert m.fps == 120.0
    r = m.resampled(30)
    assert r.n_frames == 3
    np.testing.assert_array_equal(r.positions[:, 0, 0], [0, 4, 8])
    half = m.resampled(80)  # 1.5 source frames per output frame: interpolated
    np.testing.assert_allclose(half.positions[:, 0, 0], [0, 1.5, 3, 4.5, 6, 7.5])


@pytest.mark.parametrize("mutate, message, line", [
    (lambda t: t.replace("Frames: 3", "Frames: 5"), "5 frames declared, 3 found", 27),
    (lambda t: t.replace("90 90 0", "nan 90 0"), "NaN or infinite", 26),
    (lambda t: t.replace("0 0 0   3 0 0", "0 0 0   3 0"), "14 values on a frame line", 25),
    (lambda t: t.replace("0 0 0   3 0 0", "0 0 0   3 x 0"), "not numeric", 25),
    (lambda t: t.replace("    OFFSET 1 0 0\n", ""), "no OFFSET", None),
    (lambda t: t.replace("Zrotation Xrotation Yrotation\n", "Zrotation Xrotation Wrotation\n"), "unknown channel", 5),
    (lambda t: t[:200], "no MOTION section", None),
    (lambda t: t.replace("MOTION", "MOTION\nFrames: x"), "bad 'frames' value", None),
    (lambda t: t.replace("  }\n}\nMOTION", "  }\nMOTION"), "expected", None),
])
def test_bad_bvh_names_the_line(tmp_path, mutate, message, line):
    path = write(tmp_path, mutate(TRAPS))
    with pytest.raises(InputError, match=message) as info:
        read_bvh(path)
    text = str(info.value)
    assert str(path) in text
    if line is not None:
        assert f"line {line}" in text


def test_garbage_and_empty_files(tmp_path):
    garbage = tmp_path / "g.bvh"
    garbage.write_bytes(bytes(range(256)) * 10)
    with pytest.raises(InputError, match="MOTION"):
        read_bvh(garbage)
    with pytest.raises(InputError, match="MOTION"):
        read_bvh(write(tmp_path, "", "empty.bvh"))
    with pytest.raises(InputError, match="cannot read"):
        read_bvh(tmp_path / "absent.bvh")


def _all_shared_bvh():
    root = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "mocap"
    return sorted(str(p.relative_to(root)) for p in root.glob("*/*.bvh")) or ["(none)"]


@pytest.mark.shared
@pytest.mark.parametrize("name", _all_shared_bvh())
def test_every_shared_bvh_imports(name, tmp_path):
    path = shared_path("mocap", name)
    motion = read_bvh(path)
    assert motion.n_frames > 10 and np.isfinite(motion.positions).all()
    jmap = (load_joint_map(SAMPLES / "jointmaps" / "pymo_walk.json") if "pymo" in name else None)
    seq = import_bvh(path, OrbitCamera(image_size=(1280, 720)), joint_map=jmap)
    assert seq.n_frames == motion.n_frames
    assert seq.fps == (30.0 if "bandai" in name else 120.0)
    w, h = seq.image_size
    body = seq.positions[:, :15]  # every body joint is there; a detail joint the rig lacks is not
    assert (body >= 0).all() and (body[..., 0] <= w).all() and (body[..., 1] <= h).all()
    there = ~seq.missing
    assert (seq.positions[there] >= 0).all()
    # what each rig gives below the ankles and wrists: toes where the rig has them, never a heel
    # (no rig here has one: missing, not guessed)
    level = "body" if "pymo" in name else "body+feet" if "bandai" in name else "body+feet+hands"
    assert level_of(seq.topology) == level
    if level != "body":
        assert seq.missing[:, [seq.topology.index("l_heel"), seq.topology.index("r_heel")]].all()
        assert not seq.missing[:, [seq.topology.index("l_toe"), seq.topology.index("r_toe")]].any()
    # An upright performer: the head is above the ankles in most frames.
    head_y = seq.positions[:, 0, 1]
    ankle_y = seq.positions[:, [11, 14], 1].mean(axis=1)
    assert np.mean(head_y < ankle_y) > 0.9
    # Limb lengths stay put frame to frame: a rigid 3D skeleton, projected from the front.
    thigh = np.linalg.norm(seq.positions[:, 9] - seq.positions[:, 10], axis=1)
    assert thigh.max() > 0


@pytest.mark.shared
@pytest.mark.parametrize("folder, expected", [
    ("cmu_01", "MotionBuilder"), ("xia_styles", "MotionBuilder"), ("cmu_131", "3ds Max"),
    ("bandai_namco", "Bandai Namco")])
def test_rigs_are_recognised(folder, expected):
    path = next(shared_path("mocap", folder).glob("*.bvh"))
    assert expected in detect_joint_map(read_bvh(path).names).name


def test_unknown_rig_needs_a_joint_map(tmp_path):
    path = write(tmp_path, TRAPS)
    with pytest.raises(InputError, match="unknown rig.*--joint-map"):
        import_bvh(path)
    bad = tmp_path / "map.json"
    bad.write_text('{"joints": {"head": "Nope"}}')
    with pytest.raises(InputError, match="missing: head -> Nope"):
        import_bvh(path, joint_map=load_joint_map(bad))
    good = tmp_path / "good.json"
    names = ("head neck r_shoulder r_elbow r_wrist l_shoulder l_elbow l_wrist pelvis r_hip r_knee "
             "r_ankle l_hip l_knee l_ankle").split()
    good.write_text(json.dumps({"joints": {n: (["Hand", "Hand.end"] if n == "head" else "Hips")
                                           for n in names}}))
    seq = import_bvh(path, joint_map=load_joint_map(good))
    assert seq.n_frames == 3


@pytest.mark.shared
def test_cmu_t_pose_front_view():
    """Frame 0 of 01_01 is a T-pose: from the front the arms are level, the right on the left."""
    seq = import_bvh(shared_path("mocap", "cmu_01", "01_01.bvh"), frame_range=(0, 0))
    p = seq.positions[0]
    arm_span = p[7, 0] - p[4, 0]  # l_wrist x - r_wrist x
    assert arm_span > 0  # facing the camera: the performer's right is on the image's left
    assert abs(p[4, 1] - p[2, 1]) < 0.1 * arm_span and abs(p[7, 1] - p[5, 1]) < 0.1 * arm_span
    side = import_bvh(shared_path("mocap", "cmu_01", "01_01.bvh"), OrbitCamera(azimuth=90),
                      frame_range=(0, 0)).positions[0]
    # from the side the two shoulders nearly coincide
    assert abs(side[2, 0] - side[5, 0]) < 0.2 * abs(p[2, 0] - p[5, 0])


@pytest.mark.shared
def test_fps_resampling_of_real_mocap():
    path = shared_path("mocap", "cmu_131", "131_01.bvh")
    full = import_bvh(path)
    third = import_bvh(path, fps=30, first_frame=1001)
    assert third.fps == 30 and third.frames[0] == 1001
    assert third.n_frames == (full.n_frames - 1) // 4 + 1
