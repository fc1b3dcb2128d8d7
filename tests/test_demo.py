"""The README's main job runs from the shipped samples."""

from usdsprite.formats.usdcheck import check_file


def test_demo_runs(cli, tmp_path):
    code, stdout, err = cli("demo", "-o", tmp_path / "demo")
    assert code == 0, err
    for name in ("source.usda", "target.usda", "target_from_keypoints.usda", "remap.usda"):
        assert (tmp_path / "demo" / name).exists()
        assert str(tmp_path / "demo" / name) in stdout
        assert check_file(tmp_path / "demo" / name) == []
    assert (tmp_path / "demo" / "remap.json").exists()
