"""Reading footage: video files through OpenCV, image sequences through OpenCV or OpenImageIO.

A video's frames are numbered from 0 in decode order (or from ``first_frame``);
an image sequence keeps the numbers in its file names. Sequence patterns are
the ones users type: Nuke's ``frame.####.exr`` (one digit per ``#``), printf's
``frame.%04d.png``, Houdini's ``frame.$F4.jpg`` and ``@@@@`` (parsed by fileseq).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usdsprite.core.footage import constant_rate_grid, grid_note, is_variable, steady_rate
from usdsprite.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")
_PATTERN = re.compile(r"#+|@+|%0?(\d*)d|\$F(\d*)")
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
    #: a variable-rate video on a constant-rate grid: per frame, the decoded frame it shows
    #: (presentation order); None when frames are decoded one per frame
    decoded: list[int] | None = None
    note: str = ""  #: one line on how the frames were placed on the grid, when they were

    @property
    def frame_range(self) -> tuple[int, int]:
        return self.frames[0], self.frames[-1]

    def part(self, start: int, stop: int | None = None) -> "FootageFile":
        """Frames ``start`` to ``stop`` (indices, ``stop`` exclusive) as footage of their own,
        numbered and decoded as here."""
        frames = self.frames[start:stop]
        return FootageFile(self.path, frames, self.size, self.fps, self.kind,
                           {f: self.files[f] for f in frames} if self.files else {},
                           self.first_frame, self.decoded[start:stop] if self.decoded else None,
                           self.note)

    def span(self, first: int, last: int) -> "FootageFile":
        """Frame numbers ``first`` to ``last`` (inclusive, within the footage)."""
        if first > last or first < self.frames[0] or last > self.frames[-1]:
            raise InputError(f"frames {first}-{last} are not within the footage's "
                             f"{self.frames[0]}-{self.frames[-1]}", path=self.path)
        return self.part(self.frames.index(first), self.frames.index(last) + 1)


def is_sequence_pattern(path: str) -> bool:
    return bool(_PATTERN.search(Path(path).name))


def frame_path(pattern: str, frame: int) -> Path:
    """``out/sprite.####.exr`` (one digit per #), ``%04d``, ``$F4`` or ``@@@@`` filled with ``frame``."""
    from usdsprite.errors import OutputError

    m = list(_PATTERN.finditer(pattern))
    if not m:
        raise OutputError("the output needs a frame pattern such as out/sprite.####.exr", path=pattern)
    tok = m[-1]
    text = tok.group(0)
    digits = len(text) if text[0] in "#@" else int(tok.group(1) or tok.group(2) or 1)
    return Path(pattern[:tok.start()] + f"{frame:0{digits}d}" + pattern[tok.end():])


def pattern_glob(path) -> str:
    """A glob for every file of a frame pattern (the name itself when it is no pattern)."""
    return _PATTERN.sub("*", Path(path).name)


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

    cap = cv2.VideoCapture(path)  # OpenCV turns frames upright as the rotation metadata says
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
    timing = video_times(path)
    if timing is not None and is_variable(timing[0]):
        times, end = timing
        if len(times) != count:
            raise InputError(f"the video's sample table has {len(times)} frames, its decoder "
                             f"{count}: " + _CONSTANT_RATE, path=path)
        rate = fps or steady_rate(times)
        decoded = constant_rate_grid(times, end, rate)
        frames = list(range(first_frame, first_frame + len(decoded)))
        return FootageFile(path, frames, (w, h), rate, "video", first_frame=first_frame,
                           decoded=decoded.tolist(), note=grid_note(decoded, len(times), rate, first_frame))
    return FootageFile(path, list(range(first_frame, first_frame + count)), (w, h), rate, "video",
                       first_frame=first_frame)


def _boxes(f, start: int, end: int):
    """ISO base media (MP4, MOV) boxes between two offsets: (type, payload start, payload end)."""
    import struct
    pos = start
    while pos + 8 <= end:
        f.seek(pos)
        size, kind = struct.unpack(">I4s", f.read(8))
        head = 8
        if size == 1:
            size = struct.unpack(">Q", f.read(8))[0]
            head = 16
        elif size == 0:
            size = end - pos
        if size < head or pos + size > end:
            return
        yield kind.decode("latin-1"), pos + head, pos + size
        pos += size


def _video_tables(path) -> dict | None:
    """The video track's ``stts`` (decode durations) and ``ctts`` (composition offsets)
    tables of an MP4 / MOV file, as ``[(count, value), ...]``, and its ``timescale``; None for
    other containers or when not found."""
    import struct
    try:
        with open(path, "rb") as f:
            end = os.fstat(f.fileno()).st_size
            moov = next((b for b in _boxes(f, 0, end) if b[0] == "moov"), None)
            for kind, a, b in _boxes(f, moov[1], moov[2]) if moov else ():
                if kind != "trak":
                    continue
                mdia = next((x for x in _boxes(f, a, b) if x[0] == "mdia"), None)
                if not mdia:
                    continue
                parts = {k: (x, y) for k, x, y in _boxes(f, mdia[1], mdia[2])}
                if "hdlr" not in parts or "mdhd" not in parts or "minf" not in parts:
                    continue
                f.seek(parts["hdlr"][0] + 8)
                if f.read(4) != b"vide":
                    continue
                f.seek(parts["mdhd"][0])
                version = f.read(1)[0]
                f.seek(parts["mdhd"][0] + (20 if version == 1 else 12))
                timescale = struct.unpack(">I", f.read(4))[0]
                minf = {k: (x, y) for k, x, y in _boxes(f, *parts["minf"])}
                stbl = {k: (x, y) for k, x, y in _boxes(f, *minf["stbl"])} if "stbl" in minf else {}
                if "stts" not in stbl:
                    continue
                out = {"timescale": timescale, "ctts": []}
                for name in ("stts", "ctts"):
                    if name not in stbl:
                        continue
                    f.seek(stbl[name][0])
                    signed = f.read(1)[0] == 1 and name == "ctts"
                    f.seek(stbl[name][0] + 4)
                    n = struct.unpack(">I", f.read(4))[0]
                    if n > (stbl[name][1] - stbl[name][0] - 8) // 8:
                        return None
                    data = f.read(8 * n)
                    out[name] = [struct.unpack(">Ii" if signed else ">II", data[8 * i:8 * i + 8])
                                 for i in range(n)]
                return out
    except (OSError, struct.error, IndexError, TypeError):
        return None
    return None


def video_sample_durations(path) -> tuple[list[tuple[int, int]], int] | None:
    """The video track's ``stts`` table of an MP4 / MOV file: ``[(count, duration), ...]`` in
    ``timescale`` units, and that timescale; None for other containers or when not found."""
    tables = _video_tables(path)
    return None if tables is None else (tables["stts"], tables["timescale"])


def video_times(path) -> tuple[np.ndarray, float] | None:
    """Every frame's presentation time of an MP4 / MOV's video track, in seconds from the
    first, ascending (the order frames decode in), and the track's end (the last frame's
    time plus its duration); None for other containers."""
    tables = _video_tables(path)
    if tables is None or not tables["timescale"]:
        return None
    durations = np.concatenate([np.full(c, d, np.int64) for c, d in tables["stts"]] or [np.zeros(0, np.int64)])
    if not len(durations):
        return None
    dts = np.r_[0, np.cumsum(durations)[:-1]]
    offsets = np.concatenate([np.full(c, o, np.int64) for c, o in tables["ctts"]] or [np.zeros(0, np.int64)])
    pts = dts + (offsets[:len(dts)] if len(offsets) >= len(dts) else 0)
    order = np.argsort(pts, kind="stable")
    pts = pts[order] - pts.min()
    end = float(pts[-1] + durations[order[-1]]) / tables["timescale"]
    return pts / tables["timescale"], end


_CONSTANT_RATE = ("convert it to a constant rate first (ffmpeg -i IN -fps_mode cfr -r RATE OUT.mp4) "
                  "or to an image sequence")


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
    return FootageFile(pattern, frames, _image_size(files[frames[0]], frames[0]), fps or 24.0,
                       "sequence", files)


def _image_size(path: str, frame: int) -> tuple[int, int]:
    """Width and height from the file's header (the display window for EXR)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise InputError(f"cannot read frame {frame}: {_oiio_error(None)}", path=path)
    spec = inp.spec()
    inp.close()
    return spec.full_width or spec.width, spec.full_height or spec.height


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
    import OpenImageIO as oiio

    try:
        text = (buf.geterror() if buf is not None else oiio.geterror()) or "unknown OpenImageIO error"
    except UnicodeDecodeError:  # seen on damaged files: the message itself is not UTF-8
        text = "damaged file"
    return text.strip().splitlines()[0][:200] if text.strip() else "unknown OpenImageIO error"


class _Clock:
    """Checks, as a video decodes, that its frames come evenly spaced (what frame numbers
    assume; the sample-table check at open covers MP4 and MOV, this any container): every
    frame's interval against the first one's, within half of it."""

    def __init__(self, cap, path: str):
        self.cap, self.path = cap, path
        self.last = self.step = None
        self.off = False

    def check(self, frame: int) -> None:
        import cv2
        if self.off:
            return
        ms = float(self.cap.get(cv2.CAP_PROP_POS_MSEC))
        last, self.last = self.last, ms
        if last is None:
            return
        gap = ms - last
        if self.step is None:
            self.step = gap
            self.off = gap <= 0  # the backend gives no timestamps
            return
        if abs(gap - self.step) > self.step / 2:
            raise InputError(f"variable frame rate video: frame {frame} comes {gap:.1f} ms after the "
                             f"one before, the first frames {self.step:.1f} ms apart; "
                             + _CONSTANT_RATE, path=self.path)


def color_frames(footage: FootageFile):
    """Yield ``(frame number, uint8 BGR image)`` for every frame, in order."""
    for f, (_, bgr) in zip(footage.frames, _frames_from(footage, 0, True, None, grey=False)):
        yield f, bgr


def _on_grid(cap, footage: FootageFile):
    """``(frame number, image)`` of every footage frame from ``cap``: the decoded frames one
    per frame, their times checked to be even (:class:`_Clock`); or, for a variable-rate
    video on a grid, each frame's decoded frame (skipping those dropped, repeating as a copy
    those repeated)."""
    clock = None if footage.decoded else _Clock(cap, footage.path)
    read, img = -1, None
    for i, f in enumerate(footage.frames):
        want = footage.decoded[i] if footage.decoded else i
        if want == read:
            yield f, img.copy()
            continue
        while read < want:
            ok, img = cap.read()
            if not ok:
                raise InputError(f"the video ends at frame {f} of {footage.frames[0]}-"
                                 f"{footage.frames[-1]} (truncated?)", path=footage.path)
            read += 1
        if clock is not None:
            clock.check(f)
        yield f, img


class VideoReader:
    """Any frame of a video by its footage frame number. A constant-rate video seeks; a
    variable-rate one on a grid reads on from where it is (OpenCV's seeks count frames at
    the average rate, wrong for uneven ones), from the start again for an earlier frame."""

    def __init__(self, footage: FootageFile):
        self.foot, self.cap, self.read, self.last = footage, None, -1, None

    def frame(self, frame: int) -> np.ndarray | None:
        """BGR uint8, or None if it does not decode."""
        import cv2

        i = frame - self.foot.first_frame
        if self.foot.decoded is None:
            if self.cap is None:
                self.cap = cv2.VideoCapture(self.foot.path)
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, i)
            ok, img = self.cap.read()
            return img if ok else None
        want = self.foot.decoded[i]
        if self.cap is None or want < self.read:
            self.close()
            self.cap, self.read = cv2.VideoCapture(self.foot.path), -1
        while self.read < want:
            ok, self.last = self.cap.read()
            if not ok:
                return None
            self.read += 1
        return self.last.copy()

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None


def grey_frames(footage: FootageFile):
    """Yield ``(frame number, uint8 grey image)`` for every frame, in order."""
    for f, (grey, _) in zip(footage.frames, _frames_from(footage, 0, False, _luma_of(footage))):
        yield f, grey


def _luma_of(footage: FootageFile):
    """The luma mapping of a video's unconverted frames (:func:`_luma_mapping`), or None."""
    if footage.kind != "video":
        return None
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # "treated as 8UC1"
    cap = cv2.VideoCapture(footage.path)
    cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
    ok, first = cap.read()
    cap.release()
    return _luma_mapping(footage.path, first) if ok else None


def _luma_mapping(path: str, raw: np.ndarray):
    """How OpenCV's unconverted frame maps to grey, or None if it is not a luma plane.

    For 8-bit 4:2:0 video (most H.264) OpenCV hands out the decoder's luma plane when
    asked not to convert to BGR, which skips the colour conversion and the grey one
    after it. The plane is usually studio range (16-235); the first frame, decoded
    both ways, gives the linear map to the converted grey, and any other pixel format
    (a poor fit) falls back to converting.
    """
    import cv2

    if raw is None or raw.ndim != 2 or raw.dtype != np.uint8:
        return None
    cap = cv2.VideoCapture(path)
    ok, bgr = cap.read()
    cap.release()
    if not ok or bgr.shape[:2] != raw.shape:
        return None
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).ravel()[::97].astype(np.float64)
    y = raw.ravel()[::97].astype(np.float64)
    if y.std() < 1:
        return None
    scale, offset = np.polyfit(y, grey, 1)
    if np.abs(scale * y + offset - grey).mean() > 2.0:
        return None
    return float(scale), float(offset)


#: Frames :class:`StreamedFrames` decodes ahead of the reader going forward.
AHEAD = 32
#: Bytes of frames :class:`StreamedFrames` decodes at once for a pass going back.
CHUNK_BYTES = 384 << 20


def frame_bytes(footage: FootageFile, colour: bool) -> int:
    """What one decoded frame holds: its grey image, and its BGR one with ``colour``."""
    w, h = footage.size
    return w * h * (4 if colour else 1)


def _frames_from(footage: FootageFile, start: int, colour: bool, luma, grey: bool = True):
    """``(grey, BGR or None)`` of footage frames ``start``, ``start + 1`` ... in order: a
    sequence's files read by number, a video sought to ``start`` and decoded on (a
    variable-rate one read from its first frame, as :class:`VideoReader` does). With
    ``colour`` and not ``grey``, the grey image is None (not converted)."""
    import cv2

    if footage.kind == "sequence":
        for f in footage.frames[start:]:
            path = footage.files[f]
            bgr = None
            g = None
            if colour:
                bgr = cv2.imread(path, cv2.IMREAD_COLOR) if Path(path).suffix.lower() in _CV2_IMAGES else None
                if bgr is None:
                    g = read_image(path, f)
                    bgr = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
                elif grey:
                    g = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
            else:
                g = read_image(path, f)
            shape = (bgr if g is None else g).shape
            if (shape[1], shape[0]) != footage.size:
                raise InputError(f"frame {f} is {shape[1]}x{shape[0]}, the sequence "
                                 f"{footage.size[0]}x{footage.size[1]}", path=path)
            yield (g if grey else None), bgr
        return
    raw = not colour and luma is not None
    cap = cv2.VideoCapture(footage.path)
    if raw:
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
    try:
        # a grid's frames name their decoded frames, read on from the first; a constant rate
        # seeks to the frame's own (frame numbers count decoded frames from first_frame)
        if not footage.decoded and footage.frames[start] != footage.first_frame:
            cap.set(cv2.CAP_PROP_POS_FRAMES, footage.frames[start] - footage.first_frame)
        pieces = _on_grid(cap, footage.part(start))
        for f, img in pieces:
            if (img.shape[1], img.shape[0]) != footage.size:
                raise InputError(f"frame {f} is {img.shape[1]}x{img.shape[0]}, the footage "
                                 f"{footage.size[0]}x{footage.size[1]}", path=footage.path)
            if raw:
                yield cv2.convertScaleAbs(img, alpha=luma[0], beta=luma[1]), None
            else:
                yield (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey else None), (img if colour else None)
    finally:
        cap.release()


class StreamedFrames:
    """The grey (and with ``colour`` the BGR) frames of footage by index, decoded as they
    are asked for, in memory that does not grow with the footage's length.

    Going forward, a background thread decodes ahead of the reader (``ahead`` frames; with
    ``on_demand`` only the frame asked for, so that the landmark model's two threads have
    both cores), and frames more than one behind the reader are let go. Going back (a pass
    from a start frame towards the footage's first, or from a key back to the one before),
    the chunk of frames before the one asked for (``CHUNK_BYTES`` of them) is decoded at
    once, from a seek, and the reader goes down through it. So tracking holds about
    ``ahead`` frames and one chunk, whatever the length; a pass that goes over the footage
    again decodes it again. A decoding error is raised to the reader.
    """

    def __init__(self, footage: FootageFile, colour: bool = False, ahead: int = AHEAD,
                 on_demand: bool = False, chunk: int | None = None):
        import threading

        self.foot, self._n = footage, len(footage.frames)
        self._with_colour, self._ahead, self._on_demand = colour, ahead, on_demand
        self._chunk = chunk or max(8, min(self._n, CHUNK_BYTES // frame_bytes(footage, colour)))
        self._grey: dict[int, np.ndarray] = {}
        self._bgr: dict[int, np.ndarray] = {}
        self._cond = threading.Condition()
        self._job = 0                 # the worker's job; another number cancels it
        self._span = (0, 0)           # the frames the current job decodes
        self._next = 0                # the next frame it decodes
        self._forward = True          # the job runs ahead of the reader (else: a chunk back)
        self._wanted = -1             # the frame the reader waits for
        self._last: int | None = None
        self._back = False            # the reader goes down through the frames
        self._error: BaseException | None = None
        self._thread = None
        self.decoded = 0              #: frames decoded so far (a pass going over them again counts again)
        self._luma = None if colour else _luma_of(footage)

    def __len__(self) -> int:
        return self._n

    def _start(self, first: int, stop: int, forward: bool) -> None:
        import threading

        self._job += 1
        self._span, self._next, self._forward = (first, stop), first, forward
        job = self._job
        self._thread = threading.Thread(target=self._work, args=(job, first, stop, forward), daemon=True)
        self._thread.start()

    def _work(self, job: int, first: int, stop: int, forward: bool) -> None:
        try:
            source = _frames_from(self.foot, first, self._with_colour, self._luma)
            for j in range(first, stop):
                with self._cond:
                    while (self._job == job and forward
                           and j > self._wanted + (0 if self._on_demand else self._ahead)):
                        self._cond.wait()
                    if self._job != job:
                        return
                grey, bgr = next(source)
                with self._cond:
                    if self._job != job:
                        return
                    self._grey[j] = grey
                    if bgr is not None:
                        self._bgr[j] = bgr
                    self._next = j + 1
                    self.decoded += 1
                    self._cond.notify_all()
        except StopIteration:
            with self._cond:
                self._error = InputError(f"the footage ends at frame {self.foot.frames[j]} of "
                                         f"{self.foot.frames[0]}-{self.foot.frames[-1]} (truncated?)",
                                         path=self.foot.path)
                self._cond.notify_all()
        except BaseException as exc:  # handed to the reader
            with self._cond:
                self._error = exc
                self._cond.notify_all()

    def _fetch(self, i: int) -> None:
        """Wait until frame ``i`` is held, starting the job that brings it, and let go of
        the frames the reader has passed."""
        if not 0 <= i < self._n:
            raise IndexError(i)
        with self._cond:
            if self._last is not None and i != self._last:  # the same frame again keeps the way
                self._back = i < self._last
            self._last, back = i, self._back
            if i not in self._grey:
                first, stop = self._span
                coming = (first <= i < stop and self._next <= i and self._error is None
                          and (not self._forward or i <= self._next + self._ahead + 1))
                if not coming:
                    if back:
                        self._start(max(0, i - self._chunk + 1), i + 1, forward=False)
                    else:
                        self._start(i, self._n, forward=True)
            self._wanted = i
            self._cond.notify_all()
            while i not in self._grey:
                if self._error is not None:
                    raise self._error
                self._cond.wait()
            passed = ([k for k in self._grey if k > i + 1] if back
                      else [k for k in self._grey if k < i - 1])
            for k in passed:
                del self._grey[k]
                self._bgr.pop(k, None)

    def __getitem__(self, i: int) -> np.ndarray:
        self._fetch(i)
        return self._grey[i]

    def colour(self, i: int) -> np.ndarray:
        """Frame ``i`` in colour (BGR), once: it is let go of after this."""
        self._fetch(i)
        with self._cond:
            if i not in self._bgr:  # taken before: decode it again
                self._grey.pop(i, None)
                self._start(i, i + 1, forward=False)
                while i not in self._bgr:
                    if self._error is not None:
                        raise self._error
                    self._cond.wait()
            return self._bgr.pop(i)

    def held(self) -> int:
        """Frames held now."""
        with self._cond:
            return len(self._grey)

    def join(self) -> None:
        """Stop the decoder, re-raising its error."""
        with self._cond:
            self._job += 1
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            raise self._error
