"""Every command against the hostile corpus: one line, a documented exit code, no partial output,
nothing already written damaged. Plus bounded fuzzing of the importers."""

import re
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import MOCAP
from usdsprite import errors
from usdsprite.errors import UsdSpriteError

CORPUS = Path(__file__).resolve().parent / "corpus"
GOOD_BVH = MOCAP / "131_03.bvh"


def _folder_with(tmp_path, name):
    folder = tmp_path / "kp"
    folder.mkdir()
    shutil.copy(CORPUS / name, folder / "x_000000000001_keypoints.json")
    return folder


def _sequence_with(tmp_path, name):
    folder = tmp_path / "plates"
    folder.mkdir()
    for f in (1, 2):
        shutil.copy(CORPUS / name, folder / f"p.{f:04d}.exr")
    return folder / "p.####.exr"


CASES = [
    (["import", "bvh", CORPUS / "truncated.bvh"], errors.EXIT_INPUT, "truncated"),
    (["import", "bvh", CORPUS / "garbage.bvh"], errors.EXIT_INPUT, "MOTION"),
    (["import", "bvh", CORPUS / "nan.bvh"], errors.EXIT_INPUT, "NaN"),
    (["import", "bvh", CORPUS / "empty.bvh"], errors.EXIT_INPUT, "MOTION"),
    (lambda tp: ["import", "keypoints", _folder_with(tp, "huge.json"), "--format", "openpose"],
     errors.EXIT_INPUT, "exceeds"),
    (lambda tp: ["import", "keypoints", _folder_with(tp, "truncated.json"), "--format", "openpose"],
     errors.EXIT_INPUT, "not valid JSON"),
    (lambda tp: ["import", "keypoints", _folder_with(tp, "nan.json"), "--format", "openpose"],
     errors.EXIT_INPUT, "NaN"),
    (["import", "keypoints", CORPUS / "truncated.json", "--format", "coco"], errors.EXIT_INPUT, "not valid JSON"),
    (["import", "usdskel", CORPUS / "garbage.usda"], errors.EXIT_INPUT, "not a readable USD file"),
    (["import", "usdskel", CORPUS / "truncated.usda"], errors.EXIT_INPUT, "not a readable USD file"),
    (["import", "usdskel", CORPUS / "no_skelroot.usda"], errors.EXIT_INPUT, "no Skeleton"),
    (["match", "--source", CORPUS / "garbage.usda", "--target", CORPUS / "no_skelroot.usda"],
     errors.EXIT_INPUT, "not a readable USD file"),
    (["match", "--source", CORPUS / "no_skelroot.usda", "--target", CORPUS / "no_skelroot.usda"],
     errors.EXIT_INPUT, "no SkelRoot"),
    (lambda tp: ["track", _sequence_with(tp, "garbage.exr"), "--init", CORPUS / "huge.json", "--init-frame", "1"],
     errors.EXIT_INPUT, "cannot read frame 1|p.0001.exr"),
    (lambda tp: ["track", _sequence_with(tp, "truncated.exr"), "--init", CORPUS / "nan.json", "--init-frame", "1"],
     errors.EXIT_INPUT, "NaN|cannot read"),
    (["render", CORPUS / "no_skelroot.usda"], errors.EXIT_INPUT, "not a remap stage"),
    (["report", CORPUS / "garbage.usda"], errors.EXIT_INPUT, "not a readable USD file"),
]
NO_OUTPUT = [  # commands that take no -o
    (["inspect", CORPUS / "garbage.usda"], errors.EXIT_INPUT, "not a readable USD file"),
    (["check", CORPUS / "truncated.usda"], errors.EXIT_INPUT, "not a readable USD file"),
    (["check", CORPUS / "no_skelroot.usda"], errors.EXIT_CHECK, "no SkelRoot"),
    (["batch", CORPUS / "unknown_keys.toml"], errors.EXIT_CHECK, "unknown key 'colour'"),
    (["batch", CORPUS / "garbage.toml"], errors.EXIT_INPUT, "TOML"),
]


def _argv(case, tmp_path):
    argv, code, message = case
    return [str(a) for a in (argv(tmp_path) if callable(argv) else argv)], code, message


@pytest.mark.parametrize("case", CASES, ids=lambda c: " ".join(str(a) for a in c[0][:3]) if not callable(c[0]) else c[2])
def test_hostile_input_keeps_what_was_there(case, cli, tmp_path):
    argv, code, message = _argv(case, tmp_path)
    out = tmp_path / ("out.html" if argv[0] == "report" else "out.usda")
    if argv[0] == "render":
        out = tmp_path / "exr" / "s.####.exr"
    before = b"a file that was good"
    if argv[0] != "render":
        out.write_bytes(before)
    got, stdout, err = cli(*argv, "-o", out)
    assert got == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(message, lines[0]), lines[0]
    if argv[0] != "render":
        assert out.read_bytes() == before  # nothing previously written is damaged
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]  # no temporary left


@pytest.mark.parametrize("case", NO_OUTPUT, ids=lambda c: " ".join(str(a) for a in c[0][:2]))
def test_hostile_input_without_output(case, cli, tmp_path):
    argv, code, message = _argv(case, tmp_path)
    got, _, err = cli(*argv)
    assert got == code, err
    assert "Traceback" not in err and re.search(message, err), err


def test_traceback_only_when_asked(cli, tmp_path):
    with pytest.raises(UsdSpriteError):
        cli("--traceback", "import", "bvh", CORPUS / "garbage.bvh", "-o", tmp_path / "o.usda")


def test_symlinked_output_is_written_through(cli, tmp_path):
    real = tmp_path / "store" / "shot.usda"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "shot.usda"
    link.symlink_to(real)
    assert cli("import", "bvh", GOOD_BVH, "-o", link)[0] == 0
    assert link.is_symlink() and real.read_text().startswith("#usda")
    before = real.read_bytes()
    assert cli("import", "bvh", CORPUS / "truncated.bvh", "-o", link)[0] == errors.EXIT_INPUT
    assert link.is_symlink() and real.read_bytes() == before


def test_same_inputs_give_identical_files(cli, tmp_path):
    for name in ("a", "b"):
        assert cli("import", "bvh", GOOD_BVH, "-o", tmp_path / f"{name}.usda", "--fps", "24")[0] == 0
    text = lambda p: p.read_bytes().replace(p.name.encode(), b"")  # noqa: E731  (the command line names it)
    assert text(tmp_path / "a.usda") == text(tmp_path / "b.usda")


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(cut=st.integers(0, 4000), edits=st.lists(st.tuples(st.integers(0, 4000), st.binary(min_size=1, max_size=4)),
                                                 max_size=6))
def test_fuzzed_bvh_is_read_or_refused(tmp_path, cut, edits):
    from usdsprite.formats.bvh import read_bvh
    data = bytearray(GOOD_BVH.read_bytes()[:4000 + cut * 10])
    for pos, b in edits:
        data[pos:pos + len(b)] = b
    path = tmp_path / "f.bvh"
    path.write_bytes(bytes(data))
    try:
        read_bvh(path)
    except UsdSpriteError:
        pass  # refused with one of ours: fine; anything else is a bug


@FUZZ
@given(doc=st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
                        lambda kids: st.lists(kids, max_size=8) | st.dictionaries(
                            st.sampled_from(["people", "pose_keypoints_2d", "person_id", "x"]), kids, max_size=4),
                        max_leaves=30))
def test_fuzzed_openpose_json_is_read_or_refused(tmp_path_factory, doc):
    import json
    from usdsprite.importers import import_openpose
    folder = tmp_path_factory.mktemp("fz")
    (folder / "f_000001_keypoints.json").write_text(json.dumps(doc))
    try:
        import_openpose(folder)
    except UsdSpriteError:
        pass
