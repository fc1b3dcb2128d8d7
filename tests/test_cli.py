"""The command line: every command, bad inputs (one line, an exit code, nothing left behind)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import MOCAP, shared_path
from usdsprite import errors
from usdsprite.formats.usdskel import read_skeleton_stage

BVH = MOCAP / "131_03.bvh"


def test_import_bvh_inspect_check_export(cli, tmp_path):
    out = tmp_path / "hop.usda"
    code, stdout, err = cli("import", "bvh", BVH, "-o", out, "--fps", "24", "--view", "three-quarter",
                            "--projection", "perspective", "--image-size", "1280x720", "--first-frame", "1001")
    assert code == 0, err
    assert f"wrote {out}" in stdout
    seq, _ = read_skeleton_stage(out)
    assert seq.frames[0] == 1001 and seq.fps == 24 and seq.image_size == (1280, 720)
    assert "usdsprite import bvh" in out.read_text()  # the command line is kept as provenance

    code, stdout, _ = cli("inspect", out)
    assert code == 0 and "1001-" in stdout and "24" in stdout and "r_wrist" in stdout
    code, stdout, _ = cli("inspect", out, "--json")
    info = json.loads(stdout)
    assert info["frames"]["first"] == 1001 and info["level"] == "body+feet+hands"
    assert all(v == 1.0 for j, v in info["visible_share"].items() if "heel" not in j)
    assert info["visible_share"]["l_heel"] == 0.0  # the rig has no heel: missing, not guessed

    assert cli("check", out)[0] == 0
    code, stdout, _ = cli("export", "keypoints", out, "-o", tmp_path / "op")
    assert code == 0 and len(list((tmp_path / "op").glob("hop_*_keypoints.json"))) == seq.n_frames
    code, _, err = cli("import", "keypoints", tmp_path / "op", "--format", "openpose", "-o",
                       tmp_path / "back.usda", "--fps", "24", "--image-size", "1280x720")
    assert code == 0, err
    back, _ = read_skeleton_stage(tmp_path / "back.usda")
    assert list(back.frames) == list(seq.frames)
    # the format follows from the path: a folder is OpenPose's, a file COCO's
    code, _, err = cli("import", "keypoints", tmp_path / "op", "-o", tmp_path / "again.usda",
                       "--fps", "24", "--image-size", "1280x720")
    assert code == 0, err
    assert np.array_equal(read_skeleton_stage(tmp_path / "again.usda")[0].positions, back.positions,
                          equal_nan=True)
    one = next((tmp_path / "op").glob("*.json"))
    code, _, err = cli("import", "keypoints", one, "-o", tmp_path / "one.usda")
    assert code == 3 and "this is one OpenPose file, not a COCO keypoint file: give the folder" in err
    assert not (tmp_path / "one.usda").exists()


def test_range_and_joint_map_options(cli, tmp_path):
    jmap = tmp_path / "map.json"
    jmap.write_text(json.dumps({"joints": json.loads((Path(__file__).parent.parent / "usdsprite" / "rigs" /
                                                      "cmu_3dsmax.json").read_text())["joints"]}))
    code, _, err = cli("import", "bvh", BVH, "-o", tmp_path / "a.usda", "--range", "10-49",
                       "--joint-map", jmap, "--azimuth", "30", "--elevation", "10")
    assert code == 0, err
    assert read_skeleton_stage(tmp_path / "a.usda")[0].n_frames == 40
    n = read_skeleton_stage(tmp_path / "all.usda")[0].n_frames if cli(
        "import", "bvh", BVH, "-o", tmp_path / "all.usda")[0] == 0 else None
    code, out, err = cli("import", "bvh", BVH, "-o", tmp_path / "b.usda", "--range", f"{n - 10}-{n + 100}")
    assert code == 0 and f"runs past the file: imported its frames {n - 10}-{n - 1}" in out, err
    assert read_skeleton_stage(tmp_path / "b.usda")[0].n_frames == 10
    code, _, err = cli("import", "bvh", BVH, "-o", tmp_path / "c.usda", "--range", f"{n}-{n + 5}")
    assert code == errors.EXIT_INPUT and "lies outside the file's" in err


def test_console_script_is_installed(tmp_path):
    exe = Path(sys.executable).with_name("usdsprite")
    assert exe.exists(), "pip install the package: the console script is missing"
    result = subprocess.run([str(exe), "import", "bvh", str(BVH), "-o", str(tmp_path / "x.usda")],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    result = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    assert result.stdout.startswith("usdsprite ")


def _truncated_bvh(tmp_path):
    text = BVH.read_text()
    path = tmp_path / "cut.bvh"
    path.write_text(text[: len(text) // 2])
    return path


def _garbage(tmp_path, name):
    """3,000 bytes of noise, seeded; the first is not one a JSON or BVH file starts with (raw
    noise starts with "{" or "[" about once in 128 runs, and is then read as a JSON file)."""
    path = tmp_path / name
    path.write_bytes(b"\x01" + np.random.default_rng(7).bytes(2999))
    return path


def _nan_bvh(tmp_path):
    lines = BVH.read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("Frame Time")) + 5
    lines[i] = " ".join(["nan"] + lines[i].split()[1:])
    path = tmp_path / "nan.bvh"
    path.write_text("\n".join(lines) + "\n")
    return path, i + 1


def _renamed_bvh(tmp_path):
    path = tmp_path / "renamed.bvh"
    path.write_text(BVH.read_text().replace("Left", "Port").replace("Right", "Starboard"))
    return path


def _truncated_usd(tmp_path, cli):
    good = tmp_path / "good.usda"
    cli("import", "bvh", BVH, "-o", good)
    path = tmp_path / "cut.usda"
    text = good.read_text()
    path.write_text(text[: len(text) // 2])
    return path


def _json_file(tmp_path, name, text):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "x_000001_keypoints.json").write_text(text)
    return folder


CASES = {
    "truncated bvh": (lambda tp, cli: ["import", "bvh", _truncated_bvh(tp)], errors.EXIT_INPUT, "truncated"),
    "garbage bvh": (lambda tp, cli: ["import", "bvh", _garbage(tp, "g.bvh")], errors.EXIT_INPUT, "MOTION"),
    "nan bvh": (lambda tp, cli: ["import", "bvh", _nan_bvh(tp)[0]], errors.EXIT_INPUT, "NaN"),
    "missing bvh": (lambda tp, cli: ["import", "bvh", tp / "none.bvh"], errors.EXIT_INPUT, "cannot read"),
    "garbage json": (lambda tp, cli: ["import", "keypoints", _json_file(tp, "j", "{[}"), "--format", "openpose"],
                     errors.EXIT_INPUT, "not valid JSON"),
    "huge coordinate": (lambda tp, cli: ["import", "keypoints", _json_file(
        tp, "h", json.dumps({"people": [{"pose_keypoints_2d": [1e12, 5, 1] * 25}]})), "--format", "openpose"],
        errors.EXIT_INPUT, "exceeds"),
    "empty folder": (lambda tp, cli: ["import", "keypoints", (tp / "e").mkdir() or tp / "e", "--format", "openpose"],
                     errors.EXIT_INPUT, "no \\*.json"),
    "garbage usd": (lambda tp, cli: ["import", "usdskel", _garbage(tp, "g.usda")], errors.EXIT_INPUT,
                    "not a readable USD file"),
    "truncated usd": (lambda tp, cli: ["import", "usdskel", _truncated_usd(tp, cli)], errors.EXIT_INPUT,
                      "not a readable USD file"),
    "unknown rig": (lambda tp, cli: ["import", "bvh", _renamed_bvh(tp)], errors.EXIT_INPUT, "unknown rig"),
    "bad joint map": (lambda tp, cli: ["import", "bvh", BVH, "--joint-map", _garbage(tp, "m.json")],
                      errors.EXIT_INPUT, "joint map is not valid JSON|bad UTF-8"),
    "unwritable output": (lambda tp, cli: (tp / "nowhere").write_text("a file") and ["import", "bvh", BVH],
                          errors.EXIT_OUTPUT, "is a file, not a folder"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_one_line_and_no_file(case, cli, tmp_path):
    build, code, message = CASES[case]
    argv = build(tmp_path, cli)
    out = tmp_path / ("nowhere/out.usda" if case == "unwritable output" else "out.usda")
    before = sorted(p.name for p in tmp_path.iterdir())
    got, stdout, stderr = cli(*argv, "-o", out)
    assert got == code, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("usdsprite: error: ")
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no temporary left either


def test_error_names_file_and_line(cli, tmp_path):
    path, line = _nan_bvh(tmp_path)
    _, _, err = cli("import", "bvh", path, "-o", tmp_path / "o.usda")
    assert f"line {line}" in err and f"@{path}@" in err


def test_failed_import_keeps_a_good_output(cli, tmp_path):
    out = tmp_path / "shot.usda"
    assert cli("import", "bvh", BVH, "-o", out)[0] == 0
    before = out.read_bytes()
    code, _, _ = cli("import", "bvh", _truncated_bvh(tmp_path), "-o", out)
    assert code == errors.EXIT_INPUT and out.read_bytes() == before


def test_output_folder_that_is_a_file(cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = cli("import", "bvh", BVH, "-o", blocker / "x.usda")
    assert code == errors.EXIT_OUTPUT and f"{str(blocker)!r} is a file, not a folder" in err
    code, _, err = cli("import", "bvh", BVH, "-o", blocker / "deeper" / "x.usda")
    assert code == errors.EXIT_OUTPUT and f"{str(blocker)!r} is a file, not a folder" in err
    (tmp_path / "dir.usda").mkdir()
    code, _, err = cli("import", "bvh", BVH, "-o", tmp_path / "dir.usda")
    assert code == errors.EXIT_OUTPUT and "is a folder" in err


def test_traceback_on_request(cli, tmp_path):
    with pytest.raises(errors.InputError):
        cli("--traceback", "import", "bvh", tmp_path / "none.bvh", "-o", tmp_path / "o.usda")


def test_usage_errors_exit_2(cli, tmp_path):
    code, _, err = cli("import", "bvh", BVH, "-o", tmp_path / "o.usda", "--image-size", "wide")
    assert code == errors.EXIT_USAGE and "--image-size" in err


@pytest.mark.parametrize("argv, hint", [
    (["import", "bvh", "X.bvh", "-o", "o.usda", "--frist-frame", "3"], "did you mean --first-frame?"),
    (["rendr", "remap.usda"], "did you mean render?"),
    (["render", "r.usda", "-o", "s.####.exr", "--compresion", "zip"], "did you mean --compression?"),
])
def test_a_misspelt_option_or_command_gets_the_closest(cli, argv, hint):
    code, _, err = cli(*argv)
    assert code == errors.EXIT_USAGE and hint in err, err


@pytest.mark.parametrize("command", [
    ["import", "bvh"], ["import", "keypoints"], ["import", "usdskel"], ["export", "keypoints"],
    ["export", "otio"], ["export", "nuke"], ["track"], ["annotate"], ["match"], ["render"],
    ["report"], ["batch"], ["inspect"], ["check"], ["demo"], ["library"]])
def test_every_command_help_shows_defaults_and_ends_with_an_example(cli, command):
    from usdsprite.cli import EXAMPLES
    code, out, _ = cli(*command, "--help")
    assert code == 0
    flat = " ".join(out.split())
    assert out.rstrip().endswith(EXAMPLES[" ".join(command)]), out[-300:]
    if command == ["render"]:
        assert "first output frame (default: the remap's first target frame" in flat
        assert "--place {source,target}" in flat and "(default: source)" in flat
        assert "default lin_rec709_scene" in flat and "(default: 4)" in flat  # --transition-frames
    if command == ["annotate"]:  # every option and the footage have help
        assert "video, or image sequence" in flat and "number of a video's first frame" in flat
        assert "(default: annotations)" in flat and "(default: 8765)" in flat


def test_errors_name_the_next_step(cli, tmp_path):
    hop = tmp_path / "hop.usda"
    assert cli("import", "bvh", BVH, "-o", hop)[0] == 0
    code, _, err = cli("match", "--source", BVH, "--target", hop, "-o", tmp_path / "r.usda")
    assert code == errors.EXIT_INPUT and "this is a BVH file" in err and "usdsprite import bvh" in err
    folder = tmp_path / "op"
    folder.mkdir()
    (folder / "a_000000000000_keypoints.json").write_text("{}")
    code, _, err = cli("match", "--source", hop, "--target", folder, "-o", tmp_path / "r.usda")
    assert code == errors.EXIT_INPUT and "usdsprite import keypoints" in err
    code, _, err = cli("render", hop, "-o", tmp_path / "o" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "match it first" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.shared
@pytest.mark.parametrize("name, expected", [
    ("usd__bin__usdchecker__testUsdChecker__bad__badSkelBindingAPIApplied.usda", "SkelBindingAPI"),
    ("usd__bin__usdchecker__testUsdChecker__bad__badSkelBindingNoSkelRoot.usda", "SkelRoot"),
])
def test_check_reports_the_invalid_openusd_stages(cli, name, expected):
    path = shared_path("usd", "openusd_usdskel", name)
    code, _, err = cli("check", path)
    assert code == errors.EXIT_CHECK
    assert expected in err and "problem(s) found" in err.splitlines()[-1]


@pytest.mark.shared
def test_usd_validators_are_clean_on_the_valid_twin():
    from pxr import Usd

    from usdsprite.formats.usdcheck import usd_validation_problems
    path = shared_path("usd", "openusd_usdskel",
                       "usd__bin__usdchecker__testUsdChecker__clean__cleanSkelBindingAPIApplied.usda")
    assert usd_validation_problems(Usd.Stage.Open(str(path))) == []


@pytest.mark.shared
@pytest.mark.parametrize("name", [
    "usd__bin__usdchecker__testUsdChecker__bad__badSkelBindingAPIApplied.usda",
    "usd__bin__usdchecker__testUsdChecker__bad__badSkelBindingNoSkelRoot.usda",
])
def test_importing_invalid_openusd_stages_fails_cleanly(cli, tmp_path, name):
    path = shared_path("usd", "openusd_usdskel", name)
    code, _, err = cli("import", "usdskel", path, "-o", tmp_path / "o.usda")
    assert code == errors.EXIT_INPUT and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.usda").exists()


def test_inspect_of_something_else(cli, tmp_path):
    path = tmp_path / "plain.usda"
    path.write_text('#usda 1.0\ndef Xform "World" {}\n')
    code, _, err = cli("inspect", path)
    assert code == errors.EXIT_INPUT and "no SkelRoot" in err


@pytest.mark.parametrize("joints, message", [
    (["a", "b"], "one tree, found 2 roots"),
    (["a/b", "a"], "parents must come first"),
])
def test_non_tree_topology_in_a_stage(cli, tmp_path, joints, message):
    good = tmp_path / "good.usda"
    assert cli("import", "bvh", BVH, "-o", good, "--range", "0-2")[0] == 0
    bad = tmp_path / "bad.usda"
    text = good.read_text()
    head, _, rest = text.partition("uniform token[] joints = [")
    _, _, tail = rest.partition("]")
    bad.write_text(head + "uniform token[] joints = [" + ", ".join(f'"{j}"' for j in joints) + "]" + tail)
    for argv in (["inspect", bad], ["export", "keypoints", bad, "-o", tmp_path / "op"]):
        code, _, err = cli(*argv)
        assert code == errors.EXIT_INPUT and message in err and "</Sprite/Skel>" in err, err
        assert len(err.strip().splitlines()) == 1
    code, _, err = cli("check", bad)
    assert code == errors.EXIT_CHECK and message in err


def test_inspect_lists_what_the_tracker_flagged(cli, tmp_path):
    """`track` writes confidence 0.1 at the joint-frames it flagged; inspect counts them per
    joint with their frames (it said "visible 100.0 %" before)."""
    import numpy as np
    from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
    from usdsprite.formats.usdskel import write_skeleton_stage
    n = 40
    pos = np.random.default_rng(0).uniform(50, 400, (n, 15, 2))
    conf = np.ones((n, 15), np.float32)
    wrist = HUMAN15.index("l_wrist")
    conf[10:16, wrist] = 0.1
    conf[30, HUMAN15.index("r_knee")] = 0.1
    conf[20:22, HUMAN15.index("head")] = 0.4
    seq = SkeletonSequence(HUMAN15, np.arange(1001, 1001 + n), pos, conf, np.ones((n, 15), bool),
                           24, (640, 480), "track:plates")
    write_skeleton_stage(seq, tmp_path / "s.usda")
    code, out, err = cli("inspect", tmp_path / "s.usda")
    assert code == 0, err
    flat = " ".join(out.split())
    assert "flagged 7 joint-frames" in flat and "l_wrist 1011-1016" in flat and "r_knee 1031" in flat
    assert "low conf. 2 joint-frames" in flat and "head 1021-1022" in flat


def test_a_moved_remap_is_one_line_naming_the_missing_source(cli, tmp_path):
    import shutil
    src, tgt = tmp_path / "src.usda", tmp_path / "tgt.usda"
    assert cli("import", "bvh", BVH, "-o", src)[0] == 0
    assert cli("import", "bvh", BVH, "-o", tgt, "--fps", "24")[0] == 0
    assert cli("match", "--source", src, "--target", tgt, "-o", tmp_path / "remap.usda")[0] == 0
    (tmp_path / "elsewhere").mkdir()
    shutil.move(tmp_path / "remap.usda", tmp_path / "elsewhere" / "remap.usda")
    for command in (["inspect"], ["render"], ["check"]):
        argv = [*command, tmp_path / "elsewhere" / "remap.usda"]
        if command == ["render"]:
            argv += ["-o", tmp_path / "o" / "s.####.exr"]
        code, _, err = cli(*argv)
        assert code == errors.EXIT_INPUT, (command, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "src.usda, which is not there" in lines[0], (command, err)
        assert "_ReportErrors" not in err


def test_a_reader_that_leaves_early_is_no_error(tmp_path):
    """`usdsprite inspect X | head`: the reader is gone before the command writes (here its end
    of the pipe is closed at once, a second before usdsprite has even started): no error."""
    import subprocess
    import sys
    from pathlib import Path
    exe = Path(sys.executable).parent / "usdsprite"
    stage = tmp_path / "s.usda"
    assert subprocess.run([exe, "import", "bvh", BVH, "-o", stage], capture_output=True).returncode == 0
    proc = subprocess.Popen([exe, "inspect", stage], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    proc.stdout.close()
    err = proc.stderr.read()
    proc.stderr.close()
    assert proc.wait(120) == 0 and "Broken pipe" not in err, err


def _on_a_terminal(argv, timeout=300):
    """Run ``argv`` with stderr on a pseudo-terminal: (exit code, stdout, what the terminal got)."""
    import pty
    import select
    master, slave = pty.openpty()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    seen = b""
    while True:
        ready, _, _ = select.select([master], [], [], timeout)
        if not ready:
            proc.kill()
            raise AssertionError("no output from the terminal in time")
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the child closed it
            break
        if not chunk:
            break
        seen += chunk
    out = proc.stdout.read().decode()
    proc.stdout.close()
    os.close(master)
    return proc.wait(), out, seen.decode(errors="replace")


def test_progress_on_a_terminal_and_not_elsewhere(tmp_path):
    """match and render draw a progress bar on a terminal (stderr), nothing when piped; the
    matcher tells its progress after every block of rows, up to twice the target."""
    from test_render import _plates, _poses, _remap_over
    from usdsprite.match import match
    seen = []
    source, target = _poses(600, 0), _poses(6000, 1).renumbered(1001)
    match(source, target, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 2 * target.n_frames and len(seen) == 40
    _plates(tmp_path / "plates", 40)
    _remap_over(tmp_path, "plates/plate.####.exr")
    exe = str(Path(sys.executable).parent / "usdsprite")
    match_argv = [exe, "match", "--source", str(tmp_path / "src.usda"), "--target", str(tmp_path / "tgt.usda"),
                  "-o", str(tmp_path / "again.usda")]
    render_argv = [exe, "render", str(tmp_path / "remap.usda"), "-o", str(tmp_path / "out" / "s.####.exr")]
    for argv, label in ((match_argv, "matching"), (render_argv, "rendering")):
        code, out, terminal = _on_a_terminal(argv)
        assert code == 0, terminal
        assert label in terminal and label not in out and out.splitlines()[-1].startswith("wrote")
        if label == "rendering":
            (tmp_path / "out").rename(tmp_path / f"out_{label}")
        piped = subprocess.run(argv, capture_output=True, text=True)
        assert piped.returncode == 0 and label not in piped.stderr and label not in piped.stdout


def test_commands_start_without_the_matchers_kernels():
    """Building the parser (every command, `--help`) and reading match settings do not load
    numba (0.15 s of every start-up); asking for ``match`` does."""
    code = ("import sys; from usdsprite import cli; cli.build_parser(); "
            "from usdsprite.match import MatchSettings; MatchSettings(); "
            "assert 'numba' not in sys.modules, 'numba loaded'; "
            "from usdsprite.match import match; assert 'numba' in sys.modules")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_the_console_command_prints_everything_through_a_pipe(tmp_path, cli):
    """The console command leaves the process at once after the command (``cli.run``): what
    it printed still arrives whole through a pipe, with the exit code, and its outputs are
    in place."""
    exe = Path(sys.executable).parent / "usdsprite"
    stage = tmp_path / "s.usda"
    made = subprocess.run([exe, "import", "bvh", BVH, "-o", stage], capture_output=True, text=True)
    assert made.returncode == 0 and stage.is_file() and "wrote" in made.stdout, made.stderr
    proc = subprocess.run([exe, "inspect", stage], capture_output=True, text=True)
    code, out, _ = cli("inspect", stage)
    assert proc.returncode == code == 0 and proc.stdout == out and len(out.splitlines()) > 5
    bad = subprocess.run([exe, "inspect", tmp_path / "none.usda"], capture_output=True, text=True)
    assert bad.returncode == errors.EXIT_INPUT and len(bad.stderr.strip().splitlines()) == 1


# --- a first hour without surprises ---------------------------------------------------------

def _footage(tmp_path):
    import cv2
    video = tmp_path / "plate.mp4"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 24, (64, 48))
    for _ in range(3):
        out.write(np.zeros((48, 64, 3), np.uint8))
    out.release()
    png = tmp_path / "plate.0001.png"
    cv2.imwrite(str(png), np.zeros((48, 64, 3), np.uint8))
    exr = tmp_path / "renamed"  # an EXR known by its first bytes, whatever its name
    exr.write_bytes(b"\x76\x2f\x31\x01" + b"\x00" * 60)
    return video, png, exr


@pytest.mark.parametrize("command", [
    ["match", "--source", "{f}", "--target", "{f}", "-o", "{tmp}/r.usda"], ["inspect", "{f}"],
    ["render", "{f}", "-o", "{tmp}/o/s.####.exr"], ["report", "{f}", "-o", "{tmp}/r.html"],
    ["check", "{f}"]])
def test_footage_given_for_a_stage_says_to_track_it_first(cli, tmp_path, command):
    for footage in _footage(tmp_path):
        argv = [a.format(f=footage, tmp=tmp_path) for a in command]
        code, _, err = cli(*argv)
        assert code == errors.EXIT_INPUT and "this is footage, not a USD stage" in err, err
        assert f"usdsprite track {footage.name}" in err and "pxrInternal" not in err
        assert len(err.strip().splitlines()) == 1, err


def test_a_skeleton_stage_given_to_render_names_its_role(cli, tmp_path):
    from usdsprite.core.footage import Footage
    from usdsprite.formats.usdskel import write_skeleton_stage
    target = tmp_path / "hop.usda"
    assert cli("import", "bvh", BVH, "-o", target)[0] == 0
    seq, _ = read_skeleton_stage(target)
    source = tmp_path / "source.usda"
    write_skeleton_stage(seq, source, footage=Footage("plate.####.png", (0, 9), (1920, 1080), 24.0))
    code, _, err = cli("render", source, "-o", tmp_path / "o" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "--source source.usda --target TARGET.usda" in err, err
    code, _, err = cli("render", target, "-o", tmp_path / "o" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "--source SOURCE.usda --target hop.usda" in err, err


def test_an_unwritable_output_is_exit_4_in_one_line(cli, tmp_path):
    if not Path("/proc/self").is_dir():
        pytest.skip("needs /proc, a folder that takes no files")
    hop = tmp_path / "hop.usda"
    assert cli("import", "bvh", BVH, "-o", hop)[0] == 0
    for argv in (["import", "bvh", BVH, "-o", "/proc/x.usda"],
                 ["match", "--source", hop, "--target", hop, "-o", "/proc/r.usda"]):
        code, _, err = cli(*argv)
        assert code == errors.EXIT_OUTPUT and len(err.strip().splitlines()) == 1, err
        assert "internal error" not in err and "/proc" in err, err


def test_a_long_option_with_one_dash_gets_the_long_one_suggested(cli):
    code, _, err = cli("match", "--source", "a.usda", "--target", "b.usda", "-output", "s.usda")
    assert code == errors.EXIT_USAGE and "did you mean --output?" in err, err
    assert "see usdsprite match --help" in err


def test_inspect_normalises_the_footage_path_and_explains_low_confidence(cli, tmp_path):
    import dataclasses

    from usdsprite.core.footage import Footage
    from usdsprite.formats.usdskel import write_skeleton_stage
    hop = tmp_path / "hop.usda"
    assert cli("import", "bvh", BVH, "-o", hop)[0] == 0
    seq, _ = read_skeleton_stage(hop)
    unsure = np.where(np.arange(seq.n_frames)[:, None] < 5, 0.3, 1.0) * np.ones_like(seq.confidence)
    seq = dataclasses.replace(seq, confidence=unsure.astype(seq.confidence.dtype))
    (tmp_path / "shot").mkdir()
    write_skeleton_stage(seq, tmp_path / "shot" / "s.usda",
                         footage=Footage("../shot/../plates/p.####.png", (0, 9), (1920, 1080), 24.0))
    code, out, _ = cli("inspect", tmp_path / "shot" / "s.usda")
    footage_line = next(line for line in out.splitlines() if line.startswith("footage"))
    assert code == 0 and str(tmp_path / "plates" / "p.####.png") in footage_line, out
    assert "the tracker or detector was unsure there" in out and "track --key" in out
