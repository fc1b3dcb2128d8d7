"""The retime handed to editorial and comp: OpenTimelineIO (and a CMX 3600 EDL) and Nuke,
each read back by its reader and compared frame for frame with the remap."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import opentimelineio as otio
import pytest

from usdsprite.core.footage import Footage
from usdsprite.formats.media import frame_path
from usdsprite.formats.nuke import lookup, read_lookup
from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.timeline import remap_from_timeline, runs


def test_runs_rebuild_any_remap():
    rng = np.random.default_rng(3)
    for _ in range(50):
        r = np.cumsum(rng.choice([0, 1, 1, 2, -7], size=40)) + 100
        rebuilt = []
        for kind, start, n in runs(r):
            rebuilt += [start] * n if kind == "hold" else list(range(start, start + n))
        assert rebuilt == r.tolist()
    assert runs([5, 6, 7, 7, 7, 8, 20]) == [("play", 5, 2), ("hold", 7, 3), ("play", 8, 1), ("play", 20, 1)]


@pytest.fixture(scope="module")
def demo(demo_output):
    out, code, _, err = demo_output
    assert code == 0, err
    return out, read_remap_stage(out / "remap.usda")


def test_otio_timeline_gives_back_the_remap(demo, cli, tmp_path):
    out, remap = demo
    path = tmp_path / "retime.otio"
    code, _, err = cli("export", "otio", out / "remap.usda", "-o", path)
    assert code == 0, err
    timeline = otio.adapters.read_from_file(str(path))
    target, source = remap_from_timeline(timeline)
    assert target == remap.target_frames.tolist() and source == remap.source_frames.tolist()
    clips = timeline.tracks[0].find_clips()
    assert any(isinstance(e, otio.schema.FreezeFrame) for c in clips for e in c.effects)
    for clip in clips:
        ref = clip.media_reference
        assert isinstance(ref, otio.schema.ImageSequenceReference)
        first = ref.frame_for_time(clip.source_range.start_time)
        assert first == int(round(clip.source_range.start_time.to_frames()))
        # the reference names a file that is there (relative to the timeline)
        image = tmp_path / ref.target_url_for_image_number(first - ref.start_frame)
        assert image.resolve() == frame_path(str(out / "footage" / "plate.####.png"), first).resolve()
        assert image.exists()
    assert timeline.global_start_time.to_frames() == 1001


def test_edl_gives_back_the_remap(demo, cli, tmp_path):
    out, remap = demo
    path = tmp_path / "retime.edl"
    code, _, err = cli("export", "otio", out / "remap.usda", "-o", path, "--format", "edl")
    assert code == 0, err
    timeline = otio.adapters.read_from_file(str(path), adapter_name="cmx_3600", rate=remap.fps)
    target, source = remap_from_timeline(timeline)
    assert source == remap.source_frames.tolist()
    assert np.array_equal(np.diff(target), np.ones(len(target) - 1))  # one event after the other


@pytest.mark.parametrize("fmt", ["nk", "chan"])
def test_nuke_curve_gives_back_the_remap(demo, cli, tmp_path, fmt):
    out, remap = demo
    path = tmp_path / f"retime.{fmt}"
    code, _, err = cli("export", "nuke", out / "remap.usda", "-o", path, "--format", fmt)
    assert code == 0, err
    x, y = read_lookup(path)
    assert x == remap.target_frames.tolist() and y == remap.source_frames.astype(float).tolist()
    if fmt == "nk":
        text = path.read_text()
        assert "TimeWarp {" in text and "curve K x1001" in text
        read = text.split('file "')[1].split('"')[0]
        assert Path(read.replace("%04d", "0001")).exists() and Path(read.replace("%04d", "0240")).exists()
    code, _, _ = cli("export", "nuke", out / "remap.usda", "-o", tmp_path / "one.chan", "--format",
                     "chan", "--first-frame", "1")
    assert read_lookup(tmp_path / "one.chan")[0][:2] == [1, 2]


def test_movie_frames_are_numbered_from_one_in_nuke():
    remap = SimpleNamespace(target_frames=np.array([1001, 1002, 1003]), source_frames=np.array([0, 0, 5]))
    movie = Footage("plate.mp4", (0, 99), (1920, 1080), 24.0)
    assert lookup(remap, movie)[1].tolist() == [1, 1, 6]
    tracked_from_1001 = Footage("plate.mp4", (1001, 1100), (1920, 1080), 24.0)
    remap.source_frames = np.array([1001, 1001, 1006])
    assert lookup(remap, tracked_from_1001)[1].tolist() == [1, 1, 6]
    seq = Footage("plate.####.exr", (1001, 1100), (1920, 1080), 24.0)
    assert lookup(remap, seq)[1].tolist() == [1001, 1001, 1006]


def test_export_of_a_skeleton_stage_says_to_match_first(demo, cli, tmp_path):
    out, _ = demo
    code, _, err = cli("export", "otio", out / "target.usda", "-o", tmp_path / "x.otio")
    assert code == 3 and "this is a skeleton stage, not a remap: match it first" in err
    assert not (tmp_path / "x.otio").exists()


def test_the_format_comes_from_the_extension_and_a_contradiction_is_refused(demo, cli, tmp_path):
    out, remap = demo
    code, text, err = cli("export", "otio", out / "remap.usda", "-o", tmp_path / "x.edl")
    assert code == 0 and "edl" in text, err
    timeline = otio.adapters.read_from_file(str(tmp_path / "x.edl"), adapter_name="cmx_3600", rate=remap.fps)
    assert remap_from_timeline(timeline)[1] == remap.source_frames.tolist()  # an EDL, not JSON
    assert cli("export", "nuke", out / "remap.usda", "-o", tmp_path / "x.chan")[0] == 0
    assert read_lookup(tmp_path / "x.chan")[0] == remap.target_frames.tolist()
    for kind, name, fmt in (("otio", "y.edl", "otio"), ("nuke", "y.nk", "chan")):
        code, _, err = cli("export", kind, out / "remap.usda", "-o", tmp_path / name, "--format", fmt)
        assert code == 2 and "say different things" in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / name).exists()


def test_every_export_makes_its_output_folder(demo, cli, tmp_path):
    out, remap = demo
    for kind, name in (("nuke", "nuke/shot010/x.nk"), ("otio", "edit/sh010/x.otio"),
                       ("keypoints", "kp/sh010")):
        source = out / ("target.usda" if kind == "keypoints" else "remap.usda")
        code, _, err = cli("export", kind, source, "-o", tmp_path / name)
        assert code == 0 and (tmp_path / name).exists(), err
