"""A library of takes as one source: the library stage, the match, and every consumer
following each frame to its take (render, report, inspect and check, OTIO, EDL, Nuke, batch).

The takes are CMU captures projected into small plates whose pixels say which take and frame
they are (red: frame number, green: take), so every output can be read back and compared
frame for frame with the remap."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio
import opentimelineio as otio
import pytest

from usdsprite.core.footage import Footage
from usdsprite.core.projection import OrbitCamera
from usdsprite.demo import MOCAP
from usdsprite.errors import MatchError
from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.importers import import_bvh
from usdsprite.match import MatchSettings, match
from usdsprite.match.takes import gap_for, library, match_takes

SIZE = (160, 90)


def _plate(folder: Path, take: int, frames) -> str:
    folder.mkdir(parents=True)
    for f in frames:
        img = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
        img[..., 2] = int(f) % 256  # red: the frame
        img[..., 1] = 50 * (take + 1)  # green: the take
        cv2.imwrite(str(folder / f"plate.{int(f):04d}.png"), img)
    return str(folder / "plate.####.png")


MATTE = (255, 128)  #: each take's matte, one grey level for every frame


def _take(folder: Path, name: str, seq, take: int) -> Path:
    pattern = _plate(folder / name / "footage", take, seq.frames)
    (folder / name / "matte").mkdir()
    for f in seq.frames:
        cv2.imwrite(str(folder / name / "matte" / f"matte.{int(f):04d}.png"),
                    np.full((SIZE[1], SIZE[0]), MATTE[take], np.uint8))
    footage = Footage(str(Path(pattern).relative_to(folder / name)),
                      (int(seq.frames[0]), int(seq.frames[-1])), SIZE, seq.fps,
                      matte_path="matte/matte.####.png", color_space="srgb_rec709_scene")
    return write_skeleton_stage(seq, folder / name / f"{name}.usda", footage=footage)


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    """Two takes (a walk, jumps) and a start-hop-stop target: (folder, walk, jumps, target)."""
    d = tmp_path_factory.mktemp("takes")
    cam = OrbitCamera(image_size=SIZE)
    walk = import_bvh(MOCAP / "131_01.bvh", cam, fps=24)
    jumps = import_bvh(MOCAP / "01_01.bvh", cam, fps=24)
    target = import_bvh(MOCAP / "131_03.bvh", cam, fps=24, first_frame=1001)
    return (d, _take(d, "walk", walk, 0), _take(d, "jumps", jumps, 1),
            write_skeleton_stage(target, d / "target.usda"))


@pytest.fixture(scope="module")
def matched(takes, tmp_path_factory):
    """The library and a remap against it, with a pin into the jumps and an exclude in the walk."""
    from usdsprite.cli import main as run
    d, walk, jumps, target = takes
    out = tmp_path_factory.mktemp("matched")
    assert run(["library", str(walk), str(jumps), "-o", str(out / "takes.usda")]) == 0
    assert run(["match", "--source", str(out / "takes.usda"), "--target", str(target), "-o",
                str(out / "remap.usda"), "--json", str(out / "remap.json"), "--pin", "1100=jumps:300",
                "--exclude", "walk:40-60"]) == 0
    return out, read_remap_stage(out / "remap.usda")


def test_a_library_is_its_takes_end_to_end_with_cuts_between(takes):
    from usdsprite.formats.library import read_takes, refs_of
    _, walk, jumps, _ = takes
    a, b = (t.sequence for t in read_takes(refs_of([walk, jumps])))
    settings = MatchSettings()
    lib = library([("walk", a), ("jumps", b)], gap_for(settings))
    assert lib.sequence.n_frames == a.n_frames + b.n_frames
    # no advance and no stutter reaches across the gap
    seam = lib.sequence.frames[a.n_frames] - lib.sequence.frames[a.n_frames - 1]
    assert seam > max(settings.max_skip, settings.stutter_window)
    take, frames = lib.local(np.arange(lib.sequence.n_frames))
    assert (take[:a.n_frames] == 0).all() and (take[a.n_frames:] == 1).all()
    assert np.array_equal(frames, np.r_[a.frames, b.frames])
    assert lib.name_of(lib.sequence.frames[a.n_frames + 5]) == f"jumps:{b.frames[5]}"
    assert lib.name_of(lib.sequence.frames[7]) == f"walk:{a.frames[7]}"
    # a target made of walk 100-139 then jumps 200-239 is matched to exactly those frames,
    # with one jump (at the seam): a move between takes is a cut like any other
    lib_target = lib.sequence.take(np.r_[100:140, a.n_frames + 200:a.n_frames + 240])
    target = replace(lib_target, frames=np.arange(1001, 1081))
    result, _ = match_takes([("walk", a), ("jumps", b)], target, settings)
    assert result.source_takes.tolist() == [0] * 40 + [1] * 40
    assert result.source_frames.tolist() == list(range(100, 140)) + list(range(200, 240))
    assert result.stats["jumps"] == 1 and result.take_names == ("walk", "jumps")
    assert (result.segment_takes >= 0).all() and len(result.segment_takes) == len(result.segments)


def test_one_take_matches_as_the_plain_source(takes):
    from usdsprite.formats.library import read_takes, refs_of
    _, walk, _, target = takes
    (a,) = (t.sequence for t in read_takes(refs_of([walk])))
    tgt = read_takes(refs_of([target]))[0].sequence
    plain = match(a, tgt)
    one, _ = match_takes([("walk", a)], tgt, MatchSettings())
    assert np.array_equal(plain.source_frames, one.source_frames)
    assert np.array_equal(plain.cost, one.cost) and (one.source_takes == 0).all()


def test_pins_and_excludes_name_the_take(takes):
    from usdsprite.formats.library import read_takes, refs_of
    _, walk, jumps, target = takes
    both = [(t.ref.name, t.sequence) for t in read_takes(refs_of([walk, jumps]))]
    tgt = read_takes(refs_of([target]))[0].sequence
    result, _ = match_takes(both, tgt, MatchSettings(pins=((1100, 300, "jumps"),),
                                                     exclude=((0, 198, "walk"),)))
    k = 1100 - 1001
    assert result.take_names[result.source_takes[k]] == "jumps" and result.source_frames[k] == 300
    assert (result.source_takes == 1).all()  # the walk excluded whole
    assert result.settings.pins == ((1100, 300, "jumps"),)  # recorded as the user gave them
    with pytest.raises(MatchError, match="name the take, as in TAKE:FRAME"):
        match_takes(both, tgt, MatchSettings(pins=((1100, 300),)))
    with pytest.raises(MatchError, match="there is no take 'run'"):
        match_takes(both, tgt, MatchSettings(exclude=((1, 5, "run"),)))
    with pytest.raises(MatchError, match="names a take"):
        match(both[0][1], tgt, MatchSettings(pins=((1100, 30, "walk"),)))


def test_the_library_stage_is_valid_usd_and_inspect_lists_its_takes(matched, cli):
    out, _ = matched
    text = (out / "takes.usda").read_text()
    assert "SpriteLibraryAPI" in text and 'def SkelRoot "walk"' in text and 'def SkelRoot "jumps"' in text
    code, said, err = cli("check", out / "takes.usda")
    assert code == 0, err
    code, said, err = cli("inspect", out / "takes.usda")
    assert code == 0 and "library     2 takes, 750 frames, 24 fps, 160x90 px" in said, said + err
    assert "take walk" in said and "take jumps" in said and "walk/footage/plate.####.png" in said


def test_the_remap_records_the_take_of_every_frame(matched, takes, cli):
    out, remap = matched
    assert [t.name for t in remap.takes] == ["walk", "jumps"]
    assert all(t.stage == (out / "takes.usda") for t in remap.takes)
    assert {remap.take_of(k) for k in range(len(remap.target_frames))} == {"walk", "jumps"}
    k = 1100 - 1001
    assert remap.take_of(k) == "jumps" and remap.source_frames[k] == 300
    walk = remap.source_takes == 0
    assert not ((remap.source_frames[walk] >= 40) & (remap.source_frames[walk] <= 60)).any()
    doc = json.loads((out / "remap.json").read_text())
    assert doc["takes"] == ["walk", "jumps"] and doc["source_takes"] == remap.source_takes.tolist()
    # the same match from the take stages themselves
    d, walk_stage, jumps_stage, target = takes
    code, _, err = cli("match", "--source", walk_stage, "--source", jumps_stage, "--target", target,
                       "-o", out / "again.usda", "--pin", "1100=jumps:300", "--exclude", "walk:40-60")
    assert code == 0, err
    again = read_remap_stage(out / "again.usda")
    assert np.array_equal(again.source_frames, remap.source_frames)
    assert np.array_equal(again.source_takes, remap.source_takes)
    assert [t.stage for t in again.takes] == [walk_stage, jumps_stage]
    code, said, err = cli("inspect", out / "remap.usda")
    assert code == 0 and "take walk" in said and "take jumps" in said, err
    assert cli("check", out / "remap.usda")[0] == 0


def test_check_finds_a_take_index_out_of_range(matched, tmp_path, cli):
    out, _ = matched
    text = (out / "remap.usda").read_text()
    bad = out / "bad_takes.usda"  # beside the remap, so that its references resolve
    bad.write_text(text.replace("int[] sprite:remap:sourceTakes = [0", "int[] sprite:remap:sourceTakes = [7", 1))
    code, _, err = cli("check", bad)
    assert code != 0 and "sourceTakes names take 7, and there are 2 takes" in err, err


def test_render_reads_each_frame_and_matte_from_its_take(matched, tmp_path, cli):
    out, remap = matched
    code, _, err = cli("render", out / "remap.usda", "-o", tmp_path / "exr" / "s.####.exr")
    assert code == 0, err
    for k, (take, frame) in enumerate(zip(remap.source_takes.tolist(), remap.source_frames.tolist())):
        path = tmp_path / "exr" / f"s.{1001 + k:04d}.exr"
        buf = oiio.ImageBuf(str(path))
        spec = buf.spec()
        assert spec.get_string_attribute("usdsprite:sourceTake") == remap.takes[take].name
        assert spec.get_int_attribute("usdsprite:sourceFrame") == frame
        footage = Path(spec.get_string_attribute("usdsprite:sourceFootage"))
        assert footage.parent.parent.name == remap.takes[take].name  # <take>/footage/plate.####.png
        assert (path.parent / footage).parent.is_dir()
        pixel = np.array(buf.getpixel(5, 5))
        assert abs(pixel[3] - MATTE[take] / 255) < 1e-3  # the take's own matte
        rgb = pixel[:3] / pixel[3]  # premultiplied by it
        # the plate's sRGB code values, linearised into the EXR: back to codes to compare
        codes = np.round(255 * np.where(rgb <= 0.0031308, 12.92 * rgb,
                                        1.055 * np.power(np.maximum(rgb, 0), 1 / 2.4) - 0.055))
        assert codes[0] == frame % 256 and codes[1] == 50 * (take + 1), (k, take, frame, codes)


def test_report_names_the_take_on_its_tiles(matched, tmp_path, cli):
    out, remap = matched
    code, _, err = cli("report", out / "remap.usda", "-o", tmp_path / "report.html")
    assert code == 0, err
    html = (tmp_path / "report.html").read_text()
    k = next(k for k in range(1, len(remap.source_frames))
             if remap.source_takes[k] != remap.source_takes[k - 1])
    # the jump table's row of the first change of take
    assert (f"{remap.take_of(k - 1)}:{remap.source_frames[k - 1]} &rarr; "
            f"{remap.take_of(k)}:{remap.source_frames[k]}") in html


def test_otio_and_edl_give_one_clip_per_run_with_its_takes_media(matched, tmp_path, cli):
    from usdsprite.formats.timeline import media_from_timeline, remap_from_timeline
    out, remap = matched
    code, _, err = cli("export", "otio", out / "remap.usda", "-o", tmp_path / "t.otio")
    assert code == 0, err
    timeline = otio.adapters.read_from_file(str(tmp_path / "t.otio"))
    target, source = remap_from_timeline(timeline)
    assert target == remap.target_frames.tolist() and source == remap.source_frames.tolist()
    media = media_from_timeline(timeline)
    for k, take in enumerate(remap.source_takes.tolist()):
        assert media[k].endswith(f"/{remap.takes[take].name}/footage/plate.")
    for clip in timeline.tracks[0].find_clips():
        take = clip.metadata["usdsprite"]["take"]
        assert f"/{take}/footage/" in clip.media_reference.target_url_base
        first = int(round(clip.source_range.start_time.to_frames()))
        image = tmp_path / clip.media_reference.target_url_for_image_number(
            first - clip.media_reference.start_frame)
        assert image.exists() and cv2.imread(str(image))[0, 0, 2] == first % 256
    code, _, err = cli("export", "otio", out / "remap.usda", "-o", tmp_path / "t.edl")
    assert code == 0, err
    edl = otio.adapters.read_from_file(str(tmp_path / "t.edl"), adapter_name="cmx_3600", rate=remap.fps)
    assert remap_from_timeline(edl)[1] == remap.source_frames.tolist()


def test_nuke_gives_a_read_per_take_and_a_switch(matched, tmp_path, cli):
    from usdsprite.formats.nuke import read_retime
    out, remap = matched
    code, _, err = cli("export", "nuke", out / "remap.usda", "-o", tmp_path / "t.nk")
    assert code == 0, err
    text = (tmp_path / "t.nk").read_text()
    assert text.count("Read {") == 2 and text.count("TimeWarp {") == 2 and "Switch {" in text
    x, which, frames = read_retime(tmp_path / "t.nk")
    assert x == remap.target_frames.tolist() and which == remap.source_takes.tolist()
    assert frames == remap.source_frames.astype(float).tolist()
    code, _, err = cli("export", "nuke", out / "remap.usda", "-o", tmp_path / "t.chan")
    assert code == 4 and "several takes" in err and not (tmp_path / "t.chan").exists()


def _variant(takes, tmp_path, name, **change):
    """A copy of the walk take with something changed (its footage copied too)."""
    from usdsprite.formats.library import read_takes, refs_of
    d, walk, _, _ = takes
    take = read_takes(refs_of([walk]))[0]
    seq = replace(take.sequence, **change)
    folder = tmp_path / name
    shutil.copytree(d / "walk" / "footage", folder / "footage")
    footage = replace(take.footage, path="footage/plate.####.png",
                      resolution=seq.image_size)
    return write_skeleton_stage(seq, folder / f"{name}.usda", footage=footage)


@pytest.mark.parametrize("change, said", [
    ({"fps": 30.0}, "runs at 30 fps and take 'walk' at 24 fps"),
    ({"image_size": (320, 180)}, "is 320x180 and take 'walk' 160x90"),
])
def test_takes_that_do_not_make_one_library_are_refused(takes, tmp_path, cli, change, said):
    _, walk, _, target = takes
    other = _variant(takes, tmp_path, "other", **change)
    for command in (["library", walk, other, "-o", tmp_path / "lib.usda"],
                    ["match", "--source", walk, "--source", other, "--target", target, "-o",
                     tmp_path / "remap.usda"]):
        code, _, err = cli(*command)
        assert code != 0 and said in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "lib.usda").exists() and not (tmp_path / "remap.usda").exists()
    # a library that became inconsistent after it was made: check says so
    from usdsprite.formats.library import write_library
    from usdsprite.formats.usdcheck import check_file
    fine = _variant(takes, tmp_path, "fine")
    write_library([walk, fine], tmp_path / "later.usda")
    assert check_file(tmp_path / "later.usda") == []
    shutil.copy(other, fine)
    problems = [p for p in check_file(tmp_path / "later.usda") if "off whole frames" not in p]
    want = "runs at 30 fps and the library at 24 fps" if "fps" in said else said
    assert len(problems) == 1 and want in problems[0], problems


def test_another_skeleton_layout_is_refused(takes, tmp_path, cli):
    from usdsprite.core.skeleton import Topology
    from usdsprite.formats.library import read_takes, refs_of
    _, walk, _, _ = takes
    seq = read_takes(refs_of([walk]))[0].sequence
    smaller = Topology(tuple(seq.topology.paths)[:-1])  # the last joint is a leaf
    cut = replace(seq, topology=smaller, positions=seq.positions[:, :-1], confidence=seq.confidence[:, :-1],
                  visible=seq.visible[:, :-1])
    other = tmp_path / "other.usda"
    write_skeleton_stage(cut, other, footage=Footage(str(tmp_path / "f.####.png"), (0, 10), SIZE, 24.0))
    code, _, err = cli("library", walk, other, "-o", tmp_path / "lib.usda")
    assert code != 0 and "has another skeleton layout" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "lib.usda").exists()


def test_the_same_footage_twice_and_a_missing_take_are_refused(takes, tmp_path, cli):
    d, walk, jumps, target = takes
    shutil.copy(walk, tmp_path / "walk2.usda")
    text = (tmp_path / "walk2.usda").read_text()
    # the same footage, named from another folder
    (tmp_path / "walk2.usda").write_text(text.replace("footage/plate.####.png",
                                                       str(d / "walk" / "footage" / "plate.####.png")))
    code, _, err = cli("library", walk, tmp_path / "walk2.usda", "-o", tmp_path / "lib.usda")
    assert code != 0 and "are the same footage" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "lib.usda").exists()
    # a take gone from disk after the library was made
    shutil.copytree(d / "jumps", tmp_path / "jumps")
    code, _, err = cli("library", walk, tmp_path / "jumps" / "jumps.usda", "-o", tmp_path / "lib.usda")
    assert code == 0, err
    (tmp_path / "jumps" / "jumps.usda").unlink()
    good = tmp_path / "remap.usda"
    good.write_text("keep me")
    code, _, err = cli("match", "--source", tmp_path / "lib.usda", "--target", target, "-o", good)
    assert code != 0 and "jumps.usda, which is not there" in err and len(err.strip().splitlines()) == 1, err
    assert good.read_text() == "keep me"
    code, _, err = cli("match", "--source", tmp_path / "nowhere.usda", "--target", target, "-o", good)
    assert code != 0 and "file does not exist" in err and good.read_text() == "keep me"


def _two_take_manifest(takes, tmp_path, more: str = ""):
    """A manifest of one shot whose source is the walk and the jumps, pinned into the jumps."""
    _, walk, jumps, target = takes
    manifest = tmp_path / "shots.toml"
    manifest.write_text(f"""
[[shot]]
name = "sh010"
source = [{{ stage = "{walk}" }}, {{ stage = "{jumps}" }}]
target = {{ stage = "{target}" }}
output = "out/sh010"
match = {{ pins = [[1100, 300, "jumps"]] }}
""" + more)
    return manifest


def test_a_batch_shot_takes_several_sources(takes, tmp_path):
    from usdsprite.batch.manifest import load_manifest
    from usdsprite.batch.tasks import match_task
    d, walk, jumps, target = takes
    (shot,) = load_manifest(_two_take_manifest(takes, tmp_path))
    assert len(shot.source) == 2
    remap = read_remap_stage(match_task(shot, str(target), str(walk), str(jumps)))
    assert [t.name for t in remap.takes] == ["walk", "jumps"]
    assert remap.take_of(1100 - 1001) == "jumps" and remap.source_frames[1100 - 1001] == 300


@pytest.mark.slow
def test_blender_plays_a_remap_of_two_takes_frame_exact(matched, takes, tmp_path):
    """Blender plays the library's remap as usd-core does, and every frame shows its take's
    joints at the picked frame."""
    from test_blender import _blender, _frame_exact, _usd_positions
    out, remap = matched
    _, walk, jumps, _ = takes
    doc = _blender(out / "remap.usda", tmp_path)
    frames = remap.target_frames.tolist()
    want, size, exact = _frame_exact(doc, out / "remap.usda", frames)
    assert exact.all()
    for k, stage in enumerate((walk, jumps)):
        mine = remap.source_takes == k
        take = _usd_positions(stage, remap.source_frames[mine].tolist(), doc["bones"])
        np.testing.assert_allclose(want[mine], take, atol=1e-6 * size)


@pytest.mark.slow
def test_a_batch_on_a_local_cluster_renders_a_shot_of_two_takes(takes, tmp_path, cli):
    """On a real Dask cluster: the shot's two takes matched as one library, and every EXR
    shows its take's frame."""
    code, _, err = cli("batch", _two_take_manifest(takes, tmp_path, 'render = { chunk = 80 }\nreport = false\n'))
    assert code == 0, err
    remap = read_remap_stage(tmp_path / "out" / "sh010" / "remap.usda")
    assert remap.take_of(1100 - 1001) == "jumps"
    for k, (take, frame) in enumerate(zip(remap.source_takes.tolist(), remap.source_frames.tolist())):
        spec = oiio.ImageInput.open(str(tmp_path / "out" / "sh010" / "exr" / f"sprite.{1001 + k:04d}.exr")).spec()
        assert spec.get_string_attribute("usdsprite:sourceTake") == remap.takes[take].name
        assert spec.get_int_attribute("usdsprite:sourceFrame") == frame
