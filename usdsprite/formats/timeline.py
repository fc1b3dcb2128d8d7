"""The retime for editorial: an OpenTimelineIO timeline (``.otio``, or a CMX 3600 EDL).

One track of clips, each referencing its take's footage: an ``ImageSequenceReference`` for
an image sequence, an ``ExternalReference`` for a movie. Every run of consecutive source
frames of one take is one clip; every run of one source frame shown again and again (a hold)
is one clip with a ``FreezeFrame`` effect. A clip's metadata names its take. Reading the clips in order, each plain clip shows its source
range frame by frame and each frozen one its first frame for its whole duration: that gives
back the remap exactly, frame for frame (``remap_from_timeline`` does it, and the tests
hold the two equal).

Rates: the timeline runs at the target's rate, and the media are read frame for frame at
that rate too (source frame ``r`` is media time ``r`` frames); the footage's own rate is
kept in the clips' metadata (``usdsprite.footage_fps``). A retime is a frame remap, so this
is what makes each target frame show the chosen source frame whatever the two rates are.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from usdsprite.core.footage import Footage
from usdsprite.errors import InputError, OutputError
from usdsprite.io.atomic import atomic_output
from usdsprite.formats.media import is_sequence_pattern

FORMATS = {"otio": "otio_json", "edl": "cmx_3600"}


def runs(source_frames) -> list[tuple[str, int, int]]:
    """``("play" | "hold", first source frame, length)`` pieces that rebuild ``source_frames``."""
    r = np.asarray(source_frames, dtype=np.int64).tolist()
    out: list[tuple[str, int, int]] = []
    i = 0
    while i < len(r):
        j = i + 1
        if j < len(r) and r[j] == r[i]:
            while j < len(r) and r[j] == r[i]:
                j += 1
            out.append(("hold", r[i], j - i))
        else:
            while j < len(r) and r[j] == r[j - 1] + 1 and not (j + 1 < len(r) and r[j + 1] == r[j]):
                j += 1
            out.append(("play", r[i], j - i))
        i = j
    return out


def take_runs(source_frames, source_takes) -> list[tuple[int, str, int, int]]:
    """``(take, "play" | "hold", first source frame, length)``: :func:`runs` within each
    stretch of one take."""
    r = np.asarray(source_frames, dtype=np.int64)
    w = np.asarray(source_takes, dtype=np.int64)
    cuts = np.flatnonzero(np.diff(w)) + 1
    out = []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(r)]):
        out += [(int(w[a]), *piece) for piece in runs(r[a:b])]
    return out


def _sequence_parts(pattern: str) -> tuple[str, str, str, int]:
    """``dir/plate.####.png`` -> (dir/, plate., .png, 4); ``%04d`` and ``$F4`` too."""
    head, name = os.path.split(pattern)
    m = re.search(r"(#+|@+|%0?(\d*)d|\$F(\d*))", name)
    if not m:
        raise InputError("no frame number in the image-sequence pattern", path=pattern)
    token = m.group(1)
    if token[0] in "#@":
        pad = len(token)
    else:
        pad = int(m.group(2) or m.group(3) or 1)
    return (head + "/" if head else "./"), name[:m.start()], name[m.end():], pad


def build_timeline(remap, footage: list[Footage], footage_paths: list[str],
                   name: str = "usdsprite retime", first_frame: int | None = None):
    """The OTIO timeline of ``remap`` (a :class:`~usdsprite.formats.remap.RemapFile`), with
    each take's ``footage`` at ``footage_paths`` (as the clips' references are to say them),
    starting at the remap's first target frame (or ``first_frame``, as render's ``--start``)."""
    import opentimelineio as otio

    rate = float(remap.fps)

    def reference(k):
        first, last = footage[k].frame_range
        available = otio.opentime.TimeRange(otio.opentime.RationalTime(first, rate),
                                            otio.opentime.RationalTime(last - first + 1, rate))
        path = footage_paths[k]
        if is_sequence_pattern(path):
            base, prefix, suffix, pad = _sequence_parts(path)
            return otio.schema.ImageSequenceReference(
                target_url_base=base, name_prefix=prefix, name_suffix=suffix, start_frame=first,
                frame_step=1, rate=rate, frame_zero_padding=pad, available_range=available)
        return otio.schema.ExternalReference(target_url=path, available_range=available)

    first = int(remap.target_frames[0]) if first_frame is None else int(first_frame)
    shift = first - int(remap.target_frames[0])
    several = len(remap.takes) > 1
    track = otio.schema.Track(name="sprite", kind=otio.schema.TrackKind.Video)
    t = 0
    for k, kind, start, length in take_runs(remap.source_frames, remap.source_takes):
        take = remap.takes[k].name
        meta = {"usdsprite": {"footage_fps": footage[k].fps, "footage": footage_paths[k],
                              "resolution": list(footage[k].resolution), "take": take}}
        clip = otio.schema.Clip(
            name=(f"{take} " if several else "") + f"{'hold' if kind == 'hold' else 'play'} {start}"
                 + ("" if kind == "hold" else f"-{start + length - 1}"),
            media_reference=reference(k),
            source_range=otio.opentime.TimeRange(otio.opentime.RationalTime(start, rate),
                                                 otio.opentime.RationalTime(length, rate)),
            metadata={**meta, "usdsprite_target_first": int(remap.target_frames[t]) + shift})
        if kind == "hold":
            clip.effects.append(otio.schema.FreezeFrame())
        track.append(clip)
        t += length
    timeline = otio.schema.Timeline(name=name, global_start_time=otio.opentime.RationalTime(first, rate))
    timeline.tracks.append(track)
    timeline.metadata["usdsprite"] = {"remap": str(remap.path.name), "target_fps": rate,
                                      "takes": [t.name for t in remap.takes]}
    return timeline


def media_from_timeline(timeline) -> list[str]:
    """Per target frame, the media its clip references (a movie's URL, or a sequence's
    ``base + prefix``): which take's footage each frame comes from, as an editor sees it."""
    import opentimelineio as otio
    out = []
    for clip in timeline.tracks[0].find_clips():
        ref = clip.media_reference
        url = (ref.target_url_base + ref.name_prefix if isinstance(ref, otio.schema.ImageSequenceReference)
               else ref.target_url)
        out += [url] * int(round(clip.source_range.duration.to_frames()))
    return out


def remap_from_timeline(timeline) -> tuple[list[int], list[int]]:
    """Target and source frame numbers read back from a timeline written by ``build_timeline``."""
    import opentimelineio as otio

    target, source = [], []
    t = int(round(timeline.global_start_time.to_frames())) if timeline.global_start_time else 0
    for clip in timeline.tracks[0].find_clips():
        start = int(round(clip.source_range.start_time.to_frames()))
        n = int(round(clip.source_range.duration.to_frames()))
        frozen = any(isinstance(e, otio.schema.FreezeFrame) or
                     (isinstance(e, otio.schema.LinearTimeWarp) and e.time_scalar == 0)
                     for e in clip.effects)
        source += [start] * n if frozen else list(range(start, start + n))
        target += list(range(t, t + n))
        t += n
    return target, source


def write_timeline(remap, footage: list[Footage], out_path, fmt: str = "otio",
                   first_frame: int | None = None) -> Path:
    """Write the retime as ``.otio`` (``fmt`` ``otio``) or a CMX 3600 EDL (``edl``); ``footage``
    is each take's."""
    import opentimelineio as otio

    out_path = Path(out_path)
    if fmt not in FORMATS:
        raise OutputError(f"unknown timeline format {fmt!r}; use {' or '.join(FORMATS)}", path=out_path)
    rel = [os.path.relpath(Path(f.path).resolve(), out_path.resolve().parent) for f in footage]
    timeline = build_timeline(remap, footage, rel, first_frame=first_frame)
    with atomic_output(out_path) as tmp:
        try:
            text = otio.adapters.write_to_string(timeline, adapter_name=FORMATS[fmt])
        except Exception as exc:  # the adapters raise their own kinds
            raise OutputError(f"OpenTimelineIO's {FORMATS[fmt]} adapter cannot write it: "
                              f"{str(exc).splitlines()[0]}", path=out_path) from None
        tmp.write_text(text, encoding="utf-8")
    return out_path
