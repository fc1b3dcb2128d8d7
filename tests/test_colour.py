"""Colour: what the EXRs hold is what their headers say, as OpenImageIO, oiiotool --autocc
and OpenColorIO itself (PyOpenColorIO, the same built-in config) read it."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
from usdsprite.formats.remap import write_remap_stage
from usdsprite.formats.usdskel import read_skeleton_stage, write_skeleton_stage
from usdsprite.match import MatchSettings, match

OCIO = pytest.importorskip("PyOpenColorIO")
W, H, N = 32, 16, 6
OIIOTOOL = Path(sys.executable).with_name("oiiotool")


def _ocio(values, source, target):
    """OpenColorIO's own conversion, through its Python package and the built-in config
    OpenImageIO uses (ocio://default)."""
    cfg = OCIO.Config.CreateFromFile("ocio://default")
    cpu = cfg.getProcessor(source, target).getDefaultCPUProcessor()
    out = np.ascontiguousarray(values, dtype=np.float32).copy()
    cpu.applyRGB(out)
    return out


def _values(f):
    rng = np.random.default_rng(f)
    return rng.uniform(0.02, 0.98, (H, W, 3)).astype(np.float32)


def _png_plates(folder):
    folder.mkdir()
    for f in range(1, N + 1):
        v = np.round(_values(f) * 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"plate.{f:04d}.png"), v[..., ::-1])
    return "plate.####.png", lambda f: np.round(_values(f) * 255) / 255, "sRGB Encoded Rec.709 (sRGB)"


def _exr_plates(folder, space):
    folder.mkdir()
    for f in range(1, N + 1):
        spec = oiio.ImageSpec(W, H, 3, oiio.FLOAT)
        spec.attribute("oiio:ColorSpace", space)
        out = oiio.ImageOutput.create(str(folder / f"plate.{f:04d}.exr"))
        assert out.open(str(folder / f"plate.{f:04d}.exr"), spec)
        out.write_image(_values(f))
        out.close()
    return "plate.####.exr", _values, space


@pytest.fixture(params=["png", "linear", "acescg"])
def plates(request, tmp_path):
    folder = tmp_path / "plates"
    if request.param == "png":
        name, values, space = _png_plates(folder)
    elif request.param == "linear":
        name, values, space = _exr_plates(folder, "lin_rec709_scene")
    else:
        name, values, space = _exr_plates(folder, "ACEScg")
    pos = 10 + np.random.default_rng(0).uniform(0, 10, (N, 15, 2)) + np.arange(N)[:, None, None]
    source = SkeletonSequence(HUMAN15, np.arange(1, N + 1), pos, np.ones((N, 15)), np.ones((N, 15), bool),
                              24, (W, H))
    write_skeleton_stage(source, tmp_path / "src.usda",
                         footage=Footage(f"plates/{name}", (1, N), (W, H), 23.976))
    target = source.take([2, 3, 4, 5]).renumbered(1001)
    write_skeleton_stage(target, tmp_path / "tgt.usda")
    result = match(source, target, MatchSettings(refine=False))
    write_remap_stage(result, tmp_path / "src.usda", tmp_path / "tgt.usda", tmp_path / "remap.usda")
    return tmp_path, values, space, result


@pytest.mark.parametrize("output", ["lin_rec709_scene", "ACEScg"])
def test_exr_pixels_are_what_the_header_says(plates, cli, output):
    d, values, space, result = plates
    code, _, err = cli("render", d / "remap.usda", "-o", d / "out" / "s.####.exr",
                       "--output-colorspace", output, "--float")
    assert code == 0, err
    out_name = {"lin_rec709_scene": "Linear Rec.709 (sRGB)", "ACEScg": "ACEScg"}[output]
    for k, src_frame in enumerate(result.source_frames.tolist()):
        path = d / "out" / f"s.{1001 + k:04d}.exr"
        exr = OpenEXR.File(str(path))
        h = exr.header()
        assert h["colorInteropID"] == {"lin_rec709_scene": "lin_rec709_scene", "ACEScg": "lin_ap1_scene"}[output]
        assert len(h["chromaticities"]) == 8
        assert float(h["framesPerSecond"]) == pytest.approx(24.0)  # the target's rate
        assert h["usdsprite:sourceFootage"] == "../plates/" + Path(
            read_skeleton_stage(d / "src.usda")[1].path).name  # relative to the output
        want = _ocio(values(src_frame), space, out_name)
        got = np.dstack([exr.channels()[c].pixels for c in "RGB"]) if "R" in exr.channels() \
            else np.asarray(exr.channels()["RGB"].pixels)
        np.testing.assert_allclose(got, want, atol=1e-3)
        # OpenImageIO's own reading, and oiiotool --autocc (to scene_linear, ACEScg in this config)
        buf = oiio.ImageBuf(str(path))
        assert buf.spec().get_string_attribute("oiio:ColorSpace") in (output, out_name,
                                                                     h["colorInteropID"])
        np.testing.assert_allclose(buf.get_pixels(oiio.FLOAT)[..., :3], want, atol=1e-3)
        auto = d / "auto.exr"
        subprocess.run([str(OIIOTOOL), "--autocc", str(path), "-d", "float", "-o", str(auto)], check=True)
        np.testing.assert_allclose(oiio.ImageBuf(str(auto)).get_pixels(oiio.FLOAT)[..., :3],
                                   _ocio(values(src_frame), space, "ACEScg"), atol=1e-3)


def test_colour_spaces_are_recorded_and_checked(plates, cli):
    d, _, space, _ = plates
    code, _, err = cli("render", d / "remap.usda", "-o", d / "x" / "s.####.exr", "--output-colorspace", "bogus")
    assert code == 3 and "unknown colour space 'bogus'" in err and not (d / "x").exists()
    # an explicit input space wins over what the files say
    code, _, err = cli("render", d / "remap.usda", "-o", d / "y" / "s.####.exr", "--input-colorspace",
                       "lin_rec709_scene", "--float")
    assert code == 0, err
    first = OpenEXR.File(str(d / "y" / "s.1001.exr")).header()
    assert '"input_colorspace": "Linear Rec.709 (sRGB)"' in first["usdsprite:render"]


def test_track_records_the_footage_colour_space(tmp_path, cli):
    folder = tmp_path / "plates"
    _png_plates(folder)
    init = tmp_path / "init.json"
    import json
    init.write_text(json.dumps({"frame": 1, "joints": {n: [5 + j, 4 + j % 8] for j, n in enumerate(HUMAN15.names)}}))
    code, _, err = cli("track", folder / "plate.####.png", "--init", init, "-o", tmp_path / "a.usda", "--model", "none")
    assert code == 0, err
    assert read_skeleton_stage(tmp_path / "a.usda")[1].color_space == "srgb_rec709_scene"
    code, _, err = cli("track", folder / "plate.####.png", "--init", init, "-o", tmp_path / "b.usda",
                       "--model", "none", "--colorspace", "ACEScg")
    assert code == 0, err
    assert read_skeleton_stage(tmp_path / "b.usda")[1].color_space == "lin_ap1_scene"
    code, _, err = cli("track", folder / "plate.####.png", "--init", init, "-o", tmp_path / "c.usda",
                       "--model", "none", "--colorspace", "bogus")
    assert code == 3 and "unknown colour space" in err and not (tmp_path / "c.usda").exists()
    # said before a frame is tracked, not after the whole footage
    from usdsprite.errors import InputError
    from usdsprite.track import TrackSettings, track_footage
    ticks = []
    with pytest.raises(InputError, match="unknown colour space"):
        track_footage(folder / "plate.####.png", init, settings=TrackSettings(model="none"),
                      color_space="bogus", progress=ticks.append)
    assert not ticks
    track_footage(folder / "plate.####.png", init, settings=TrackSettings(model="none"), progress=ticks.append)
    assert ticks  # (the tracker does report its frames)


def test_a_rerun_of_the_demos_render_resumes(demo_output, cli):
    out, code, _, err = demo_output
    assert code == 0, err
    code, stdout, err = cli("render", out / "remap.usda", "-o", out / "exr" / "sprite.####.exr")
    assert code == 0, err
    assert "wrote 0 frames" in stdout and "221 already complete" in stdout


def test_ocio_environment_variable_is_honoured():
    code = ("from usdsprite.formats import colour; c = colour.config(); "
            "print(c.configname(), colour.resolve('ACEScg'))")
    import os
    env = {**os.environ, "OCIO": "ocio://studio-config-latest"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[0] == "ocio://studio-config-latest" and "ACEScg" in out.stdout
    env.pop("OCIO")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[0] == "ocio://default"  # OpenImageIO's built-in config


def test_manifest_colour_keys_are_checked(tmp_path):
    from usdsprite.batch.manifest import load_manifest
    from usdsprite.errors import CheckFailed
    (tmp_path / "init.json").write_text("{}")
    (tmp_path / "walk.bvh").write_text("")
    (tmp_path / "shots.toml").write_text(
        '[[shot]]\nname = "sh010"\n'
        'source = { footage = "p.####.exr", init = "init.json", colorspace = "bogus" }\n'
        'target = { bvh = "walk.bvh" }\noutput = "out/sh010"\n'
        'render = { output_colorspace = "ACEScgg" }\n')
    with pytest.raises(CheckFailed) as info:
        load_manifest(tmp_path / "shots.toml")
    text = "\n".join(info.value.problems)
    assert "source.colorspace: unknown colour space 'bogus'" in text
    assert "unknown colour space 'ACEScgg'" in text
