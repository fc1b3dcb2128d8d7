"""``usdsprite render``: the remap and the source footage in, an EXR sequence out.

For every output frame (``start + k`` for target frame k) the plan names the source
frames it is made of (one for a cut, two while a crossfade runs), each a frame of one take
of the source, read from that take's footage and matte, and a key that
identifies the result; a frame already on disk with the same key is complete and
skipped, so an interrupted farm task resumes where it stopped. A pure retime of
EXR sources keeps the pixels byte for byte (OpenImageIO's ``copy_image``); a
matte, a crossfade or a change of compression or type re-encodes.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field, replace
from glob import escape as glob_escape
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

import usdsprite
from usdsprite.errors import InputError, OutputError, UsageError
from usdsprite.io.atomic import output_folder
from usdsprite.io.locks import sequence_lock
from usdsprite.formats.media import VideoReader, frame_path
from usdsprite.formats import colour
from usdsprite.render import exr

TRANSITIONS = ("cut", "crossfade", "flow")
PLACES = ("source", "target")


PIZ_ENCODERS = ("usdsprite", "openexr")


@dataclass(frozen=True)
class RenderSettings:
    """How the EXR sequence is written."""

    start: int | None = field(default=None, metadata={
        "doc": "frame number of the first output frame; None: the remap's first target frame, so "
               "that every file's number is the target frame it shows"})
    compression: str | None = field(
        default=None, metadata={"doc": "EXR compression; None keeps an EXR source's (and zip otherwise)"})
    half: bool = field(default=True, metadata={"doc": "half floats (else 32-bit float) when re-encoding"})
    transition: str = field(default="cut", metadata={
        "doc": "at jumps: cut, crossfade, or flow (an optical-flow blend of both sides)"})
    transition_frames: int = field(default=4, metadata={"doc": "length of a crossfade or flow blend, frames"})
    multipart: bool = field(default=False, metadata={
        "doc": "with a matte: a beauty part (RGB) and a matte part (A) instead of premultiplied RGBA"})
    reproducible: bool = field(default=False, metadata={
        "doc": "the same bytes every run: the files' DateTime is $SOURCE_DATE_EPOCH (or 1970-01-01) "
               "instead of now (SOURCE_DATE_EPOCH alone does it too)"})
    follow_links: bool = field(default=False, metadata={
        "doc": "write through output frames that are symbolic links to places outside the "
               "output folder (else refused)"})
    input_colorspace: str | None = field(default=None, metadata={
        "doc": "colour space of the footage (an OCIO name); None: what the source stage records, "
               "else what each file declares (video: sRGB-encoded Rec.709)"})
    output_colorspace: str = field(default=colour.DEFAULT_OUTPUT, metadata={
        "doc": "colour space of the EXRs' pixels (an OCIO name: lin_rec709_scene, ACEScg, ...)"})
    place: str = field(default="source", metadata={
        "doc": "where each frame goes: source (where it was filmed, the plate's pixels as they "
               "are: a pure retime of EXRs is a copy) or target (moved and scaled so that the "
               "source skeleton's root and size land on the target's, matte included, over a "
               "smoothed path; the display window is the target's image)"})
    piz_encoder: str = field(default="usdsprite", metadata={
        "doc": "who encodes PIZ: usdsprite (OpenEXR's bytes, faster; OpenEXR's own outside the "
               "OpenEXR releases it was checked against) or openexr (the library's own)"})

    def __post_init__(self):
        colour.resolve(self.output_colorspace)
        if self.input_colorspace is not None:
            colour.resolve(self.input_colorspace)
        wrong = None if self.compression is None else exr.unknown_compression(self.compression)
        if wrong:
            raise InputError(wrong)
        if self.piz_encoder not in PIZ_ENCODERS:
            raise InputError(f"unknown PIZ encoder {self.piz_encoder!r}; one of {', '.join(PIZ_ENCODERS)}")
        if self.place not in PLACES:
            raise InputError(f"place must be one of {', '.join(PLACES)}, got {self.place!r}")
        if self.transition not in TRANSITIONS:
            raise InputError(f"transition must be one of {', '.join(TRANSITIONS)}")
        if self.transition_frames < 1:
            raise InputError("transition_frames must be at least 1")


@dataclass(frozen=True)
class FramePlan:
    out_frame: int
    target_frame: int
    sources: tuple[tuple[int, int, float], ...]  # (take, the take's frame, weight)
    cost: float
    segment: str
    key: str
    placement: tuple = ()  # 9 floats, row by row: the target placement of this frame
    matrices: tuple = ()  # with --place target: the matrix (9 floats) each source is moved by


def _date_stamp(reproducible: bool) -> str:
    """The DateTime to write (EXR ``capDate``), or "" for now: ``$SOURCE_DATE_EPOCH`` when set."""
    import time
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None and not reproducible:
        return ""
    try:
        seconds = int(epoch) if epoch is not None else 0
    except ValueError:
        raise InputError(f"SOURCE_DATE_EPOCH must be whole seconds, got {epoch!r}") from None
    return time.strftime("%Y:%m:%d %H:%M:%S", time.gmtime(seconds))


def effective_settings(settings: RenderSettings, foot, space: str | None) -> dict:
    """The settings as they act on this footage (what the EXRs record and the resume key
    covers): the compression really used and the colour spaces resolved, so a rerun that
    leaves a default unsaid resumes like one that spells it out."""
    out = asdict(settings)
    del out["follow_links"]  # where frames may go, not what they hold
    del out["piz_encoder"]  # who encodes, not what: both write the same pixels
    if out["compression"] is None:
        first = foot.files[foot.frames[0]] if foot.kind == "sequence" else ""
        out["compression"] = "source's" if first.lower().endswith(".exr") else "zip"
    out["output_colorspace"] = colour.resolve(settings.output_colorspace)
    out["input_colorspace"] = colour.resolve(space) if space else "as each file declares"
    return out


def _file_identity(path) -> tuple:
    """What changes when a file's content does: its real path, size and modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return (str(path), None)
    return (os.path.realpath(path), st.st_size, st.st_mtime_ns)


def source_identity(foots, mattes):
    """``(take, frame) -> tuple`` naming the files a source frame's pixels come from (the
    frame's file or the video, and its matte), for the resume key; ``foots`` and ``mattes``
    (patterns, "" for none) per take."""
    def identity(take: int, frame: int) -> tuple:
        foot = foots[take]
        pixels = foot.files[frame] if foot.kind == "sequence" else foot.path
        out = _file_identity(pixels)
        if mattes[take]:
            out += _file_identity(frame_path(mattes[take], frame))
        return out
    return identity


def plan(remap, footage_frames, settings: RenderSettings, effective: dict | None = None,
         identity=None, only=None) -> list[FramePlan]:
    """What every output frame is made of, with its completion key: a hash of the remap's
    and the render's settings, the version, the frame's sources and weights, and (with
    ``identity``) what the source files are, so changed plates are rendered again.
    ``footage_frames``: the frame numbers each take's footage has, per take; ``identity``:
    ``(take, frame) -> tuple``. ``only``: the output frame numbers wanted (a farm chunk);
    the others are not planned."""
    src = remap.source_frames
    takes = remap.source_takes
    have = [set(int(f) for f in frames) for frames in footage_frames]
    outside = [k for k, (w, s) in enumerate(zip(takes.tolist(), src.tolist())) if s not in have[w]]
    if outside:
        k = outside[0]
        w = int(takes[k])
        of = f" of take {remap.takes[w].name!r}" if len(remap.takes) > 1 else ""
        raise InputError(f"the remap points outside the footage: target frame "
                         f"{int(remap.target_frames[k])} shows source frame {int(src[k])}{of}, the "
                         f"footage has {min(have[w])}-{max(have[w])}", path=remap.path)
    segs = [(int(w), int(a), int(b)) for w, (a, b) in zip(remap.segment_takes.tolist(), remap.segments)]
    base = hashlib.sha256(json.dumps({"remap": remap.settings, "render": effective or asdict(settings),
                                      "version": usdsprite.__version__}, sort_keys=True).encode())
    max_skip = int(remap.settings.get("max_skip", 3))  # what the matcher called playing on
    jumps = [k for k in range(1, len(src)) if takes[k] != takes[k - 1]
             or not 0 <= src[k] - src[k - 1] <= max_skip]
    fade: dict[int, tuple[int, int, float]] = {}
    fade_from: dict[int, int] = {}  # the last target position of the old shot, per faded frame
    if settings.transition in ("crossfade", "flow"):
        n = settings.transition_frames
        for k in jumps:
            w = int(takes[k - 1])
            for i in range(n):
                old = int(src[k - 1]) + 1 + i  # where the old shot would have gone on
                if k + i < len(src) and old in have[w]:
                    fade[k + i] = (w, old, 1 - (i + 1) / (n + 1))
                    fade_from[k + i] = k - 1
    places = remap.placement
    if settings.place == "target" and places is None:
        raise InputError("the remap records no placement (it was matched by an older usdsprite): "
                         "match again, or render with --place source", path=remap.path)
    flat = (lambda m: tuple(round(float(v), 9) for v in np.asarray(m).ravel()))
    out = []
    for k, (t, w, s) in enumerate(zip(remap.target_frames.tolist(), takes.tolist(), src.tolist())):
        if only is not None and settings.start + k not in only:
            continue
        sources = ((w, s, 1.0),) if k not in fade else ((w, s, 1 - fade[k][2]), fade[k])
        seg = next((f"{a}-{b}" for sw, a, b in segs if sw == w and a <= s <= b), "")
        placement = flat(places[k]) if places is not None else ()
        matrices = ()
        if settings.place == "target":
            matrices = (placement,) + ((flat(places[fade_from[k]]),) if k in fade else ())
        h = base.copy()
        h.update(repr((k, sources, matrices)).encode())
        if identity is not None:
            h.update(repr([identity(w, f) for w, f, _ in sources]).encode())
        out.append(FramePlan(settings.start + k, int(t), sources, float(remap.cost[k]), seg,
                             h.hexdigest()[:32], placement, matrices))
    return out


class _Sources:
    """Source pixels by frame number, as float32 in their own colour space: sequences through
    OpenImageIO, videos through OpenCV."""

    def __init__(self, footage_file, colour_space: str | None):
        self.foot = footage_file
        self.colour_space = colour_space  # None: what each file declares
        self.cap = None
        self._channels = None  # of the first frame of an 8-bit sequence, once read

    def path(self, frame: int) -> str | None:
        return self.foot.files.get(frame) if self.foot.kind == "sequence" else None

    def space(self, frame: int) -> str:
        """The colour space source ``frame`` is in."""
        if self.colour_space is not None:
            return colour.resolve(self.colour_space)
        if self.foot.kind != "sequence":
            return colour.resolve(colour.VIDEO)
        path = self.foot.files[frame]
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise InputError(f"cannot open source frame {frame}: {exr._error()}", path=path)
        try:
            return colour.of_image(inp.spec(), path)
        finally:
            inp.close()

    def check_conform(self, frame: int, spec) -> None:
        """Refuse a frame whose size or channels differ from the sequence's (a 640x360 frame in
        a 1280x720 sequence, an RGB frame among grey ones): a sequence is one format. (EXR
        frames are not held to it: their data and display windows and parts may vary, and
        are kept per frame.)"""
        w, h = self.foot.size
        if (spec.full_width or spec.width, spec.full_height or spec.height) != (w, h):
            raise InputError(f"source frame {frame} is {spec.full_width}x{spec.full_height}, the "
                             f"footage {w}x{h}: a sequence must be one size", path=self.path(frame))
        if self.foot.kind == "sequence":
            if self._channels is None:
                inp = oiio.ImageInput.open(self.foot.files[self.foot.frames[0]])
                self._channels = inp.spec().nchannels if inp is not None else spec.nchannels
                if inp is not None:
                    inp.close()
            if spec.nchannels != self._channels:
                raise InputError(f"source frame {frame} has {spec.nchannels} channels, the first "
                                 f"frame {self._channels}: a sequence must be one format",
                                 path=self.path(frame))

    def pixels(self, frame: int, half: bool = False):
        """(pixels (H, W, C), spec, colour space)."""
        if self.foot.kind == "sequence":
            pixels, spec = exr.read_pixels(self.foot.files[frame], frame, half)
            space = (colour.resolve(self.colour_space) if self.colour_space is not None
                     else colour.of_image(spec, self.foot.files[frame]))
            return pixels, spec, space
        if self.cap is None:
            self.cap = VideoReader(self.foot)
        img = self.cap.frame(frame)
        if img is None:
            raise InputError(f"cannot decode source frame {frame}", path=self.foot.path)
        rgb = img[..., ::-1].astype(np.float32) / 255
        w, h = self.foot.size
        return rgb, oiio.ImageSpec(w, h, 3, oiio.HALF), self.space(frame)


def _alpha(pattern: str, frame: int, shape) -> np.ndarray:
    """The matte of a source frame as ``float32 (H, W, 1)`` in [0, 1]."""
    import cv2

    path = frame_path(pattern, frame)
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"cannot read the matte of source frame {frame}", path=path)
    if img.shape != shape[:2]:
        raise InputError(f"the matte of frame {frame} is {img.shape[1]}x{img.shape[0]}, the frame "
                         f"{shape[1]}x{shape[0]}", path=path)
    return (img.astype(np.float32) / 255)[..., None]


def _with_alpha(pixels: np.ndarray, spec, alpha: np.ndarray):
    """RGB premultiplied by the matte, plus an A channel."""
    rgb = pixels[..., :3] * alpha
    out = np.concatenate([rgb, alpha], axis=2).astype(np.float32)
    spec = oiio.ImageSpec(spec)
    spec.nchannels = 4
    spec.channelnames = ("R", "G", "B", "A")
    spec.alpha_channel = 3
    return out, spec


def _placed(pixels: np.ndarray, matrix, size) -> np.ndarray:
    """``pixels`` (premultiplied, with alpha or without: then opaque) moved by ``matrix`` (9
    floats, source to target pixels) onto a ``size`` (width, height) image, RGBA."""
    import cv2
    if pixels.shape[2] == 3:
        pixels = np.concatenate([pixels, np.ones_like(pixels[..., :1])], axis=2)
    # the skeletons' pixel coordinates are OpenCV's (pixel i's centre at i), as warpAffine's
    m = np.asarray(matrix, dtype=np.float64).reshape(3, 3)[:2]
    return cv2.warpAffine(np.ascontiguousarray(pixels, dtype=np.float32), m, (int(size[0]), int(size[1])),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _placed_spec(pixels: np.ndarray, size) -> tuple[np.ndarray, "oiio.ImageSpec"]:
    """The placed RGBA cropped to its data window (what the alpha covers), with the target's
    image as the display window."""
    cover = np.argwhere(pixels[..., 3] > 0)
    (y0, x0), (y1, x1) = (cover.min(axis=0), cover.max(axis=0) + 1) if len(cover) else ((0, 0), (1, 1))
    spec = oiio.ImageSpec(int(x1 - x0), int(y1 - y0), 4, oiio.HALF)
    spec.x, spec.y = int(x0), int(y0)
    spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, int(size[0]), int(size[1])
    spec.channelnames = ("R", "G", "B", "A")
    spec.alpha_channel = 3
    return np.ascontiguousarray(pixels[y0:y1, x0:x1]), spec


def _render_frame(p: FramePlan, target: Path, attrs: dict, srcs: list, mattes: list,
                  settings: RenderSettings, size=None) -> bool:
    """Write one output frame from its takes' sources ``srcs`` and mattes ``mattes`` (with
    ``--place target``, moved onto an image of ``size``); True when it was copied without
    re-encoding."""
    (take, frame, share), *rest = p.sources
    src, matte = srcs[take], mattes[take]
    source_path = src.path(frame)
    is_exr = source_path is not None and source_path.lower().endswith(".exr")
    out_space = settings.output_colorspace
    plain = not rest and not matte and not p.matrices
    if source_path is not None and not is_exr:  # EXR frames may vary their windows and parts
        inp = oiio.ImageInput.open(source_path)
        if inp is None:
            raise InputError(f"cannot open source frame {frame}: {exr._error()}", path=source_path)
        src.check_conform(frame, inp.spec())
        inp.close()
    if (plain and is_exr and colour.same(src.space(frame), out_space)
            and exr.copy_frame(source_path, frame, target, attrs, settings.compression)):
        return True
    pixels, spec, space = src.pixels(frame, half=plain and settings.half)
    if not colour.same(space, out_space):
        pixels = colour.convert(pixels, space, out_space)
    source_compression = spec.get_string_attribute("compression").split(":")[0] if is_exr else ""
    if matte:
        pixels, spec = _with_alpha(pixels, spec, _alpha(matte, frame, pixels.shape))
    if p.matrices:  # each shot moved where it goes (the old one where it was last placed)
        pixels = _placed(pixels, p.matrices[0], size)
    for (other_take, other_frame, other_share), matrix in zip(rest, p.matrices[1:] or [None]):
        other, _, other_space = srcs[other_take].pixels(other_frame)
        other = colour.convert(other, other_space, out_space)
        if mattes[other_take]:
            other, _ = _with_alpha(other, spec, _alpha(mattes[other_take], other_frame, other.shape))
        if matrix is not None:
            other = _placed(other, matrix, size)
        if settings.transition == "flow":
            from usdsprite.render.flow import flow_blend
            pixels = flow_blend(other, pixels, share)  # old shot, new shot, share of new
        else:
            pixels = pixels * share + other * other_share
    if p.matrices:
        pixels, spec = _placed_spec(pixels, size)
    compression = settings.compression or source_compression or "zip"
    if matte and settings.multipart:
        alpha = pixels[..., 3:4]
        beauty = np.where(alpha > 0, pixels[..., :3] / np.maximum(alpha, 1e-6), 0)  # not premultiplied
        rgb_spec = oiio.ImageSpec(spec)
        rgb_spec.nchannels, rgb_spec.channelnames, rgb_spec.alpha_channel = 3, ("R", "G", "B"), -1
        a_spec = oiio.ImageSpec(spec)
        a_spec.nchannels, a_spec.channelnames, a_spec.alpha_channel = 1, ("A",), 0
        exr.write_parts([("beauty", beauty, rgb_spec), ("matte", alpha, a_spec)], target, attrs,
                        compression, settings.half)
        return False
    exr.write_frame(pixels, spec, target, attrs, compression, settings.half, settings.piz_encoder)
    return False


def _run_in_order(todo, one, foots, spaces, threads: int | None = None,
                  progress=None) -> int:
    """Render ``todo`` on every core (OpenImageIO and OpenCV release the interpreter lock).

    Frames are handed out in order and the first failure cancels those not started; every
    frame on disk is complete (each is renamed into place when whole). Returns how many
    were copied.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    from usdsprite.io.capture import libraries_silenced, quiet_thread

    workers = max(1, min(threads or os.cpu_count() or 1, len(todo)))
    # stateless for sequences; a video's reader is used by one thread
    src = [_Sources(foot, space) for foot, space in zip(foots, spaces)]
    copied = 0

    def quietly(item):
        with quiet_thread():
            return one(item, src)

    # OpenEXR's own lines on a damaged source are dropped (each failure is one line of ours),
    # with one redirection for every worker: one per frame made the workers take turns
    if workers == 1 or any(f is not None and f.kind != "sequence" for f in foots):
        with libraries_silenced():
            for i, item in enumerate(todo):
                copied += quietly(item)
                if progress is not None:
                    progress(i + 1)
        return copied
    with libraries_silenced(), ThreadPoolExecutor(workers) as pool:
        futures = [pool.submit(quietly, item) for item in todo]
        try:
            for i, f in enumerate(futures):
                copied += f.result()
                if progress is not None:
                    progress(i + 1)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return copied


def sequence_record(remap_path, footage_paths, effective: dict) -> dict:
    """What identifies a writer of an output sequence: the remap, the footage (of every take)
    and the settings as they act (two writers that differ in any of these must not share a
    sequence)."""
    if isinstance(footage_paths, (str, os.PathLike)):
        footage_paths = [footage_paths]
    sources = [str(Path(p).resolve()) for p in footage_paths]
    return {"remap": str(Path(remap_path).resolve()), "render": effective,
            "source": sources[0] if len(sources) == 1 else sources}


def _check_links(todo, out_dir: Path, follow: bool) -> None:
    """A frame that is a symbolic link is written through only when the link stays inside the
    output folder's tree (or with ``follow_links``): a link planted in a shared folder must
    not turn a render into an overwrite of anything the user can write."""
    for _, target in todo:
        if target.is_symlink() and not follow:
            real = Path(os.path.realpath(target))
            if not real.is_relative_to(out_dir):
                raise OutputError(f"{target.name} is a symbolic link to {real}, outside the output "
                                  "folder: not written through (remove the link, or give "
                                  "--follow-links)", path=target)


def _span(settings: RenderSettings, remap) -> str:
    """The output sequence's frame numbers, ``1001-1221``."""
    return f"{settings.start}-{settings.start + len(remap.target_frames) - 1}"


def _prepare(remap_path, settings: RenderSettings, frames):
    """The remap, each take's footage (as recorded and opened), the colour space of each, the
    effective settings and the plan of the output frames in ``frames`` (None: all)."""
    from usdsprite.formats.media import open_footage
    from usdsprite.formats.remap import read_remap_stage, take_footage

    remap = read_remap_stage(remap_path)
    if settings.start is None:
        settings = replace(settings, start=int(remap.target_frames[0]))
    footage = take_footage(remap)
    used = sorted(set(remap.source_takes.tolist()))
    for k in used:
        if settings.multipart and not footage[k].matte_path:
            raise InputError("--multipart needs a matte (a beauty part and a matte part), and the "
                             + (f"take {remap.takes[k].name!r}" if len(remap.takes) > 1 else "source stage")
                             + " records none: track with --matte DIR, or leave --multipart out",
                             path=remap.takes[k].stage)
    with_matte = [remap.takes[k].name for k in used if footage[k].matte_path]
    if with_matte and len(with_matte) < len(used):
        without = [remap.takes[k].name for k in used if not footage[k].matte_path]
        raise InputError(f"take {with_matte[0]!r} has a matte and take {without[0]!r} none: one "
                         "sequence is RGBA or RGB (track every take with --matte, or none)",
                         path=remap.path)
    sizes = {tuple(footage[k].resolution) for k in used}
    if len(sizes) > 1:
        raise InputError("the takes' footage differs in size (" + ", ".join(
            f"{remap.takes[k].name} {footage[k].resolution[0]}x{footage[k].resolution[1]}" for k in used)
            + "): one sequence is one size", path=remap.path)
    foot = [open_footage(f.path, f.frame_range[0], f.fps) if k in used else None
            for k, f in enumerate(footage)]
    for k in used:
        if tuple(foot[k].decoded or ()) != tuple(footage[k].decoded):
            raise InputError("the video's frames are not where tracking placed them on its frame-"
                             "rate grid (re-encoded since, or tracked at another --fps): track it "
                             "again", path=footage[k].path)
    space = [settings.input_colorspace or f.color_space or None for f in footage]
    effective = effective_settings(settings, foot[used[0]], space[used[0]])
    if len(used) > 1 and len({space[k] for k in used}) > 1:
        effective["input_colorspace"] = {remap.takes[k].name: colour.resolve(space[k]) if space[k]
                                         else "as each file declares" for k in used}
    wanted = set(frames) if frames is not None else None
    mattes = [f.matte_path or "" for f in footage]
    steps = plan(remap, [f.frames if f is not None else () for f in foot], settings, effective,
                 source_identity(foot, mattes), wanted)
    if not steps:
        from usdsprite.core.skeleton import format_ranges, ranges_of
        raise UsageError(f"--frames {format_ranges(ranges_of(sorted(wanted)))[:60]}: no output "
                         f"frame there; the sequence is {_span(settings, remap)}")
    return remap, footage, foot, space, effective, steps, settings


def _target_size(remap) -> tuple[int, int]:
    """The target's image (width, height): the placed sprite's display window."""
    if remap.target_image_size:
        return remap.target_image_size
    if remap.target is None:
        raise InputError("the remap names no target stage, whose image the sprite is placed in",
                         path=remap.path)
    from usdsprite.formats.usdskel import read_skeleton_stage
    return read_skeleton_stage(remap.target)[0].image_size


def _todo(steps, out_pattern: str) -> list:
    """(plan, file) of the frames not yet complete with this plan's key."""
    todo = []
    for p in steps:
        target = frame_path(out_pattern, p.out_frame)
        if not (target.exists() and exr.header_value(target, "usdsprite:renderKey") == p.key
                and exr.is_whole(target)):
            todo.append((p, target))
    return todo


def pending(remap_path, out_pattern: str, settings: RenderSettings = RenderSettings()) -> int:
    """How many frames ``render`` would write now: 0 when the sequence is complete and fresh."""
    steps = _prepare(remap_path, settings, None)[-2]
    return len(_todo(steps, out_pattern))


def _checked_piz_encoder(settings: RenderSettings, compression: str, say) -> RenderSettings:
    """``settings``, with OpenEXR's own PIZ encoder where usdsprite's was asked for and the
    OpenEXR package is of a release it was not checked against (said once, through ``say``)."""
    if settings.piz_encoder != "usdsprite" or compression not in ("piz", "source's"):
        return settings
    from usdsprite.render import piz
    if piz.matches_openexr():
        return settings
    if say:
        say(f"note: OpenEXR {piz.openexr_version()} is not a release usdsprite's PIZ encoder was "
            "checked against (" + ", ".join(f"{a}.{b}" for a, b in piz.OPENEXR_SERIES)
            + "): PIZ is written by OpenEXR's own encoder")
    return replace(settings, piz_encoder="openexr")


def render(remap_path, out_pattern: str, settings: RenderSettings = RenderSettings(),
           frames=None, say=None, threads: int | None = None, progress=None) -> dict:
    """Render the remap's EXR sequence, or only the output frame numbers in ``frames`` (any
    collection of them, e.g. ``range(1001, 1051)`` for a farm chunk)."""
    from usdsprite.formats.media import is_sequence_pattern
    if not is_sequence_pattern(str(out_pattern)):
        raise UsageError("the output needs a frame pattern such as out/sprite.####.exr "
                         "(#### or %04d or $F4)", path=out_pattern)
    if not str(out_pattern).lower().endswith(".exr"):
        raise UsageError("render writes OpenEXR: the output pattern must end in .exr "
                          "(e.g. out/sprite.####.exr)", path=out_pattern)
    remap, footage, foot, space, effective, steps, settings = _prepare(remap_path, settings, frames)
    tf = remap.target_frames
    renumbered = settings.start != int(tf[0]) or int(tf[-1]) - int(tf[0]) != len(tf) - 1
    if renumbered and say:
        gaps = ", with gaps" if int(tf[-1]) - int(tf[0]) != len(tf) - 1 else ""
        say(f"note: renumbers: the {len(tf)} target frames {int(tf[0])}-{int(tf[-1])}{gaps} are "
            f"written as files {_span(settings, remap)} (each file's usdsprite:targetFrame says "
            "the target frame it shows)")
    outside = sorted(set(frames) - {s.out_frame for s in steps}) if frames is not None else []
    if outside and say:
        from usdsprite.core.skeleton import format_ranges, ranges_of
        say(f"note: frames {format_ranges(ranges_of(outside))[:60]} lie outside the sequence "
            f"({_span(settings, remap)}): not rendered")
    settings = _checked_piz_encoder(settings, effective["compression"], say)
    first = frame_path(out_pattern, steps[0].out_frame)
    output_folder(first.parent, first)
    mattes = [f.matte_path or "" for f in footage]
    size = _target_size(remap) if settings.place == "target" else None
    todo = _todo(steps, out_pattern)
    skipped = len(steps) - len(todo)

    out_dir = first.resolve().parent
    _check_links(todo, out_dir, settings.follow_links)
    source_rel = [os.path.relpath(Path(f.path).resolve(), out_dir) for f in footage]
    names = [t.name for t in remap.takes]
    recorded = json.dumps(effective, sort_keys=True)
    chroma = colour.chromaticities(settings.output_colorspace)

    stamp = _date_stamp(settings.reproducible)
    for _, target in todo:  # what a killed run left: temporaries of the frames to write now
        for leftover in target.parent.glob(f".{glob_escape(target.name)}.*.exr"):
            leftover.unlink(missing_ok=True)

    def one(item, src):
        p, target = item
        take, frame, _ = p.sources[0]
        attrs = {"usdsprite:sourceFootage": source_rel[take], "usdsprite:sourceFrame": frame,
                 "usdsprite:sourceTake": names[take], "usdsprite:place": settings.place,
                 "usdsprite:targetFrame": p.target_frame, "usdsprite:cost": p.cost,
                 "usdsprite:segment": p.segment, "usdsprite:version": usdsprite.__version__,
                 "usdsprite:settings": json.dumps(remap.settings, sort_keys=True),
                 "usdsprite:render": recorded, "usdsprite:renderKey": p.key,
                 "oiio:ColorSpace": colour.interop_id(settings.output_colorspace),
                 "framesPerSecond": exr.Rational(*colour.fps_rational(remap.fps))}
        if chroma is not None:
            attrs["chromaticities"] = exr.Floats(chroma)
        if p.placement:  # the move to the target (applied with --place target), for comp
            attrs["usdsprite:placement"] = exr.Matrix33(p.placement)
        if stamp:
            attrs["DateTime"] = stamp
        return _render_frame(p, target, attrs, src, mattes, settings, size)

    used = sorted(set(remap.source_takes.tolist()))
    with sequence_lock(out_dir, Path(out_pattern).name,
                       sequence_record(remap_path, [footage[k].path for k in used], effective)):
        copied = _run_in_order(todo, one, foot, space, threads, progress)
    written = len(todo)
    if say:
        say(f"wrote {written} frames ({copied} copied without re-encoding), {skipped} already "
            f"complete: {out_pattern}")
    return {"written": written, "copied": copied, "skipped": skipped}
