"""The README's main job runs from the shipped samples: footage, track, import, match, render."""

import OpenEXR

from usdsprite.formats.remap import read_remap_stage
from usdsprite.formats.usdcheck import check_file


def test_demo_runs(demo_output):
    out, code, stdout, err = demo_output
    assert code == 0, err
    for name in ("source.usda", "target.usda", "target_from_keypoints.usda", "remap.usda"):
        assert (out / name).exists() and str(out / name) in stdout
        assert check_file(out / name) == []
    assert (out / "remap.json").exists()
    remap = read_remap_stage(out / "remap.usda")
    exrs = sorted((out / "exr").glob("sprite.*.exr"))
    assert [p.name for p in exrs[:2]] == ["sprite.1001.exr", "sprite.1002.exr"]
    assert len(exrs) == len(remap.target_frames)
    header = OpenEXR.File(str(exrs[0])).header()
    assert header["usdsprite:sourceFrame"] == int(remap.source_frames[0])
    for name in ("report.html", "report.png", "preview.webm"):
        assert (out / name).stat().st_size > 1000 and str(out / name) in stdout
