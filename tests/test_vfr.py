"""Variable-frame-rate video: refused with one line by track and render, not mis-numbered."""

import struct

import cv2
import numpy as np
import pytest

from usdsprite import errors
from usdsprite.formats.media import open_footage, video_sample_durations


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


def test_the_sample_table_is_read(videos):
    cfr, vfr, timescale, d = videos
    assert video_sample_durations(vfr) == ([(12, d), (6, 3 * d), (6, d)], timescale)
    assert open_footage(cfr).frames == list(range(24))
    cap = cv2.VideoCapture(str(vfr))  # the patched file still decodes, all 24 frames
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 24
    cap.release()


def test_variable_rate_is_refused_by_track_and_render(videos, cli, tmp_path):
    _, vfr, timescale, d = videos
    with pytest.raises(errors.InputError, match="variable frame rate"):
        open_footage(vfr)
    init = tmp_path / "init.json"
    init.write_text('{"frame": 0, "joints": {}}')
    code, _, err = cli("track", vfr, "--init", init, "-o", tmp_path / "src.usda", "--model", "none")
    assert code == errors.EXIT_INPUT
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "variable frame rate" in lines[0] and "vfr.mp4" in lines[0], err
    assert f"{1000 * d / timescale:.1f} to {3000 * d / timescale:.1f} ms" in lines[0]
    assert not (tmp_path / "src.usda").exists()


def test_render_refuses_a_source_whose_footage_is_variable_rate(videos, cli, tmp_path):
    from usdsprite.core.footage import Footage
    from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
    from usdsprite.formats.remap import write_remap_stage
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.match import MatchSettings, RemapResult
    _, vfr, _, _ = videos
    n = 24
    pos = np.random.default_rng(0).uniform(20, 100, (n, 15, 2))
    seq = SkeletonSequence(HUMAN15, np.arange(n), pos, np.ones((n, 15)), np.ones((n, 15), bool),
                           24, (160, 120))
    write_skeleton_stage(seq, tmp_path / "src.usda", footage=Footage(str(vfr), (0, n - 1), (160, 120), 24.0))
    write_skeleton_stage(seq, tmp_path / "tgt.usda")
    order = np.arange(n)
    result = RemapResult(seq.frames, seq.frames, order, np.zeros(n, np.float32), np.array([[0, n - 1]]),
                         np.array([[0, n - 1]]), MatchSettings(), {}, 24.0)
    write_remap_stage(result, tmp_path / "src.usda", tmp_path / "tgt.usda", tmp_path / "remap.usda")
    code, _, err = cli("render", tmp_path / "remap.usda", "-o", tmp_path / "out" / "s.####.exr")
    assert code == errors.EXIT_INPUT and "variable frame rate" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("out/*.exr"))


def test_decoding_checks_the_frame_times_in_any_container(videos, monkeypatch):
    """Past the MP4/MOV sample-table check (here switched off, as for another container),
    the frame times OpenCV decodes are checked against a constant rate as frames arrive."""
    from usdsprite.formats import media as fmt
    cfr, vfr, _, _ = videos
    monkeypatch.setattr(fmt, "_refuse_variable_rate", lambda path: None)
    assert len(list(fmt.grey_frames(fmt.open_footage(cfr)))) == 24
    assert len(list(fmt.color_frames(fmt.open_footage(cfr)))) == 24
    for frames in (fmt.grey_frames, fmt.color_frames):
        with pytest.raises(errors.InputError, match="variable frame rate video: frame 13 comes 125.0 ms after the one before, the first frames 41.7 ms apart"):
            list(frames(fmt.open_footage(vfr)))
