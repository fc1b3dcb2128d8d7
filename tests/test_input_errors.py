"""Inputs that are the user's mistakes get one line and exit 3, never an internal error."""

import json
import re
import socket

import cv2
import numpy as np
import pytest

from conftest import SAMPLES
from usdsprite import errors


@pytest.mark.parametrize("frame_time", ["1e6", "1e-300"])
def test_bvh_frame_times_that_are_no_rate(tmp_path, cli, frame_time):
    text = (SAMPLES / "mocap" / "131_03.bvh").read_text()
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
