"""Variable-frame-rate and rotated video, as phones record it: frames placed on a
constant-rate grid by their timestamps, each footage frame showing the decoded frame a player
shows then, the same in tracking's and rendering's reads; rotation honoured as players do.
Videos patched here (the sample table) and made by Debian's ffmpeg."""

import shutil
import struct
import subprocess

import cv2
import numpy as np
import pytest

from usdsprite import errors
from usdsprite.formats.media import open_footage, video_sample_durations, video_times


def _write_mp4(path, n=24, fps=24):
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (160, 120))
    for i in range(n):
        img = np.full((120, 160, 3), 10 * i % 250, np.uint8)
        cv2.putText(img, str(i), (40, 80), cv2.FONT_HERSHEY_SIMPLEX, 1.5, (255, 255, 255), 3)
        out.write(img)
    out.release()


def _boxes(data, start, end):
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        yield kind, pos, pos + size
        pos += size


def _patch_stts(path, entries):
    """Rewrite the video track's time-to-sample table as ``entries`` (count, duration), fixing
    the sizes of the boxes around it (the movie box follows the media data, so no sample
    offset moves)."""
    data = bytearray(path.read_bytes())
    chain, start, end = [], 0, len(data)
    for want in (b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stts"):
        kind, a, b = next(x for x in _boxes(data, start, end) if x[0] == want)
        chain.append(a)
        start, end = a + 8, b
    mdat = next(x for x in _boxes(data, 0, len(data)) if x[0] == b"mdat")
    assert mdat[1] < chain[0], "the movie box must follow the media data"
    stts_at, old_size = chain[-1], struct.unpack(">I", data[chain[-1]:chain[-1] + 4])[0]
    body = b"\0\0\0\0" + struct.pack(">I", len(entries)) + b"".join(struct.pack(">II", *e) for e in entries)
    new = struct.pack(">I4s", 8 + len(body), b"stts") + body
    grow = len(new) - old_size
    data[stts_at:stts_at + old_size] = new
    for a in chain[:-1]:
        size = struct.unpack(">I", data[a:a + 4])[0]
        data[a:a + 4] = struct.pack(">I", size + grow)
    path.write_bytes(bytes(data))


@pytest.fixture
def videos(tmp_path):
    cfr, vfr = tmp_path / "cfr.mp4", tmp_path / "vfr.mp4"
    _write_mp4(cfr)
    _write_mp4(vfr)
    entries, timescale = video_sample_durations(vfr)
    assert len({d for _, d in entries}) == 1  # OpenCV writes a constant rate
    d = entries[0][1]
    _patch_stts(vfr, [(12, d), (6, 3 * d), (6, d)])
    return cfr, vfr, timescale, d


# --- made by ffmpeg, as phones and cameras make them ----------------------------------------

FFMPEG = shutil.which("ffmpeg")
needs_ffmpeg = pytest.mark.skipif(FFMPEG is None, reason="needs Debian's ffmpeg package")


def _ffmpeg(*args):
    subprocess.run([FFMPEG, "-loglevel", "error", "-y", *map(str, args)], check=True)


def _numbered(path, n=24, size="160x120", rate=24):
    """H.264 frames whose luma says their number (16 + 8 per frame), losslessly."""
    _ffmpeg("-f", "lavfi", "-i", f"color=c=black:s={size}:r={rate}:d={n / rate}", "-vf",
            "geq=lum='16+8*N':cb=128:cr=128", "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv420p",
            "-frames:v", n, path)


def _number(img) -> int:
    """Which frame of ``_numbered`` an image is (grey or BGR, video range expanded)."""
    return int(round(float(np.median(img[:20, :20])) / (8 * 255 / 219)))


def _phone(tmp_path, pts):
    """``_numbered`` frames at presentation times ``pts`` (seconds): a variable-rate MP4."""
    src = tmp_path / "numbered.mp4"
    _numbered(src, len(pts))
    expr = "+".join(f"eq(N,{k})*{t}" for k, t in enumerate(pts))
    out = tmp_path / "phone.mp4"
    _ffmpeg("-i", src, "-vf", f"setpts='({expr})/TB'", "-fps_mode", "vfr", "-c:v", "libx264", "-qp", "0",
            "-video_track_timescale", "90000", out)
    return out


#: 12 frames at 24 fps, 6 at 8 fps (a phone slowing in the dark), 6 at 24 again
PHONE = [k / 24 for k in range(12)] + [0.5 + k / 8 for k in range(6)] + [1.25 + k / 24 for k in range(6)]


@pytest.fixture
def phone(tmp_path):
    if FFMPEG is None:
        pytest.skip("needs Debian's ffmpeg package")
    return _phone(tmp_path, PHONE)




def _times(entries, timescale):
    """Presentation times of a sample table with no reordering, seconds."""
    durations = [d for c, d in entries for _ in range(c)]
    return np.r_[0, np.cumsum(durations)[:-1]] / timescale, sum(durations) / timescale


def _expected(times, end, fps):
    """Per grid frame, the decoded frame nearest its time (brute force)."""
    n = int(round(end * fps))
    return [int(np.argmin(np.abs(times - g / fps) + 1e-12 * np.arange(len(times)))) for g in range(n)]


def test_the_sample_table_is_read(videos):
    cfr, vfr, timescale, d = videos
    assert video_sample_durations(vfr) == ([(12, d), (6, 3 * d), (6, d)], timescale)
    times, end = video_times(vfr)
    assert np.allclose(times, _times([(12, d), (6, 3 * d), (6, d)], timescale)[0]) and end == 36 * d / timescale
    assert open_footage(cfr).frames == list(range(24)) and open_footage(cfr).decoded is None


@pytest.mark.parametrize("fps", [None, 24.0, 8.0, 30.0])
def test_variable_rate_frames_are_placed_on_a_grid_by_their_times(phone, fps):
    """Each footage frame shows the decoded frame nearest its grid time, in the sequential
    reads tracking does (grey and colour) and in render's random reads, backwards too."""
    from usdsprite.formats.media import VideoReader, color_frames, grey_frames
    times, end = video_times(phone)
    assert np.allclose(times, PHONE, atol=1e-4) and end == pytest.approx(1.5, abs=1e-3)
    foot = open_footage(phone, first_frame=1001, fps=fps)
    rate = fps or 24.0  # by default the steady rate: the frames' usual interval is 1/24 s
    assert foot.fps == pytest.approx(rate)
    want = _expected(np.array(PHONE), end, rate)
    assert foot.decoded == want and foot.frames == list(range(1001, 1001 + len(want)))
    assert [_number(img) for _, img in color_frames(foot)] == want
    assert [_number(img) for _, img in grey_frames(foot)] == want
    reader = VideoReader(foot)
    order = list(range(1001, 1001 + len(want)))[::-1][:10] + [1005, 1003, 1001 + len(want) // 2]
    assert [_number(reader.frame(f)) for f in order] == [want[f - 1001] for f in order]
    dropped = sorted(set(range(24)) - set(want))
    repeats = sum(a == b for a, b in zip(want, want[1:]))
    assert f"{len(dropped)} decoded frames dropped" in foot.note and f"{repeats} frames repeat" in foot.note
    if fps is None:  # at its own steady rate nothing is dropped, the slow stretch repeats
        assert not dropped and repeats == 12 and len(want) == 36


def test_track_and_render_follow_the_grid(phone, cli, tmp_path):
    """track says in one line how the frames were placed and records it on the stage;
    render shows each target frame's decoded frame, and refuses a video re-encoded since."""
    from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
    from usdsprite.formats.remap import write_remap_stage
    from usdsprite.formats.usdskel import read_skeleton_stage, write_skeleton_stage
    from usdsprite.match import MatchSettings, RemapResult
    import OpenImageIO as oiio
    vfr = phone
    foot = open_footage(vfr)
    init = tmp_path / "init.json"
    init.write_text('{"frame": 0, "joints": {' + ", ".join(
        f'"{n}": [{40 + 5 * k}, {20 + 4 * k}]' for k, n in enumerate(HUMAN15.names)) + "}}")
    code, out, err = cli("track", vfr, "--init", init, "-o", tmp_path / "src.usda", "--model", "none")
    assert code == 0, err
    line = [x for x in out.splitlines() if "variable frame rate" in x]
    assert len(line) == 1 and "placed on a 24 fps grid of 36" in line[0], out
    seq, footage = read_skeleton_stage(tmp_path / "src.usda")
    assert list(footage.decoded) == foot.decoded and seq.n_frames == 36
    code, _, err = cli("check", tmp_path / "src.usda")  # USD's validators and usdsprite's own
    assert code == 0, err
    n = seq.n_frames
    pick = np.r_[np.arange(20, 36), np.arange(0, 10)]  # on, then back to the start
    tgt = SkeletonSequence(HUMAN15, np.arange(1001, 1001 + len(pick)), seq.positions[pick],
                           np.ones((len(pick), 15)), np.ones((len(pick), 15), bool), 24, seq.image_size)
    write_skeleton_stage(tgt, tmp_path / "tgt.usda")
    result = RemapResult(tgt.frames, seq.frames[pick], pick, np.zeros(len(pick), np.float32),
                         np.array([[0, n - 1]]), np.array([[0, n - 1]]), MatchSettings(), {}, 24.0)
    write_remap_stage(result, tmp_path / "src.usda", tmp_path / "tgt.usda", tmp_path / "remap.usda")
    code, _, err = cli("render", tmp_path / "remap.usda", "-o", tmp_path / "out" / "s.####.exr")
    assert code == 0, err
    for k, p in enumerate(pick.tolist()):
        px = oiio.ImageBuf(str(tmp_path / "out" / f"s.{1001 + k:04d}.exr")).get_pixels(oiio.FLOAT)
        srgb = np.clip(px[..., :3], 0, 1) ** (1 / 2.2) * 255  # roughly back to the file's code values
        assert abs(_number(srgb) - foot.decoded[p]) <= 1
    _ffmpeg("-i", vfr, "-fps_mode", "cfr", "-r", 24, "-c:v", "libx264", tmp_path / "cfr.mp4")
    shutil.move(tmp_path / "cfr.mp4", vfr)  # re-encoded at a constant rate since
    code, _, err = cli("render", tmp_path / "remap.usda", "-o", tmp_path / "again" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "track it again" in err and len(err.strip().splitlines()) == 1


def test_decoding_checks_the_frame_times_in_any_container(videos, monkeypatch):
    """Without a sample table to place frames by (another container; here switched off),
    the frame times OpenCV decodes are checked against a constant rate as frames arrive."""
    from usdsprite.formats import media as fmt
    cfr, vfr, _, _ = videos
    monkeypatch.setattr(fmt, "video_times", lambda path: None)
    assert len(list(fmt.grey_frames(fmt.open_footage(cfr)))) == 24
    assert len(list(fmt.color_frames(fmt.open_footage(cfr)))) == 24
    for frames in (fmt.grey_frames, fmt.color_frames):
        with pytest.raises(errors.InputError, match="variable frame rate video: frame 13 comes 125.0 ms after the one before, the first frames 41.7 ms apart"):
            list(frames(fmt.open_footage(vfr)))


@needs_ffmpeg
@pytest.mark.parametrize("rotation", [90, 180, 270])
def test_a_rotated_video_is_read_upright_as_ffmpeg_shows_it(tmp_path, rotation):
    """A phone's rotation metadata: the footage is the size and the pixels ffmpeg's own
    player shows (it turns frames upright), for tracking's reads and render's."""
    from usdsprite.formats.media import VideoReader, color_frames
    src = tmp_path / "plain.mp4"
    _ffmpeg("-f", "lavfi", "-i", "testsrc2=s=160x120:r=24:d=1", "-c:v", "libx264", "-qp", "0",
            "-pix_fmt", "yuv444p", src)
    rotated = tmp_path / f"rot{rotation}.mp4"
    _ffmpeg("-display_rotation", rotation, "-i", src, "-c", "copy", rotated) if _has_display_rotation() \
        else _ffmpeg("-i", src, "-c", "copy", "-metadata:s:v:0", f"rotate={rotation}", rotated)
    shown = tmp_path / "shown.png"
    _ffmpeg("-i", rotated, "-frames:v", 1, shown)  # what a player shows: ffmpeg turns it upright
    upright = cv2.imread(str(shown))
    foot = open_footage(rotated)
    assert foot.size == (upright.shape[1], upright.shape[0])
    assert foot.size == ((120, 160) if rotation in (90, 270) else (160, 120))
    first = next(color_frames(foot))[1]
    assert np.abs(first.astype(int) - upright).mean() < 2
    assert np.abs(VideoReader(foot).frame(0).astype(int) - upright).mean() < 2


def _has_display_rotation() -> bool:
    out = subprocess.run([FFMPEG, "-h", "full"], capture_output=True, text=True).stdout
    return "display_rotation" in out


@pytest.mark.shared
def test_the_shared_two_people_clip_is_placed_on_its_grid():
    """It stalls 200 ms once: at its steady 30 fps every frame is kept and the stall repeats."""
    from conftest import shared_path
    from usdsprite.formats.media import grey_frames
    path = shared_path("video", "two_people") / "demo_skeleton.mp4"
    times, end = video_times(path)
    foot = open_footage(path)
    assert foot.fps == 30.0 and len(times) == 72 and len(foot.frames) == round(end * 30)
    assert sorted(set(foot.decoded)) == list(range(72))  # none dropped
    assert "0 decoded frames dropped" in foot.note and "5 frames repeat" in foot.note
    assert sum(1 for _ in grey_frames(foot)) == len(foot.frames)
