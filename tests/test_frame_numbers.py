"""One frame numbering everywhere: a target numbered from 0 renders files 0000..., and the
EXR headers, the OTIO timeline, the EDL and the Nuke curve all say the same numbers; a
render numbered otherwise says that it renumbers, and the exports follow with --first-frame."""

import numpy as np
import OpenImageIO as oiio
import opentimelineio as otio
import pytest

from test_takes import SIZE, _take
from usdsprite.core.projection import OrbitCamera
from usdsprite.demo import MOCAP
from usdsprite.formats.nuke import read_lookup
from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.timeline import remap_from_timeline
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.importers import import_bvh


@pytest.fixture(scope="module")
def zero_based(tmp_path_factory):
    """A remap of a target numbered from 0 (import's default) against one take."""
    from usdsprite.cli import main
    d = tmp_path_factory.mktemp("numbers")
    cam = OrbitCamera(image_size=SIZE)
    source = _take(d, "walk", import_bvh(MOCAP / "131_01.bvh", cam, fps=24), 0)
    target = write_skeleton_stage(import_bvh(MOCAP / "131_03.bvh", cam, fps=24).take(np.arange(60)),
                                  d / "target.usda")
    assert main(["match", "--source", str(source), "--target", str(target), "-o", str(d / "remap.usda")]) == 0
    return d, read_remap_stage(d / "remap.usda")


def test_files_headers_timeline_and_curve_share_the_target_numbers(zero_based, cli):
    d, remap = zero_based
    assert remap.target_frames[0] == 0
    code, said, err = cli("render", d / "remap.usda", "-o", d / "exr" / "s.####.exr")
    assert code == 0 and "renumbers" not in said + err, err
    for k, t in enumerate(remap.target_frames.tolist()):
        path = d / "exr" / f"s.{t:04d}.exr"
        assert oiio.ImageInput.open(str(path)).spec().get_int_attribute("usdsprite:targetFrame") == t
    assert not (d / "exr" / "s.1001.exr").exists()
    assert cli("export", "otio", d / "remap.usda", "-o", d / "t.otio")[0] == 0
    target, source = remap_from_timeline(otio.adapters.read_from_file(str(d / "t.otio")))
    assert target == remap.target_frames.tolist() and source == remap.source_frames.tolist()
    assert cli("export", "otio", d / "remap.usda", "-o", d / "t.edl")[0] == 0
    edl = otio.adapters.read_from_file(str(d / "t.edl"), adapter_name="cmx_3600", rate=remap.fps)
    assert remap_from_timeline(edl)[1] == remap.source_frames.tolist()
    for fmt in ("nk", "chan"):
        assert cli("export", "nuke", d / "remap.usda", "-o", d / f"t.{fmt}")[0] == 0
        assert read_lookup(d / f"t.{fmt}")[0] == remap.target_frames.tolist()


def test_a_renumbered_render_says_so_and_the_exports_follow_it(zero_based, cli):
    d, remap = zero_based
    code, said, err = cli("render", d / "remap.usda", "-o", d / "r" / "s.####.exr", "--start", "1001")
    assert code == 0, err
    lines = [line for line in (said + err).splitlines() if "renumbers" in line]
    assert len(lines) == 1 and "the 60 target frames 0-59 are written as files 1001-1060" in lines[0], said + err
    spec = oiio.ImageInput.open(str(d / "r" / "s.1001.exr")).spec()
    assert spec.get_int_attribute("usdsprite:targetFrame") == 0  # the frame it shows, said
    assert cli("export", "otio", d / "remap.usda", "-o", d / "r.otio", "--first-frame", "1001")[0] == 0
    target, source = remap_from_timeline(otio.adapters.read_from_file(str(d / "r.otio")))
    assert target == list(range(1001, 1061)) and source == remap.source_frames.tolist()
    assert cli("export", "nuke", d / "remap.usda", "-o", d / "r.nk", "--first-frame", "1001")[0] == 0
    assert read_lookup(d / "r.nk")[0] == list(range(1001, 1061))
