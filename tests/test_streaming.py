"""Frames streamed to the tracker: the same pixels as decoding the footage from its start,
whatever the order they are asked in, and never more held than a chunk and the frames ahead."""

import numpy as np
import pytest

from test_vfr import FFMPEG, PHONE, _ffmpeg, _number, _phone
from usdsprite.formats.media import StreamedFrames, grey_frames, open_footage

needs_ffmpeg = pytest.mark.skipif(FFMPEG is None, reason="needs Debian's ffmpeg package")


def _walks(n):
    """The orders the tracker asks in: (previous, this) pairs forward, backward from a start,
    between keys, a pass over the footage again."""
    pairs = lambda order: [f for a, b in zip(order, order[1:]) for f in (a, b)]  # noqa: E731
    mid = n // 2
    return [pairs(list(range(n))),
            [mid] + pairs(list(range(mid, -1, -1))) + pairs(list(range(mid, n))),
            pairs(list(range(0, 30))) + pairs(list(range(29, 10, -1))) + pairs(list(range(40, n))),
            pairs(list(range(n - 1, -1, -1)))]


def _check(foot, truth, number, chunk=16, ahead=5):
    for colour in (False, True):
        for walk in _walks(len(truth)):
            frames = StreamedFrames(foot, colour=colour, ahead=ahead, chunk=chunk, on_demand=colour)
            most, taken = 0, set()
            for i in walk:
                assert number(frames[i]) == truth[i], (walk[:5], i)
                if colour and i not in taken:  # the model's look at each frame, once a pass
                    bgr = frames.colour(i)
                    assert bgr.ndim == 3 and abs(number(bgr[..., 1]) - truth[i]) <= 1
                    taken.add(i)
                most = max(most, frames.held())
            frames.join()
            assert most <= chunk + ahead + 2, most


@needs_ffmpeg
def test_a_video_streams_the_frames_decoding_gives(tmp_path):
    """H.264 with a keyframe every 12 frames: backward chunks start from seeks."""
    src = tmp_path / "long.mp4"
    _ffmpeg("-f", "lavfi", "-i", "color=c=black:s=160x120:r=24:d=4", "-vf", "geq=lum='16+2*N':cb=128:cr=128",
            "-c:v", "libx264", "-qp", "0", "-g", 12, "-pix_fmt", "yuv420p", "-frames:v", 96, src)
    foot = open_footage(src)
    decoded = [img for _, img in grey_frames(foot)]
    n = lambda img: int(round(float(np.median(img[:20, :20])) * 219 / 255 / 2))  # noqa: E731
    truth = [n(img) for img in decoded]
    assert truth == list(range(96))
    _check(foot, truth, n)


@needs_ffmpeg
def test_a_variable_rate_video_streams_its_grid(tmp_path):
    foot = open_footage(_phone(tmp_path, PHONE))
    _check(foot, foot.decoded, _number, chunk=6, ahead=3)


def test_an_image_sequence_streams_by_file(tmp_path):
    import cv2
    (tmp_path / "plates").mkdir()
    for f in range(1001, 1061):
        cv2.imwrite(str(tmp_path / "plates" / f"p.{f:04d}.png"), np.full((40, 60), 4 * (f - 1001), np.uint8))
    foot = open_footage(str(tmp_path / "plates" / "p.####.png"))
    _check(foot, list(range(60)), lambda img: int(img[0, 0]) // 4, chunk=7, ahead=2)


def test_a_decoding_error_reaches_the_reader(tmp_path):
    import cv2

    from usdsprite.errors import InputError
    (tmp_path / "plates").mkdir()
    for f in range(1, 11):
        cv2.imwrite(str(tmp_path / "plates" / f"p.{f:04d}.png"), np.zeros((40, 60), np.uint8))
    foot = open_footage(str(tmp_path / "plates" / "p.####.png"))
    (tmp_path / "plates" / "p.0007.png").write_bytes(b"not a png")
    frames = StreamedFrames(foot)
    assert frames[5] is not None
    with pytest.raises(InputError, match="p.0007.png"):
        frames[6]
