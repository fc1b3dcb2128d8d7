"""Inputs that are the user's mistakes get one line and exit 3, never an internal error."""

import json
import re
import socket

import cv2
import numpy as np
import pytest

from conftest import MOCAP
from usdsprite import errors


@pytest.mark.parametrize("frame_time", ["1e6", "1e-300"])
def test_bvh_frame_times_that_are_no_rate(tmp_path, cli, frame_time):
    text = (MOCAP / "131_03.bvh").read_text()
    bad = tmp_path / "bad.bvh"
    bad.write_text(re.sub(r"Frame Time:\s*\S+", f"Frame Time: {frame_time}", text, count=1))
    code, _, err = cli("import", "bvh", bad, "-o", tmp_path / "x.usda")
    assert code == errors.EXIT_INPUT and "is not a motion-capture rate" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.usda").exists()


def _openpose(folder, name, pid):
    folder.mkdir(exist_ok=True)
    kp = np.zeros((25, 3))
    kp[:15, :2] = np.random.default_rng(0).uniform(50, 300, (15, 2))
    kp[:15, 2] = 0.9
    doc = '{"people": [{"person_id": [%s], "pose_keypoints_2d": %s}]}' % (pid, json.dumps(kp.ravel().tolist()))
    (folder / name).write_text(doc)


def test_openpose_ids_and_frame_numbers_out_of_range(tmp_path, cli):
    folder = tmp_path / "op"
    _openpose(folder, "clip_000000000000_keypoints.json", "Infinity")
    _openpose(folder, "clip_000000000001_keypoints.json", "1e400")
    code, _, err = cli("import", "keypoints", folder, "--format", "openpose", "-o", tmp_path / "a.usda")
    assert code == 0, err  # an id that is no number is no id
    _openpose(folder, "clip_123456789012345678901_keypoints.json", "-1")
    code, _, err = cli("import", "keypoints", folder, "--format", "openpose", "-o", tmp_path / "b.usda")
    assert code == errors.EXIT_INPUT and "frame number 123456789012345678901" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "b.usda").exists()


def test_annotate_port_taken_or_invalid(tmp_path, cli):
    plates = tmp_path / "plates"
    plates.mkdir()
    for f in range(1, 3):
        cv2.imwrite(str(plates / f"p.{f:04d}.png"), np.full((40, 60, 3), 90, np.uint8))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code, _, err = cli("annotate", plates / "p.####.png", "--port", port, "-o", tmp_path / "notes")
    assert code == errors.EXIT_INPUT and f"cannot listen on 127.0.0.1:{port}" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = cli("annotate", plates / "p.####.png", "--port", 70000, "-o", tmp_path / "notes")
    assert code == errors.EXIT_INPUT and "not a port number" in err


def _deep_bvh(path, depth):
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for i in range(depth):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * (depth + 1)
    lines += ["MOTION", "Frames: 2", "Frame Time: 0.0333"] + [" ".join(["0"] * (6 + 3 * depth))] * 2
    path.write_text("\n".join(lines) + "\n")


def test_a_3000_deep_bvh_chain_is_read_not_a_crash(tmp_path, cli):
    from usdsprite.formats.bvh import read_bvh
    _deep_bvh(tmp_path / "deep.bvh", 3000)
    motion = read_bvh(tmp_path / "deep.bvh")
    assert len(motion.names) == 3002 and motion.positions[0, 3000, 1] == pytest.approx(3000)
    code, _, err = cli("import", "bvh", tmp_path / "deep.bvh", "-o", tmp_path / "x.usda")
    assert code == errors.EXIT_INPUT and "unknown rig" in err and "Recursion" not in err
    assert len(err.strip().splitlines()) == 1


def test_100k_deep_json_is_an_input_error(tmp_path, cli):
    folder = tmp_path / "op"
    folder.mkdir()
    (folder / "clip_000000000000_keypoints.json").write_text("[" * 100_000 + "]" * 100_000)
    code, _, err = cli("import", "keypoints", folder, "--format", "openpose", "-o", tmp_path / "a.usda")
    assert code == errors.EXIT_INPUT and "nests too deeply" in err, err
    jmap = tmp_path / "map.json"
    jmap.write_text('{"a":' * 100_000 + "1" + "}" * 100_000)
    code, _, err = cli("import", "bvh", MOCAP / "131_03.bvh", "--joint-map", jmap,
                       "-o", tmp_path / "b.usda")
    assert code == errors.EXIT_INPUT and "not valid JSON" in err, err


def test_frame_numbers_past_what_usd_and_exr_hold(tmp_path, cli):
    code, _, err = cli("import", "bvh", MOCAP / "131_03.bvh", "--first-frame",
                       "1000000000000", "-o", tmp_path / "x.usda")
    assert code == errors.EXIT_INPUT and "out of range" in err and "2,147,483,647" in err, err
    assert not (tmp_path / "x.usda").exists()
    # a stage with such time codes (written by another tool) is refused where it is read
    assert cli("import", "bvh", MOCAP / "131_03.bvh", "-o", tmp_path / "t.usda")[0] == 0
    text = (tmp_path / "t.usda").read_text()
    (tmp_path / "far.usda").write_text(re.sub(r"(?m)^(\s*)(\d+): ", lambda m: f"{m.group(1)}{int(m.group(2)) + 10**12}: ", text))
    code, _, err = cli("match", "--source", tmp_path / "t.usda", "--target", tmp_path / "far.usda",
                       "-o", tmp_path / "r.usda")
    assert code == errors.EXIT_INPUT and "out of range" in err, err
    assert len(err.strip().splitlines()) == 1


def _full_disk():
    """In the child: writes past 64 kB fail (EFBIG), as on a full disk."""
    import resource
    import signal
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))


@pytest.mark.parametrize("what", ["import", "match", "match --json"])
def test_a_full_disk_during_import_or_match_is_exit_4_and_keeps_the_old_file(tmp_path, cli, what):
    import subprocess
    import sys
    from pathlib import Path
    exe = str(Path(sys.executable).parent / "usdsprite")
    hop = MOCAP / "131_03.bvh"
    assert cli("import", "bvh", hop, "-o", tmp_path / "src.usda")[0] == 0
    assert cli("import", "bvh", MOCAP / "131_01.bvh", "-o", tmp_path / "tgt.usda", "--fps", "24")[0] == 0
    out = tmp_path / "out.usda"
    out.write_text("#usda 1.0\n(doc = \"the user's good file\")\n")
    if what == "import":
        argv = ["import", "bvh", str(MOCAP / "01_01.bvh"), "-o", str(out)]
    else:
        argv = ["match", "--source", str(tmp_path / "src.usda"), "--target", str(tmp_path / "tgt.usda"),
                "-o", str(out)] + (["--json", str(tmp_path / "out.json")] if "json" in what else [])
    run = subprocess.run([exe, *argv], preexec_fn=_full_disk, capture_output=True, text=True, timeout=300)
    assert run.returncode == errors.EXIT_OUTPUT, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "File too large" in lines[0] and "Ar" not in lines[0], run.stderr
    assert f"{tmp_path}/out." in lines[0]  # the user's file named, not a temporary
    assert "the user's good file" in out.read_text()
    assert not list(tmp_path.glob(".out.*"))


def test_memory_is_checked_before_it_is_spent(tmp_path, cli):
    """A BVH or a match whose arrays would not fit is refused in one line naming the figure,
    before the arrays are made (here against --max-memory; by default what is available)."""
    import resource
    text = (MOCAP / "131_03.bvh").read_text()
    head, _, rest = text.partition("MOTION")
    lines = rest.strip().splitlines()
    body = lines[2:]
    big = tmp_path / "long.bvh"  # 200,000 frames
    n = 200_000
    big.write_text(head + "MOTION\nFrames: %d\n%s\n" % (n, lines[1])
                   + "\n".join(body[i % len(body)] for i in range(n)) + "\n")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    code, _, err = cli("import", "bvh", big, "-o", tmp_path / "x.usda", "--max-memory", "200M")
    assert code == errors.EXIT_INPUT and "reading 200,000 BVH frames" in err and "200 MiB" in err, err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.usda").exists()
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024  # MiB
    assert grown < 400, grown  # the text itself, not the arrays
    code, _, err = cli("import", "bvh", big, "-o", tmp_path / "x.usda", "--max-memory", "lots")
    assert code == errors.EXIT_USAGE and "--max-memory" in err
    # the match: 100,000 x 100,000 would be 9.3 GiB of backpointers
    from usdsprite.core import budget
    from usdsprite.match.matcher import memory_estimate
    assert memory_estimate(100_000, 100_000) > 9 * budget.GIB
    hop = tmp_path / "hop.usda"
    assert cli("import", "bvh", MOCAP / "131_03.bvh", "-o", hop)[0] == 0
    code, _, err = cli("match", "--source", hop, "--target", hop, "-o", tmp_path / "r.usda",
                       "--max-memory", "100M")
    assert code == errors.EXIT_INPUT and "matching" in err and "more than the 100 MiB --max-memory" in err, err
    assert not (tmp_path / "r.usda").exists()


def test_a_long_bvh_reads_the_same_through_the_streaming_path(tmp_path):
    """The frames are read in one pass and the kinematics in blocks: the positions are the
    ones the whole-file computation gives, and a bad line is still named."""
    from usdsprite.formats import bvh
    motion = bvh.read_bvh(MOCAP / "131_03.bvh")
    text = (MOCAP / "131_03.bvh").read_text()
    joints = []
    tok = bvh._Tokens(text[:text.index("MOTION")], MOCAP / "131_03.bvh")
    tok.expect("HIERARCHY"), tok.next("ROOT")
    root, _ = tok.next("root name")
    bvh._parse_joint(tok, root, -1, joints)
    body = text[text.index("MOTION"):].strip().splitlines()[3:]
    data = np.array([[float(v) for v in ln.split()] for ln in body if ln.strip()])
    np.testing.assert_array_equal(bvh._forward_kinematics(joints, data, block=7), bvh._fk_block(joints, data))
    np.testing.assert_allclose(motion.positions, bvh._fk_block(joints, data), atol=1e-9)
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time")) + 5
    lines[k] = lines[k] + " 1.0"  # one value too many on a frame line
    bad = tmp_path / "bad.bvh"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(errors.InputError, match=f"line {k + 1}"):
        bvh.read_bvh(bad)


def test_a_stage_whose_sublayer_would_not_fit_is_refused_before_opening(tmp_path, cli, monkeypatch):
    big = tmp_path / "big.usda"
    big.write_text("#usda 1.0\n" + "".join(f'def Xform "x{i}" {{ double v = {i} }}\n'
                                           for i in range(40_000)))
    (tmp_path / "shot.usda").write_text('#usda 1.0\n(\n    subLayers = [@./big.usda@]\n)\n')
    monkeypatch.setenv("USDSPRITE_MAX_MEMORY", "2M")
    code, _, err = cli("inspect", tmp_path / "shot.usda")
    assert code == errors.EXIT_INPUT and "with its sublayers and references" in err, err
    assert "more than the 2 MiB --max-memory" in err and len(err.strip().splitlines()) == 1
    monkeypatch.setenv("USDSPRITE_MAX_MEMORY", "1G")
    code, _, err = cli("inspect", tmp_path / "shot.usda")
    assert "with its sublayers" not in err  # it opens (and is no skeleton stage)
