"""The retime handed to editorial and comp: OpenTimelineIO (and a CMX 3600 EDL) and Nuke,
each read back by its reader and compared frame for frame with the remap."""

from pathlib import Path
from types import SimpleNamespace

from fractions import Fraction

import numpy as np
import opentimelineio as otio
import pytest

from usdsprite.core.footage import Footage
from usdsprite.formats.media import frame_path
from usdsprite.formats.nuke import lookup, read_lookup
from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.timeline import remap_from_timeline, segments, shown


def _rebuilt(pieces):
    return [f for first, length, speed in pieces for f in shown(first, length, speed)]


def test_segments_rebuild_any_remap_with_few_cuts():
    rng = np.random.default_rng(3)
    for _ in range(100):
        r = np.cumsum(rng.choice([0, 1, 1, 2, -7], size=60)) + 100
        pieces = segments(r)
        assert _rebuilt(pieces) == r.tolist()
        # never more pieces than plain runs and holds would need
        plain = 1 + sum(1 for a, b, c in zip(r, r[1:], r[2:]) if not (b - a == c - b and b - a in (0, 1)))
        assert len(pieces) <= plain
    half = [10, 11, 12, 12, 13, 13, 14, 14, 15, 15]
    assert segments(half) == [(10, 2, Fraction(1)), (12, 8, Fraction(1, 2))]
    five_four = [200 + (j * 5) // 4 for j in range(30)]
    assert segments(list(range(100, 120)) + five_four + [7, 7, 7]) == [
        (100, 20, Fraction(1)), (200, 30, Fraction(5, 4)), (7, 3, Fraction(0))]
    assert segments([1, 2, 3, 5, 6, 7]) == [(1, 3, Fraction(1)), (5, 3, Fraction(1))]  # one skip is a cut
    assert segments(list(range(0, 40, 2))) == [(0, 20, Fraction(2))]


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
        assert "TimeWarp {" in text and "x1001" in text
        # keyed on the segments: far fewer keys than frames, each end of a play linear
        keys = text.split("lookup {{curve ")[1].split("}")[0]
        assert keys.count("x") < len(x) * 2 // 3 and " L x" in keys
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
    assert code == 0 and "edl" in text and "clips" in text, err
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


@pytest.mark.parametrize("footage_fps", [12.0, 24000 / 1001, 24.0])
@pytest.mark.parametrize("kind", ["plate.####.exr", "plate.mov"])
def test_source_ranges_are_in_the_footages_own_rate(tmp_path, footage_fps, kind):
    """Under a 24 fps timeline, OTIO's own time mapping (range_in_parent, transformed_time,
    the time effect) lands every target frame on its remap's source frame of the footage at its
    own rate, inside the media's available range; the OTIO file and the EDL read back frame-exact."""
    from usdsprite.formats.library import TakeRef
    from usdsprite.formats.timeline import build_timeline, clip_speed
    r = ([5] * 3 + list(range(6, 26)) + [26 + j // 2 for j in range(12)] + [90 + (j * 5) // 4 for j in range(20)]
         + list(range(40, 30, -1)))
    remap = SimpleNamespace(target_frames=np.arange(1001, 1001 + len(r)), source_frames=np.array(r),
                            source_takes=np.zeros(len(r), np.int64), takes=(TakeRef("walk", Path("w.usda")),),
                            fps=24.0, path=Path("remap.usda"))
    footage = [Footage(str(tmp_path / kind), (0, 199), (640, 480), footage_fps)]
    timeline = build_timeline(remap, footage, [kind])
    track = timeline.tracks[0]
    clips = track.find_clips()
    assert len(clips) == 4 + 10  # a hold, a play, each frame twice, 5:4, then ten single frames
    speeds = [clip_speed(c, 24.0, footage_fps) for c in clips]
    assert speeds[:4] == [0, 1, Fraction(1, 2), Fraction(5, 4)]
    assert isinstance(clips[0].effects[0], otio.schema.FreezeFrame)
    # each frame twice is real time for 12 fps footage, so no effect; a time warp otherwise
    assert bool(clips[2].effects) == (footage_fps != 12.0)
    for k, t in enumerate(remap.target_frames.tolist()):
        when = otio.opentime.RationalTime(t - 1001, 24.0)
        clip = next(c for c in clips if c.range_in_parent().contains(when))
        local = track.transformed_time(when, clip)  # OTIO: media time, before the time effect
        start = clip.source_range.start_time
        scalar = next((e.time_scalar for e in clip.effects if isinstance(e, otio.schema.LinearTimeWarp)), 1.0)
        media = start.to_seconds() + (local - start).to_seconds() * scalar
        frame = int(np.floor(media * footage_fps + 1e-6))
        assert frame == r[k], (t, clip.name)
        available = clip.media_reference.available_range
        assert available.start_time.rate == footage_fps
        assert available.contains(otio.opentime.RationalTime(frame, footage_fps))
    for name, adapter in (("t.otio", "otio_json"), ("t.edl", "cmx_3600")):
        otio.adapters.write_to_file(timeline, str(tmp_path / name), adapter_name=adapter)
        back = (otio.adapters.read_from_file(str(tmp_path / name), adapter_name=adapter, rate=24.0)
                if adapter == "cmx_3600" else otio.adapters.read_from_file(str(tmp_path / name)))
        target, source = remap_from_timeline(back, footage_fps=footage_fps)
        assert source == r and target[-1] - target[0] == len(r) - 1, name


def test_the_demos_editors_see_its_edits(demo, cli, tmp_path):
    """Steady stretches are one clip each (a LinearTimeWarp), and a clip boundary is a jump or
    an irregular step, never inside a steady run."""
    out, remap = demo
    code, text, err = cli("export", "otio", out / "remap.usda", "-o", tmp_path / "t.otio")
    assert code == 0, err
    clips = otio.adapters.read_from_file(str(tmp_path / "t.otio")).tracks[0].find_clips()
    jumps = remap.stats["jumps"]
    assert len(clips) <= 3 * (jumps + 1) < len(remap.target_frames) // 4, (len(clips), jumps)
    assert any(type(e) is otio.schema.LinearTimeWarp for c in clips for e in c.effects)
    assert f"in {len(clips)} clips" in text
