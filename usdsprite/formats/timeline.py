"""The retime for editorial: an OpenTimelineIO timeline (``.otio``, or a CMX 3600 EDL).

One track of clips, each referencing its take's footage: an ``ImageSequenceReference`` for
an image sequence, an ``ExternalReference`` for a movie. The remap is cut into as few
segments as rebuild it, each playing its take's source frames at one steady rate (see
:func:`segments`): plain play, a hold (a ``FreezeFrame``), or a steady retime such as each
frame twice or 5:4 (a ``LinearTimeWarp``). An editor sees the edits: only jumps, changes of
take and truly irregular stretches cut. A clip's metadata names its take and its rate.
Reading the clips in order gives back the remap exactly, frame for frame
(:func:`remap_from_timeline`; the tests hold the two equal, through OTIO and its CMX
adapter).

Rates: the timeline runs at the target's rate; every source range and available range is in
the footage's own rate, so OTIO maps a target frame to the right frame of a 12 fps movie
under a 24 fps timeline. A clip's duration on the track is its source range's duration (the
CMX adapter's reading of an M2 line), and its time effect's ``time_scalar`` is media seconds
per timeline second: ``speed * target fps / footage fps``. Its ``j``-th frame shows source
frame ``start + floor(j * speed)``.
"""

from __future__ import annotations

import os
import re
from fractions import Fraction
from pathlib import Path

import numpy as np

from usdsprite.core.footage import Footage
from usdsprite.errors import InputError, OutputError
from usdsprite.io.atomic import atomic_output
from usdsprite.formats.media import is_sequence_pattern

FORMATS = {"otio": "otio_json", "edl": "cmx_3600"}


SPEEDS = tuple(Fraction(p, q) for p, q in
               ((1, 1), (0, 1), (1, 2), (2, 1), (1, 3), (3, 1), (2, 3), (3, 2), (3, 4), (4, 3), (4, 5),
                (5, 4)))
"""The steady rates a segment may play at, in source frames per target frame: 1 (a plain
clip), 0 (a hold), and the rates of a steady retime (each frame twice, every other frame, 5:4 ...)."""

_LOOKBACK = 5  # a segment may end this many frames early, so that the next one starts in step


def _min_length(speed: Fraction) -> int:
    """A segment at an uneven rate spans two of its periods and a frame, so a single skip or
    double in a stretch of plain play is never read as a rate."""
    return 1 if speed in (0, 1) else max(3, 2 * speed.denominator + 1)


def shown(first: int, length: int, speed: Fraction) -> list[int]:
    """The source frames a segment shows: ``first + floor(j * speed)`` at its ``j``-th frame."""
    p, q = speed.numerator, speed.denominator
    return [first + (j * p) // q for j in range(length)]


def _longest(r: np.ndarray, speed: Fraction) -> np.ndarray:
    """Per frame i, the longest segment at ``speed`` that starts at i and shows ``r[i:]``."""
    n = len(r)
    p, q = speed.numerator, speed.denominator
    step = [((j + 1) * p) // q - (j * p) // q for j in range(q)]  # the segment's frame-to-frame steps
    d = np.diff(r).tolist()
    after = [0] * q  # after[phase]: steps matched from i+1 on, starting at that phase
    out = np.ones(n, np.int64)
    for i in range(n - 2, -1, -1):
        now = [1 + after[(f + 1) % q] if d[i] == step[f] else 0 for f in range(q)]
        after = now
        out[i] = 1 + now[0]
    return out


def segments(source_frames) -> list[tuple[int, int, Fraction]]:
    """``(first source frame, length, speed)`` segments that rebuild ``source_frames`` through
    :func:`shown`, as few as there can be (a dynamic program over where each may end; ties go
    to plain play and holds)."""
    r = np.asarray(source_frames, dtype=np.int64)
    n = len(r)
    if n == 0:
        return []
    longest = {s: _longest(r, s) for s in SPEEDS}
    best = [(0, 0)] * (n + 1)  # (segments, segments at an uneven rate) from i to the end
    choice: list[tuple[int, Fraction]] = [(1, Fraction(1))] * n
    for i in range(n - 1, -1, -1):
        top = None
        for s in SPEEDS:
            most = int(longest[s][i])
            for length in range(most, max(most - _LOOKBACK, 0), -1):
                if length < _min_length(s):
                    break
                cost = (best[i + length][0] + 1, best[i + length][1] + (s not in (0, 1)))
                if top is None or cost < top:
                    top, choice[i] = cost, (length, s)
        best[i] = top
    out, i = [], 0
    while i < n:
        length, s = choice[i]
        out.append((int(r[i]), length, s))
        i += length
    return out


def take_segments(source_frames, source_takes) -> list[tuple[int, int, int, Fraction]]:
    """``(take, first source frame, length, speed)``: :func:`segments` within each stretch of
    one take."""
    r = np.asarray(source_frames, dtype=np.int64)
    w = np.asarray(source_takes, dtype=np.int64)
    cuts = np.flatnonzero(np.diff(w)) + 1
    out = []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(r)]):
        out += [(int(w[a]), *piece) for piece in segments(r[a:b])]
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
    RT = otio.opentime.RationalTime

    def reference(k):
        first, last = footage[k].frame_range
        fps = float(footage[k].fps)
        available = otio.opentime.TimeRange(RT(first, fps), RT(last - first + 1, fps))
        path = footage_paths[k]
        if is_sequence_pattern(path):
            base, prefix, suffix, pad = _sequence_parts(path)
            return otio.schema.ImageSequenceReference(
                target_url_base=base, name_prefix=prefix, name_suffix=suffix, start_frame=first,
                frame_step=1, rate=fps, frame_zero_padding=pad, available_range=available)
        return otio.schema.ExternalReference(target_url=path, available_range=available)

    first = int(remap.target_frames[0]) if first_frame is None else int(first_frame)
    shift = first - int(remap.target_frames[0])
    several = len(remap.takes) > 1
    track = otio.schema.Track(name="sprite", kind=otio.schema.TrackKind.Video)
    t = 0
    for k, start, length, speed in take_segments(remap.source_frames, remap.source_takes):
        take = remap.takes[k].name
        fps = float(footage[k].fps)
        last = shown(start, length, speed)[-1]
        what = ("hold" if speed == 0 else "play" if speed == 1 else f"{float(speed) * 100:g}%")
        clip = otio.schema.Clip(
            name=(f"{take} " if several else "") + f"{what} {start}" + ("" if last == start else f"-{last}"),
            media_reference=reference(k),
            source_range=otio.opentime.TimeRange(RT(start, fps), RT(length, rate)),
            metadata={"usdsprite": {"footage_fps": fps, "footage": footage_paths[k],
                                    "resolution": list(footage[k].resolution), "take": take,
                                    "speed": [speed.numerator, speed.denominator]},
                      "usdsprite_target_first": int(remap.target_frames[t]) + shift})
        scalar = float(speed) * rate / fps  # media seconds per timeline second
        if speed == 0:
            clip.effects.append(otio.schema.FreezeFrame())
        elif abs(scalar - 1) > 1e-9:
            clip.effects.append(otio.schema.LinearTimeWarp(time_scalar=scalar))
        track.append(clip)
        t += length
    timeline = otio.schema.Timeline(name=name, global_start_time=RT(first, rate))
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
        out += [url] * int(round(clip.source_range.duration.to_seconds() * _rate(timeline)))
    return out


def _rate(timeline) -> float:
    start = timeline.global_start_time
    if start is not None:
        return start.rate
    return timeline.tracks[0].find_clips()[0].source_range.duration.rate


def clip_speed(clip, rate: float, footage_fps: float) -> Fraction:
    """The source frames per target frame a clip plays at: its time effect's scalar (media
    seconds per timeline second, 0 for a freeze) in frames of its footage and of the
    timeline, taken to the nearest rate of :data:`SPEEDS` (an EDL's M2 speed is rounded)."""
    import opentimelineio as otio
    scalar = 1.0
    for effect in clip.effects:
        if isinstance(effect, otio.schema.LinearTimeWarp):  # FreezeFrame is one, at 0
            scalar *= effect.time_scalar
    frames = scalar * footage_fps / rate
    speed = min(SPEEDS, key=lambda s: abs(float(s) - frames))
    if abs(float(speed) - frames) > 0.01 * max(float(speed), 1):
        raise InputError(f"clip {clip.name!r} plays at {frames:g} source frames a frame, which no "
                         "usdsprite retime writes")
    return speed


def remap_from_timeline(timeline, footage_fps: float | None = None) -> tuple[list[int], list[int]]:
    """Target and source frame numbers read back from a timeline written by ``build_timeline``
    (or its EDL read by OTIO's CMX adapter, which keeps no footage rate: give ``footage_fps``).
    A clip at ``speed`` shows, at its ``j``-th frame, source frame ``start + floor(j * speed)``,
    with ``start`` the clip's source start in its footage's own frames."""
    rate = _rate(timeline)
    target, source = [], []
    t = int(round(timeline.global_start_time.to_frames())) if timeline.global_start_time else 0
    for clip in timeline.tracks[0].find_clips():
        fps = clip.metadata.get("usdsprite", {}).get("footage_fps", footage_fps or rate)
        start = int(round(clip.source_range.start_time.to_seconds() * fps))
        n = int(round(clip.source_range.duration.to_seconds() * rate))
        source += shown(start, n, clip_speed(clip, rate, fps))
        target += list(range(t, t + n))
        t += n
    return target, source


def _cover_trimmed_ranges(timeline) -> None:
    """OpenTimelineIO's CMX writer names an image sequence's frames by a clip's trimmed range
    taken as source frames, the speed left out: a slowed clip near the footage's end then
    names frames past it, and the writer gives up. For the EDL alone (the .otio keeps the
    footage's true range), each sequence's available range is made to cover that reading."""
    import opentimelineio as otio
    for clip in timeline.tracks[0].find_clips():
        ref = clip.media_reference
        if not isinstance(ref, otio.schema.ImageSequenceReference) or ref.available_range is None:
            continue
        have, need = ref.available_range, clip.trimmed_range()
        end = max(have.end_time_exclusive(), need.end_time_exclusive())
        ref.available_range = otio.opentime.range_from_start_end_time(have.start_time, end)


def write_timeline(remap, footage: list[Footage], out_path, fmt: str = "otio",
                   first_frame: int | None = None) -> int:
    """Write the retime as ``.otio`` (``fmt`` ``otio``) or a CMX 3600 EDL (``edl``); ``footage``
    is each take's. Returns the number of clips."""
    import opentimelineio as otio

    out_path = Path(out_path)
    if fmt not in FORMATS:
        raise OutputError(f"unknown timeline format {fmt!r}; use {' or '.join(FORMATS)}", path=out_path)
    rel = [os.path.relpath(Path(f.path).resolve(), out_path.resolve().parent) for f in footage]
    timeline = build_timeline(remap, footage, rel, first_frame=first_frame)
    if fmt == "edl":
        _cover_trimmed_ranges(timeline)
    with atomic_output(out_path) as tmp:
        try:
            text = otio.adapters.write_to_string(timeline, adapter_name=FORMATS[fmt])
        except Exception as exc:  # the adapters raise their own kinds
            raise OutputError(f"OpenTimelineIO's {FORMATS[fmt]} adapter cannot write it: "
                              f"{str(exc).splitlines()[0]}", path=out_path) from None
        tmp.write_text(text, encoding="utf-8")
    return len(timeline.tracks[0])
