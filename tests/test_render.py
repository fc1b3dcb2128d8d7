"""EXR assembly: outputs read back with the independent OpenEXR package."""

import json
from dataclasses import replace

import cv2

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from conftest import shared_path
from usdsprite import errors
from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
from usdsprite.formats.remap import read_remap_stage, write_remap_stage
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.match import MatchSettings, match


def _poses(n, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None, None] / 6.0
    base = rng.uniform(20, 40, (1, 15, 2))
    pos = base + 8 * np.sin(t + rng.uniform(0, 6, (1, 15, 1)))
    return SkeletonSequence(HUMAN15, np.arange(1, n + 1), pos, np.ones((n, 15)), np.ones((n, 15), bool),
                            24, (64, 48))


def _plates(folder, n, compression="piz"):
    folder.mkdir()
    rng = np.random.default_rng(1)
    for f in range(1, n + 1):
        spec = oiio.ImageSpec(64, 48, 4, oiio.HALF)
        spec.attribute("compression", compression)
        out = oiio.ImageOutput.create(str(folder / f"plate.{f:04d}.exr"))
        assert out.open(str(folder / f"plate.{f:04d}.exr"), spec)
        out.write_image(rng.uniform(0, 1, (48, 64, 4)).astype(np.float32))
        out.close()
    return folder / "plate.####.exr"


def _remap_over(folder, footage_pattern):
    """Source, target and remap stages in ``folder`` over 40 frames of ``footage_pattern``."""
    source = _poses(40, 0)
    write_skeleton_stage(source, folder / "src.usda",
                         footage=Footage(footage_pattern, (1, 40), (64, 48), 24.0))
    target = source.take(np.r_[5:15, 30:38])
    target = replace(target, frames=np.arange(1001, 1001 + target.n_frames))  # numbered as the shot
    write_skeleton_stage(target, folder / "tgt.usda")
    result = match(source, target, MatchSettings(refine=False))
    write_remap_stage(result, folder / "src.usda", folder / "tgt.usda", folder / "remap.usda")
    return result


@pytest.fixture
def shot(tmp_path):
    pattern = _plates(tmp_path / "plates", 40)
    _remap_over(tmp_path, "plates/plate.####.exr")
    return tmp_path, pattern


def _exr(path):
    f = OpenEXR.File(str(path))
    return f.header(), f.channels()


def _pixels(path):
    _, ch = _exr(path)
    return np.asarray(ch["RGBA"].pixels, dtype=np.float32)


def test_pure_retime_copies_pixels_and_stamps_the_header(shot, cli):
    d, _ = shot
    code, out, err = cli("render", d / "remap.usda", "-o", d / "out" / "sprite.####.exr")
    assert code == 0, err
    remap = read_remap_stage(d / "remap.usda")
    for k, s in enumerate(remap.source_frames.tolist()):
        header, _ = _exr(d / "out" / f"sprite.{1001 + k:04d}.exr")
        assert header["usdsprite:sourceFrame"] == s
        assert header["usdsprite:targetFrame"] == int(remap.target_frames[k])
        assert header["compression"] == OpenEXR.PIZ_COMPRESSION
        assert abs(header["usdsprite:cost"] - float(remap.cost[k])) < 1e-6
        assert json.loads(header["usdsprite:settings"]) == remap.settings
        np.testing.assert_array_equal(_pixels(d / "out" / f"sprite.{1001 + k:04d}.exr"),
                                      _pixels(d / "plates" / f"plate.{s:04d}.exr"))
    assert "copied without re-encoding" in out


def test_resume_chunks_and_recompression(shot, cli):
    d, _ = shot
    out = d / "out" / "sprite.%04d.exr"
    assert cli("render", d / "remap.usda", "-o", out, "--frames", "1001-1005")[0] == 0
    assert sorted(p.name for p in (d / "out").glob("*.exr"))[-1] == "sprite.1005.exr"
    code, text, _ = cli("render", d / "remap.usda", "-o", out)
    assert code == 0 and "5 already complete" in text
    (d / "out" / "sprite.1003.exr").unlink()
    code, text, _ = cli("render", d / "remap.usda", "-o", out)
    assert "wrote 1 frames" in text
    code, text, err = cli("render", d / "remap.usda", "-o", d / "dw" / "s.$F4.exr", "--compression", "dwaa")
    assert code == 0, err
    header, _ = _exr(d / "dw" / "s.1001.exr")
    assert header["compression"] == OpenEXR.DWAA_COMPRESSION
    src = _pixels(d / "plates" / f"plate.{read_remap_stage(d / 'remap.usda').source_frames[0]:04d}.exr")
    assert np.abs(_pixels(d / "dw" / "s.1001.exr") - src).mean() < 0.02  # lossy, close


def test_crossfade_blends_across_jumps(shot, cli):
    d, _ = shot
    code, _, err = cli("render", d / "remap.usda", "-o", d / "cf" / "s.####.exr", "--transition", "crossfade",
                       "--transition-frames", "2", "--compression", "zip", "--float")
    assert code == 0, err
    remap = read_remap_stage(d / "remap.usda")
    src = remap.source_frames
    jump = next(k for k in range(1, len(src)) if not 0 <= src[k] - src[k - 1] <= 3)
    got = _pixels(d / "cf" / f"s.{1001 + jump:04d}.exr")
    new = _pixels(d / "plates" / f"plate.{src[jump]:04d}.exr").astype(np.float32)
    old = _pixels(d / "plates" / f"plate.{src[jump - 1] + 1:04d}.exr").astype(np.float32)
    # the first frame after the jump: 1/3 of the new shot, 2/3 of the old one going on
    np.testing.assert_allclose(got, new / 3 + old * 2 / 3, atol=2e-3)


@pytest.mark.parametrize("argv, message, exit_code", [
    (["--compression", "zstd9"], "unknown EXR compression 'zstd9'", errors.EXIT_USAGE),
    (["--compression", "pizz"], "unknown EXR compression 'pizz' (did you mean piz?)", errors.EXIT_USAGE),
    (["--frames", "5000-5010"], "--frames 5000-5010: no output frame there; the sequence is 1001-1018",
     errors.EXIT_USAGE),
    (["--frames", "1001-1010x0"], "the step is 0", errors.EXIT_USAGE),
    (["--frames", "1001..1010"], "expected frames such as 1001-1100", errors.EXIT_USAGE),
    (["--threads", "0"], "--threads: expected a whole number of at least 1", errors.EXIT_USAGE),
])
def test_bad_render_requests(shot, cli, argv, message, exit_code):
    d, _ = shot
    code, _, err = cli("render", d / "remap.usda", "-o", d / "o" / "s.####.exr", *argv)
    assert code == exit_code and message in err and len(err.strip().splitlines()) == 1, err
    assert not list(d.glob("o/*.exr"))


@pytest.mark.parametrize("spec, frames", [
    ("1001-1005x2", [1001, 1003, 1005]),
    ("1001,1004,1006-1007", [1001, 1004, 1006, 1007]),
    ("1016-1100", [1016, 1017, 1018]),  # a farm's last chunk runs past the end
])
def test_frames_as_farm_managers_give_them(shot, cli, spec, frames):
    d, _ = shot
    code, text, err = cli("render", d / "remap.usda", "-o", d / "f" / "s.####.exr", "--frames", spec,
                          "--threads", "1")
    assert code == 0, err
    assert sorted(int(p.name.split(".")[1]) for p in (d / "f").glob("*.exr")) == frames
    past = "note: frames 1019-1100 lie outside the sequence (1001-1018): not rendered"
    assert (past in text) == (spec == "1016-1100"), text  # a chunk cut short is said, in one line


def test_remap_outside_the_footage(shot, cli):
    d, _ = shot
    for f in (35, 36, 37, 38, 39, 40):
        (d / "plates" / f"plate.{f:04d}.exr").unlink()
    code, _, err = cli("render", d / "remap.usda", "-o", d / "o" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "outside the footage" in err
    assert not list((d / "o").glob("*.exr")) if (d / "o").exists() else True


@pytest.mark.shared
def test_damaged_source_frames_name_the_file(shot, cli):
    d, _ = shot
    damaged = shared_path("exr", "openexr_images", "Damaged")
    bad = next(p for p in sorted(damaged.iterdir()) if p.is_file() and p.suffix != ".rst")
    remap = read_remap_stage(d / "remap.usda")
    victim = int(remap.source_frames[3])
    (d / "plates" / f"plate.{victim:04d}.exr").write_bytes(bad.read_bytes())
    code, _, err = cli("render", d / "remap.usda", "-o", d / "o" / "s.####.exr", "--compression", "zip")
    assert code == errors.EXIT_INPUT, err
    assert f"plate.{victim:04d}.exr" in err and f"frame {victim}" in err
    done = sorted((d / "o").glob("*.exr"))
    assert f"s.{1004:04d}.exr" not in [p.name for p in done]  # the damaged frame is not written
    for k in range(3):
        assert (d / "o" / f"s.{1001 + k:04d}.exr") in done
    for p in done:  # what is on disk is whole
        header = OpenEXR.File(str(p)).header()
        assert header["usdsprite:renderKey"]
    assert not list((d / "o").glob(".*"))  # no temporary left


@pytest.mark.shared
def test_data_and_display_windows_survive(tmp_path, cli):
    """OpenEXR's 16-frame sequence with odd data/display windows, retimed."""
    import shutil
    src = shared_path("exr", "openexr_images", "DisplayWindow")
    plates = tmp_path / "plates"
    plates.mkdir()
    for i in range(1, 17):
        shutil.copy(src / f"t{i:02d}.exr", plates / f"t.{i:04d}.exr")
    spec = oiio.ImageInput.open(str(plates / "t.0001.exr")).spec()
    size = (spec.full_width, spec.full_height)
    source = _poses(16, 3)
    source = SkeletonSequence(HUMAN15, source.frames, source.positions, source.confidence, source.visible,
                              24, size)
    write_skeleton_stage(source, tmp_path / "src.usda",
                         footage=Footage("plates/t.####.exr", (1, 16), size, 24.0))
    target = source.take(np.r_[2:10]).renumbered(1001)
    write_skeleton_stage(target, tmp_path / "tgt.usda")
    result = match(source, target, MatchSettings(refine=False))
    write_remap_stage(result, tmp_path / "src.usda", tmp_path / "tgt.usda", tmp_path / "remap.usda")
    for argv in ([], ["--compression", "zip"]):
        out = tmp_path / ("a" if not argv else "b") / "s.####.exr"
        code, _, err = cli("render", tmp_path / "remap.usda", "-o", out, *argv)
        assert code == 0, err
        for k, s in enumerate(result.source_frames.tolist()):
            a = oiio.ImageInput.open(str(plates / f"t.{s:04d}.exr")).spec()
            b = oiio.ImageInput.open(str(out.parent / f"s.{1001 + k:04d}.exr")).spec()
            assert (a.x, a.y, a.width, a.height) == (b.x, b.y, b.width, b.height)
            assert (a.full_x, a.full_y, a.full_width, a.full_height) == (b.full_x, b.full_y, b.full_width, b.full_height)
            cmp = oiio.ImageBufAlgo.compare(oiio.ImageBuf(str(plates / f"t.{s:04d}.exr")),
                                            oiio.ImageBuf(str(out.parent / f"s.{1001 + k:04d}.exr")), 1e-3, 1e-3)
            assert cmp.nfail == 0


def test_flow_blend_moves_a_pattern_instead_of_ghosting():
    from usdsprite.render.flow import flow_blend
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 1, (120, 200)).astype(np.float32), (9, 9), 3)
    old = np.repeat(tex[:, 20:180, None], 3, axis=2)
    new = np.repeat(tex[:, 28:188, None], 3, axis=2)  # the same pattern 8 px to the left
    mid = flow_blend(old, new, 0.5)
    between = np.repeat(tex[:, 24:184, None], 3, axis=2)  # where it is halfway
    inner = (slice(20, -20), slice(20, -20))
    flow_err = np.abs(mid - between)[inner].mean()
    fade_err = np.abs((old + new) / 2 - between)[inner].mean()
    assert flow_err < 0.3 * fade_err


def test_flow_transition_renders(shot, cli):
    d, _ = shot
    code, _, err = cli("render", d / "remap.usda", "-o", d / "fl" / "s.####.exr", "--transition", "flow",
                       "--transition-frames", "2", "--compression", "zip")
    assert code == 0, err
    assert len(list((d / "fl").glob("*.exr"))) == len(read_remap_stage(d / "remap.usda").target_frames)


def test_matte_as_premultiplied_alpha_or_a_matte_part(shot, cli):
    d, _ = shot
    (d / "mattes").mkdir()
    alpha = np.zeros((48, 64), np.uint8)
    alpha[10:40, 20:50] = 255
    for f in range(1, 41):
        cv2.imwrite(str(d / "mattes" / f"matte.{f:04d}.png"), alpha)
    source = _poses(40, 0)
    write_skeleton_stage(source, d / "src.usda", footage=Footage(
        "plates/plate.####.exr", (1, 40), (64, 48), 24.0, "mattes/matte.####.png"))
    remap = read_remap_stage(d / "remap.usda")
    s0 = int(remap.source_frames[0])
    plate = _pixels(d / "plates" / f"plate.{s0:04d}.exr")
    code, _, err = cli("render", d / "remap.usda", "-o", d / "pm" / "s.####.exr")
    assert code == 0, err
    got = _pixels(d / "pm" / "s.1001.exr")
    a = alpha[..., None] / 255.0
    np.testing.assert_allclose(got[..., :3], plate[..., :3] * a, atol=2e-3)
    np.testing.assert_allclose(got[..., 3:], a, atol=1e-3)
    code, _, err = cli("render", d / "remap.usda", "-o", d / "mp" / "s.####.exr", "--multipart")
    assert code == 0, err
    f = OpenEXR.File(str(d / "mp" / "s.1001.exr"))
    assert [p.name() for p in f.parts] == ["beauty", "matte"]
    beauty = np.asarray(f.parts[0].channels["RGB"].pixels, dtype=np.float32)
    inside = alpha > 0
    np.testing.assert_allclose(beauty[inside], plate[..., :3][inside], atol=2e-3)
    assert f.parts[1].header["usdsprite:sourceFrame"] == s0


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(p.name for p in (
    __import__("pathlib").Path(__file__).resolve().parent.parent.parent
    / "shared/data/exr/openexr_images/Damaged").glob("*") if p.suffix != ".rst") or ["(none)"])
def test_every_damaged_openexr_file_as_a_source(shot, cli, name):
    d, _ = shot
    bad = shared_path("exr", "openexr_images", "Damaged", name)
    remap = read_remap_stage(d / "remap.usda")
    victim = int(remap.source_frames[0])
    (d / "plates" / f"plate.{victim:04d}.exr").write_bytes(bad.read_bytes())
    for argv in ([], ["--compression", "zip"]):  # the copy path and the re-encoding path
        out = d / ("a" if not argv else "b")
        code, _, err = cli("render", d / "remap.usda", "-o", out / "s.####.exr", *argv)
        if code == 0:  # OpenImageIO read it: then the frame on disk must be whole
            assert OpenEXR.File(str(out / "s.1001.exr")).header()["usdsprite:sourceFrame"] == victim
            continue
        assert code == errors.EXIT_INPUT, err
        assert len(err.strip().splitlines()) == 1 and f"plate.{victim:04d}.exr" in err
        assert not (out / "s.1001.exr").exists() and not list(out.glob(".*"))


def test_disk_full_keeps_what_was_written(shot, cli, monkeypatch):
    import errno
    import os as _os

    from usdsprite.render import exr as exr_mod
    d, _ = shot
    calls = {"n": 0}
    real = _os.replace

    def replace(a, b):
        calls["n"] += 1
        if calls["n"] == 4:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(a, b)

    monkeypatch.setattr(exr_mod.os, "replace", replace)
    code, _, err = cli("render", d / "remap.usda", "-o", d / "full" / "s.####.exr", "--compression", "zip")
    assert code == errors.EXIT_OUTPUT, err
    assert "No space left on device" in err and len(err.strip().splitlines()) == 1
    assert not list((d / "full").glob(".*"))  # no temporary left
    for p in (d / "full").glob("*.exr"):
        assert OpenEXR.File(str(p)).header()["usdsprite:renderKey"]


def test_unwritable_output(shot, cli):
    d, _ = shot
    (d / "blocker").write_text("a file")
    code, _, err = cli("render", d / "remap.usda", "-o", d / "blocker" / "s.####.exr")
    assert code == errors.EXIT_OUTPUT and "is a file, not a folder" in err
    code, _, err = cli("render", d / "remap.usda", "-o", d / "nopattern.exr")
    assert code == errors.EXIT_USAGE and "frame pattern" in err


@pytest.mark.shared
def test_openexr_two_frame_and_multipart_sources(tmp_path, cli):
    """OpenEXR's two-frame Beachball sequence as footage; its multi-part file as one frame."""
    import shutil
    src = shared_path("exr", "openexr_images", "Beachball")
    plates = tmp_path / "plates"
    plates.mkdir()
    shutil.copy(src / "singlepart.0001.exr", plates / "b.0001.exr")
    shutil.copy(src / "multipart.0001.exr", plates / "b.0002.exr")
    spec = oiio.ImageInput.open(str(plates / "b.0001.exr")).spec()
    size = (spec.full_width, spec.full_height)
    seq = _poses(2, 5)
    seq = SkeletonSequence(HUMAN15, seq.frames, seq.positions, seq.confidence, seq.visible, 24, size)
    write_skeleton_stage(seq, tmp_path / "src.usda", footage=Footage("plates/b.####.exr", (1, 2), size, 24.0))
    write_skeleton_stage(seq, tmp_path / "tgt.usda")
    from usdsprite.match import RemapResult
    result = RemapResult(np.array([1001, 1002, 1003]), np.array([2, 1, 2]), np.array([1, 0, 1]),
                         np.zeros(3, np.float32), np.array([[1, 2]]), np.array([[1, 3]]),
                         MatchSettings(), {}, 24.0)
    write_remap_stage(result, tmp_path / "src.usda", tmp_path / "tgt.usda", tmp_path / "remap.usda")
    for argv in ([], ["--compression", "zip"]):
        out = tmp_path / ("a" if not argv else "b")
        code, _, err = cli("render", tmp_path / "remap.usda", "-o", out / "s.####.exr", *argv)
        assert code == 0, err
        for k, s in enumerate([2, 1, 2]):
            want = oiio.ImageBuf(str(plates / f"b.{s:04d}.exr"))  # part 0 of the multi-part file
            got = oiio.ImageBuf(str(out / f"s.{1001 + k:04d}.exr"))
            assert oiio.ImageBufAlgo.compare(want, got, 1e-3, 1e-3).nfail == 0
            assert OpenEXR.File(str(out / f"s.{1001 + k:04d}.exr")).header()["usdsprite:sourceFrame"] == s


def test_resume_sees_changed_plates_and_cut_short_frames(shot, cli):
    """A frame is skipped only when it is whole and was made from the same plates."""
    d, pattern = shot
    out = d / "rs" / "s.####.exr"
    assert cli("render", d / "remap.usda", "-o", out)[0] == 0
    code, text, _ = cli("render", d / "remap.usda", "-o", out)
    assert "wrote 0 frames" in text
    # the plates change (inverted): every frame is rendered again, from the new pixels
    remap = read_remap_stage(d / "remap.usda")
    import os
    for f in set(remap.source_frames.tolist()):
        p = d / "plates" / f"plate.{f:04d}.exr"
        buf = oiio.ImageBuf(str(p))
        inv = 1.0 - buf.get_pixels(oiio.FLOAT)
        spec = oiio.ImageSpec(buf.spec())
        st = os.stat(p)
        o = oiio.ImageOutput.create(str(p))
        assert o.open(str(p), spec) and o.write_image(inv) and o.close()
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    code, text, _ = cli("render", d / "remap.usda", "-o", out)
    assert code == 0 and f"wrote {len(remap.target_frames)} frames" in text
    first = remap.source_frames[0]
    np.testing.assert_allclose(_pixels(d / "rs" / "s.1001.exr"),
                               _pixels(d / "plates" / f"plate.{first:04d}.exr"), atol=1e-3)
    # a frame cut short keeps a readable header with the right key, but is not whole
    frame = d / "rs" / "s.1002.exr"
    data = frame.read_bytes()
    frame.write_bytes(data[: len(data) // 2])
    code, text, _ = cli("render", d / "remap.usda", "-o", out)
    assert code == 0 and "wrote 1 frames" in text
    assert frame.read_bytes() == data


def test_reproducible_bytes_and_leftover_temporaries(shot, cli, monkeypatch):
    d, _ = shot
    import hashlib
    import time

    def digests(folder):
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.exr"))}
    args = ("render", d / "remap.usda", "--compression", "zip", "--reproducible")
    assert cli(*args, "-o", d / "r1" / "s.####.exr")[0] == 0
    time.sleep(1.1)
    assert cli(*args, "-o", d / "r2" / "s.####.exr")[0] == 0
    assert digests(d / "r1") == digests(d / "r2")
    assert OpenEXR.File(str(d / "r1" / "s.1001.exr")).header()["capDate"] == "1970:01:01 00:00:00"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1765843200")
    assert cli("render", d / "remap.usda", "-o", d / "r3" / "s.####.exr", "--compression", "zip")[0] == 0
    assert OpenEXR.File(str(d / "r3" / "s.1001.exr")).header()["capDate"] == "2025:12:16 00:00:00"
    # a temporary left by a killed run goes with the next run over that frame
    leftover = d / "r1" / ".s.1003.exr.k9x2ab.exr"
    leftover.write_bytes(b"half a frame")
    (d / "r1" / "s.1003.exr").unlink()
    code, text, _ = cli(*args, "-o", d / "r1" / "s.####.exr")
    assert code == 0 and "wrote 1 frames" in text and not leftover.exists()


def test_mixed_sequences_png_outputs_and_multipart_without_matte_are_refused(tmp_path, cli):
    """An 8-bit sequence is one format: another size or channel count in it is refused (EXR
    sequences may vary their windows, see above)."""
    plates = tmp_path / "plates"
    plates.mkdir()
    for f in range(1, 41):
        cv2.imwrite(str(plates / f"plate.{f:04d}.png"), np.full((48, 64, 3), 4 * f, np.uint8))
    result = _remap_over(tmp_path, "plates/plate.####.png")
    d = tmp_path
    bad = plates / f"plate.{result.source_frames[3]:04d}.png"
    cv2.imwrite(str(bad), np.zeros((24, 32, 3), np.uint8))
    code, _, err = cli("render", d / "remap.usda", "-o", d / "m" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "is 32x24, the footage 64x48" in err
    assert len(err.strip().splitlines()) == 1
    cv2.imwrite(str(bad), np.zeros((48, 64), np.uint8))  # grey among RGB
    code, _, err = cli("render", d / "remap.usda", "-o", d / "m2" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "has 1 channels, the first frame 3" in err
    code, _, err = cli("render", d / "remap.usda", "-o", d / "p" / "s.####.png")
    assert code == errors.EXIT_USAGE and "must end in .exr" in err and not (d / "p").exists()
    code, _, err = cli("render", d / "remap.usda", "-o", d / "mp" / "s.####.exr", "--multipart")
    assert code == errors.EXIT_INPUT and "--multipart needs a matte" in err and not (d / "mp").exists()


def test_a_planted_link_is_not_written_through(shot, cli):
    """A frame name in the output folder that links elsewhere (another show's file) is refused
    before anything is written; links inside the folder's tree, or --follow-links, go."""
    d, _ = shot
    out = d / "shared"
    out.mkdir()
    victim = d / "precious.txt"
    victim.write_text("another show's file")
    (out / "s.1003.exr").symlink_to(victim)
    code, _, err = cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "zip")
    assert code == errors.EXIT_OUTPUT and "symbolic link" in err and "--follow-links" in err, err
    assert len(err.strip().splitlines()) == 1
    assert victim.read_text() == "another show's file" and not list(out.glob("s.1001.exr"))
    # a link that stays inside the output's tree is written through
    (out / "s.1003.exr").unlink()
    (out / "real").mkdir()
    (out / "s.1003.exr").symlink_to(out / "real" / "f3.exr")
    assert cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "zip")[0] == 0
    assert (out / "s.1003.exr").is_symlink() and _exr(out / "real" / "f3.exr")
    # and --follow-links writes through any
    (out / "s.1004.exr").unlink()
    elsewhere = d / "elsewhere.exr"
    (out / "s.1004.exr").symlink_to(elsewhere)
    assert cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "zip",
               "--follow-links")[0] == 0
    assert elsewhere.stat().st_size > 1000


HOLD_LOCK = """
import sys
from pathlib import Path
from usdsprite.io.locks import sequence_lock
from usdsprite.formats.media import open_footage
from usdsprite.formats.remap import read_remap_stage, take_footage
from usdsprite.render import RenderSettings, effective_settings, sequence_record
remap_path, folder = sys.argv[1:3]
(footage,) = take_footage(read_remap_stage(remap_path))
foot = open_footage(footage.path, footage.frame_range[0], footage.fps)
remap = read_remap_stage(remap_path)
start = int(remap.target_frames[0])  # what render numbers from by default
effective = effective_settings(RenderSettings(compression="piz", start=start), foot, footage.color_space or None)
with sequence_lock(Path(folder), "s.####.exr", sequence_record(remap_path, footage.path, effective)):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_second_writer_with_other_settings_is_refused(shot, cli):
    """While one render writes a sequence (here: a process holding its lock with piz), a render
    with other settings fails with one line naming the difference, a render with the same
    settings shares the sequence, and once the first is gone anyone may write."""
    import subprocess
    import sys
    d, _ = shot
    out = d / "seq"
    assert cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "piz",
               "--frames", "1001-1003")[0] == 0
    assert not list(out.glob(".*"))  # the last writer out removes the lock
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(d / "remap.usda"), str(out.resolve())],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = sorted(p.name for p in out.glob("s.*.exr"))
        code, _, err = cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "zip")
        assert code == errors.EXIT_OUTPUT, err
        assert "another render is writing s.####.exr" in err and "piz" in err and "zip" in err, err
        assert len(err.strip().splitlines()) == 1
        assert sorted(p.name for p in out.glob("s.*.exr")) == before
        # the same settings: another chunk of the same render, side by side
        code, text, err = cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression",
                              "piz", "--frames", "1004-1006")
        assert code == 0 and "wrote 3 frames" in text, err
    finally:
        holder.stdin.close()
        holder.wait(30)
        holder.stdout.close()
    code, _, err = cli("render", d / "remap.usda", "-o", out / "s.####.exr", "--compression", "zip")
    assert code == 0, err


def test_exr_sources_read_through_openexr_as_openimageio_reads_them(tmp_path):
    """The decoder the conversion uses (the OpenEXR package, faster) gives what OpenImageIO
    gives: RGBA half, RGB float, an offset data window; other channel sets go to OpenImageIO."""
    from usdsprite.render import exr as exr_mod
    rng = np.random.default_rng(4)
    cases = [("rgba.exr", 4, oiio.HALF, (0, 0)), ("rgb.exr", 3, oiio.FLOAT, (0, 0)),
             ("window.exr", 4, oiio.HALF, (7, 5)), ("grey.exr", 1, oiio.HALF, (0, 0))]
    for name, channels, fmt, (x, y) in cases:
        spec = oiio.ImageSpec(40, 30, channels, fmt)
        spec.x, spec.y, spec.full_width, spec.full_height = x, y, 60, 50
        path = str(tmp_path / name)
        out = oiio.ImageOutput.create(path)
        assert out.open(path, spec)
        out.write_image(rng.uniform(0, 2, (30, 40, channels)).astype(np.float32))
        out.close()
        fast = exr_mod._read_openexr(path, half=False)
        assert (fast is None) == (channels == 1), name
        for half in (False, True):
            got, got_spec = exr_mod.read_pixels(path, 1, half)
            buf = oiio.ImageBuf(path)
            want = buf.get_pixels(oiio.HALF if half else oiio.FLOAT)
            assert got.dtype == want.dtype and np.array_equal(got, want), name
            assert (got_spec.x, got_spec.y, got_spec.width) == (x, y, 40)


def test_a_truncated_source_is_one_line_and_nothing_on_stdout(shot):
    """OpenEXR prints its own lines for a damaged file (three on stderr for a truncated one,
    and one on stdout from the Python package); the render says one line, nothing else."""
    import subprocess
    import sys
    from pathlib import Path
    d, _ = shot
    remap = read_remap_stage(d / "remap.usda")
    victim = d / "plates" / f"plate.{int(remap.source_frames[0]):04d}.exr"
    data = victim.read_bytes()
    victim.write_bytes(data[:len(data) * 2 // 3])
    for argv in (["--compression", "zip"], []):  # decoded and re-encoded; copied as it is
        run = subprocess.run([str(Path(sys.executable).parent / "usdsprite"), "render",
                              str(d / "remap.usda"), "-o", str(d / "o" / "s.####.exr"), *argv],
                             capture_output=True, text=True)
        assert run.returncode == errors.EXIT_INPUT
        assert run.stdout == "" and len(run.stderr.strip().splitlines()) == 1, run.stdout + run.stderr
        assert victim.name in run.stderr


COMPRESSIONS = ["none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab"]


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_a_pure_retime_writes_the_source_chunks_behind_the_header_openimageio_would(tmp_path, compression):
    """The copy path puts a new header before the source's chunks, byte for byte: against
    OpenImageIO's own ``copy_image`` of the same frame with the same attributes, the same
    header (read by the OpenEXR package) and the same pixels (read by OpenImageIO), for
    every compression; 1080 rows so that chunks of 1 to 256 scanlines end unevenly."""
    from usdsprite.render import exr as exr_mod
    rng = np.random.default_rng(3)
    src = tmp_path / f"src.{compression}.exr"
    spec = oiio.ImageSpec(96, 1080, 4, oiio.HALF)
    spec.attribute("compression", compression)
    spec.attribute("studio:shot", "sq010_sh020")
    spec.attribute("studio:take", 3)
    out = oiio.ImageOutput.create(str(src))
    assert out.open(str(src), spec)
    out.write_image(rng.uniform(0, 1, (1080, 96, 4)).astype(np.float32))
    out.close()
    attrs = {"usdsprite:sourceFrame": 12, "usdsprite:cost": 0.25, "usdsprite:renderKey": "k" * 32,
             "oiio:ColorSpace": "lin_rec709_scene", "framesPerSecond": exr_mod.Rational(24000, 1001),
             "chromaticities": exr_mod.Floats([0.64, 0.33, 0.3, 0.6, 0.15, 0.06, 0.3127, 0.329]),
             "DateTime": "2026:12:16 10:00:00"}
    raw, plain = tmp_path / "raw.exr", tmp_path / "plain.exr"
    taken = []
    real = exr_mod._copy_chunks
    assert exr_mod.copy_frame(str(src), 12, raw, attrs, None)
    try:
        exr_mod._copy_chunks = lambda *a: taken.append(real(*a)) or None  # OpenImageIO's copy
        assert exr_mod.copy_frame(str(src), 12, plain, attrs, None)
    finally:
        exr_mod._copy_chunks = real
    assert taken == [compression]  # the chunk copy takes this file (and was told not to)
    a, b = OpenEXR.File(str(raw)).header(), OpenEXR.File(str(plain)).header()
    a.pop("capDate"), b.pop("capDate")
    assert set(a) == set(b) and all(str(a[k]) == str(b[k]) for k in a), (a, b)
    assert a["studio:shot"] == "sq010_sh020" and a["colorInteropID"] == "lin_rec709_scene"
    pa, pb = oiio.ImageBuf(str(raw)), oiio.ImageBuf(str(plain))
    assert np.array_equal(pa.get_pixels(oiio.HALF), pb.get_pixels(oiio.HALF))
    assert pa.spec().get_string_attribute("compression").split(":")[0] == compression
    with open(src, "rb") as f_src, open(raw, "rb") as f_raw:  # the chunks themselves untouched
        tail = len(f_src.read()) // 2
        f_src.seek(-tail, 2)
        f_raw.seek(-tail, 2)
        assert f_src.read() == f_raw.read()


def test_the_chunk_copy_leaves_other_files_to_openimageio(tmp_path):
    """Tiled, multi-part and cut-short files are not copied chunk by chunk: OpenImageIO's copy
    takes the first two as before, and a frame cut short is not copied at all."""
    from usdsprite.render import exr as exr_mod
    tiled = tmp_path / "tiled.exr"
    spec = oiio.ImageSpec(64, 48, 3, oiio.HALF)
    spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(tiled))
    assert out.open(str(tiled), spec)
    out.write_image(np.full((48, 64, 3), 0.5, np.float32))
    out.close()
    parts = tmp_path / "parts.exr"
    specs = [oiio.ImageSpec(64, 48, 3, oiio.HALF), oiio.ImageSpec(64, 48, 1, oiio.HALF)]
    specs[0].attribute("name", "beauty")
    specs[1].attribute("name", "matte")
    specs[1].channelnames = ("A",)
    out = oiio.ImageOutput.create(str(parts))
    assert out.open(str(parts), specs)
    out.write_image(np.full((48, 64, 3), 0.25, np.float32))
    assert out.open(str(parts), specs[1], "AppendSubimage")
    out.write_image(np.ones((48, 64, 1), np.float32))
    out.close()
    for path in (tiled, parts):
        assert exr_mod._copy_chunks(str(path), tmp_path / "x.exr", {}, None) is None
        assert exr_mod.copy_frame(str(path), 1, tmp_path / f"copy.{path.name}", {"usdsprite:cost": 1.0}, None)
        assert oiio.ImageBuf(str(tmp_path / f"copy.{path.name}")).spec().get_float_attribute("usdsprite:cost") == 1.0
    whole = tmp_path / "whole.exr"
    spec = oiio.ImageSpec(64, 480, 3, oiio.HALF)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(whole))
    assert out.open(str(whole), spec)
    out.write_image(np.random.default_rng(0).uniform(0, 1, (480, 64, 3)).astype(np.float32))
    out.close()
    cut = tmp_path / "cut.exr"
    cut.write_bytes(whole.read_bytes()[:-100])
    assert exr_mod._copy_chunks(str(cut), tmp_path / "y.exr", {}, None) is None
    assert exr_mod._copy_chunks(str(whole), tmp_path / "y.exr", {}, "piz") is False


def test_library_lines_are_dropped_and_the_commands_own_arrive(tmp_path):
    """Inside ``libraries_silenced``: what C code writes on descriptors 1 and 2 is dropped, and
    what a thread prints inside ``quiet_thread``; the rest of Python's printing arrives where
    it went before, and afterwards everything is as it was."""
    import subprocess
    import sys
    code = (
        "import os, sys, threading\n"
        "from usdsprite.io.capture import libraries_silenced, quiet_thread\n"
        "print('before')\n"
        "with libraries_silenced():\n"
        "    os.write(1, b'C stdout\\n'); os.write(2, b'C stderr\\n')\n"
        "    print('python stdout'); print('python stderr', file=sys.stderr)\n"
        "    def worker():\n"
        "        with quiet_thread():\n"
        "            print('package warning')\n"
        "    t = threading.Thread(target=worker); t.start(); t.join()\n"
        "print('after'); os.write(2, b'C after\\n')\n"
        # two threads in overlapping scopes (two renders in one Dask worker): shared, and
        # put back by the last to leave
        "a_in, a_out, b_in = threading.Event(), threading.Event(), threading.Event()\n"
        "def a():\n"
        "    with libraries_silenced():\n"
        "        a_in.set(); b_in.wait(); os.write(1, b'C from a\\n')\n"
        "    a_out.set()\n"
        "def b():\n"
        "    a_in.wait()\n"
        "    with libraries_silenced():\n"
        "        b_in.set(); a_out.wait(); os.write(1, b'C from b\\n'); print('b python')\n"
        "ts = [threading.Thread(target=a), threading.Thread(target=b)]\n"
        "[t.start() for t in ts]; [t.join() for t in ts]\n"
        "print('end', flush=True); os.write(1, b'C end\\n')\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout == "before\npython stdout\nafter\nb python\nend\nC end\n"
    assert run.stderr == "python stderr\nC after\n"
