"""Reading footage: video files through OpenCV, image sequences through OpenCV or OpenImageIO.

A video's frames are numbered from 0 in decode order (or from ``first_frame``);
an image sequence keeps the numbers in its file names. Sequence patterns are
the ones users type: Nuke's ``frame.####.exr`` (one digit per ``#``), printf's
``frame.%04d.png``, Houdini's ``frame.$F4.jpg`` and ``@@@@`` (parsed by fileseq).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usdsprite.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")
_PATTERN = re.compile(r"#+|@+|%0?\d*d|\$F\d*")
_CV2_IMAGES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


@dataclass
class FootageFile:
    """Footage on disk: where it is, which frames it has, how large, how fast."""

    path: str
    frames: list[int]
    size: tuple[int, int]
    fps: float
    kind: str  # "video" or "sequence"
    files: dict[int, str] = field(default_factory=dict)
    first_frame: int = 0

    @property
    def frame_range(self) -> tuple[int, int]:
        return self.frames[0], self.frames[-1]


def is_sequence_pattern(path: str) -> bool:
    return bool(_PATTERN.search(Path(path).name))


def open_footage(path, first_frame: int = 0, fps: float | None = None) -> FootageFile:
    """Inspect footage without decoding it all. Errors name the file and what is wrong."""
    path = str(path)
    if is_sequence_pattern(path):
        return _open_sequence(path, fps)
    p = Path(path)
    if not p.exists():
        raise InputError("footage does not exist", path=path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(f"not a video ({', '.join(VIDEO_SUFFIXES)}) nor an image-sequence pattern "
                         "such as frame.####.exr, frame.%04d.png or frame.$F4.jpg", path=path)
    import cv2

    cap = cv2.VideoCapture(path)
    try:
        if not cap.isOpened():
            raise InputError("cannot open the video (unreadable or not a video)", path=path)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        rate = fps or float(cap.get(cv2.CAP_PROP_FPS)) or 24.0
        ok, _ = cap.read()
        if not ok or w <= 0 or h <= 0 or count <= 0:
            raise InputError("the video has no decodable frame", path=path)
    finally:
        cap.release()
    return FootageFile(path, list(range(first_frame, first_frame + count)), (w, h), rate, "video",
                       first_frame=first_frame)


def _open_sequence(pattern: str, fps: float | None) -> FootageFile:
    import fileseq

    try:
        seq = fileseq.findSequenceOnDisk(pattern, pad_style=fileseq.PAD_STYLE_HASH1, strictPadding=True)
    except (fileseq.FileSeqException, OSError, ValueError) as exc:
        raise InputError(f"no image sequence matches the pattern ({exc})", path=pattern) from None
    frames = [int(f) for f in seq.frameSet()]
    if not frames:
        raise InputError("no image sequence matches the pattern", path=pattern)
    missing = sorted(set(range(frames[0], frames[-1] + 1)) - set(frames))
    if missing:
        raise InputError(f"the sequence has gaps: frames {_ranges(missing)} are missing", path=pattern)
    files = {f: seq.frame(f) for f in frames}
    first = read_image(files[frames[0]], frames[0])
    return FootageFile(pattern, frames, (first.shape[1], first.shape[0]), fps or 24.0, "sequence", files)


def _ranges(numbers: list[int]) -> str:
    out, start, prev = [], numbers[0], numbers[0]
    for n in numbers[1:] + [None]:
        if n is not None and n == prev + 1:
            prev = n
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if n is not None:
            start = prev = n
    return ", ".join(out)


def read_image(path: str, frame: int) -> np.ndarray:
    """``uint8 (H, W)`` grey image of one frame (EXR and other HDR formats tone-mapped)."""
    if Path(path).suffix.lower() in _CV2_IMAGES:
        import cv2

        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"cannot read frame {frame}", path=path)
        return img
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(path)
    pixels = buf.get_pixels(oiio.FLOAT) if not buf.has_error else None
    if pixels is None or buf.has_error:
        raise InputError(f"cannot read frame {frame}: {_oiio_error(buf)}", path=path)
    rgb = pixels[..., :3] if pixels.shape[2] >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
    grey = rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
    grey = np.clip(np.nan_to_num(grey), 0, 1) ** (1 / 2.2)
    return (grey * 255 + 0.5).astype(np.uint8)


def _oiio_error(buf) -> str:
    try:
        text = buf.geterror() or "unknown OpenImageIO error"
    except UnicodeDecodeError:  # seen on damaged files: the message itself is not UTF-8
        text = "damaged file"
    return text.strip().splitlines()[0][:200] if text.strip() else "unknown OpenImageIO error"


def grey_frames(footage: FootageFile):
    """Yield ``(frame number, uint8 grey image)`` for every frame, in order."""
    if footage.kind == "sequence":
        for f in footage.frames:
            img = read_image(footage.files[f], f)
            if (img.shape[1], img.shape[0]) != footage.size:
                raise InputError(f"frame {f} is {img.shape[1]}x{img.shape[0]}, the sequence "
                                 f"{footage.size[0]}x{footage.size[1]}", path=footage.files[f])
            yield f, img
        return
    import cv2

    cap = cv2.VideoCapture(footage.path)
    try:
        for f in footage.frames:
            ok, img = cap.read()
            if not ok:
                raise InputError(f"the video ends at frame {f} of {footage.frames[0]}-"
                                 f"{footage.frames[-1]} (truncated?)", path=footage.path)
            yield f, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    finally:
        cap.release()
