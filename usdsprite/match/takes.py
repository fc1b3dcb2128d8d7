"""Several takes as one source: a library of takes, matched as one sequence.

The design: the matcher's core keeps seeing one source sequence. A library is its takes laid
end to end with their frame numbers moved apart (take ``k``'s frame ``f`` becomes
``f + offset[k]``), with a gap between two takes wider than any advance (``max_skip``) and
any stutter (``stutter_window``). So, with nothing in the search changed:

- playing on never runs from one take into the next (an advance needs consecutive frame
  numbers), and a move between takes is a cut, priced as every cut is, never a stutter;
- movements end where a take ends (clip ends delimit them);
- the search's memory and time are those of one source of the takes' total length, so ten
  takes of 5,400 frames cost what one source of 54,000 frames does;
- pins and excludes that name a take (``1010=take32:57``, ``take27:200-260``) are moved onto
  the library's numbering, and nothing else needs to know about takes.

Everything a match returns is split back into (take, frame) here, so the remap, the render,
the report and the exports all speak of a take's own frame numbers. Pure numpy: the USD side
(library stages, which take stage holds which footage) is in :mod:`usdsprite.formats.library`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from usdsprite.core.skeleton import LEVELS, SkeletonSequence, human_topology, level_of
from usdsprite.errors import MatchError


@dataclass(frozen=True)
class Library:
    """Takes laid end to end as one source sequence.

    Attributes
    ----------
    names : tuple of str
        The takes' names, unique, in library order.
    sequence : SkeletonSequence
        All takes' frames, take after take, on the library's frame numbers.
    offsets : int64 (K,)
        What is added to take ``k``'s frame numbers to give the library's.
    starts : int64 (K + 1,)
        Take ``k`` holds positions ``starts[k]:starts[k + 1]`` of :attr:`sequence`.
    """

    names: tuple
    sequence: SkeletonSequence
    offsets: np.ndarray
    starts: np.ndarray

    def take_of(self, index) -> np.ndarray:
        """The take of each position in :attr:`sequence`."""
        return np.searchsorted(self.starts, np.asarray(index), side="right") - 1

    def local(self, index) -> tuple[np.ndarray, np.ndarray]:
        """(take, the take's own frame number) of positions in :attr:`sequence`."""
        take = self.take_of(index)
        return take, self.sequence.frames[np.asarray(index)] - self.offsets[take]

    def name_of(self, frame: int) -> str:
        """A frame number of the library as the user knows it: ``take:frame`` (the frame
        alone for a library of one take)."""
        if len(self.names) == 1:
            return str(int(frame))
        k = int(np.searchsorted(self.sequence.frames, frame, side="right")) - 1
        take = int(self.take_of(max(k, 0)))
        return f"{self.names[take]}:{int(frame) - int(self.offsets[take])}"

    def take_index(self, name: str, what: str) -> int:
        if name not in self.names:
            raise MatchError(f"{what}: there is no take {name!r} (takes: {', '.join(self.names)})")
        return self.names.index(name)

    def on_library(self, settings):
        """``settings`` with its pins and excludes on the library's frame numbers. With one
        take a pin or exclude may leave the take unnamed; with several it must name one."""
        def offset(take: str, what: str) -> int:
            if take:
                return int(self.offsets[self.take_index(take, what)])
            if len(self.names) > 1:
                raise MatchError(f"{what}: name the take, as in TAKE:FRAME "
                                 f"(takes: {', '.join(self.names)})")
            return int(self.offsets[0])

        pins = []
        for t, s, *take in settings.pins:
            name = take[0] if take else ""
            pins.append((t, s + offset(name, f"pin {t}={name + ':' if name else ''}{s}")))
        exclude = []
        for a, b, *take in settings.exclude:
            name = take[0] if take else ""
            k = offset(name, f"exclude {name + ':' if name else ''}{a}-{b}")
            exclude.append((a + k, b + k))
        return settings.replace(pins=tuple(pins), exclude=tuple(exclude))


def library(takes: list[tuple[str, SkeletonSequence]], gap: int) -> Library:
    """The takes ``(name, sequence)`` as one :class:`Library`, ``gap`` frame numbers apart.

    Takes must share the skeleton layout, the frame rate and the image size (a sprite's
    pixels from takes of two sizes would not line up); each difference is refused in one
    line that names both takes."""
    if not takes:
        raise MatchError("no source take given")
    names = [n for n, _ in takes]
    seen = set()
    for n in names:
        if n in seen:
            raise MatchError(f"two takes are named {n!r}: give each take its own name")
        seen.add(n)
    first_name, first = takes[0]
    for name, seq in takes[1:]:
        if seq.topology != first.topology:
            raise MatchError(f"take {name!r} has another skeleton layout ({seq.n_joints} joints: "
                             f"{', '.join(seq.topology.names[:4])}, ...) than take {first_name!r} "
                             f"({first.n_joints} joints: {', '.join(first.topology.names[:4])}, ...)")
        if not np.isclose(seq.fps, first.fps):
            raise MatchError(f"take {name!r} runs at {seq.fps:g} fps and take {first_name!r} at "
                             f"{first.fps:g} fps: one library is one frame rate")
        if tuple(seq.image_size) != tuple(first.image_size):
            raise MatchError(f"take {name!r} is {seq.image_size[0]}x{seq.image_size[1]} and take "
                             f"{first_name!r} {first.image_size[0]}x{first.image_size[1]}: one "
                             "library is one image size")
    if len(takes) == 1:
        return Library((first_name,), first, np.zeros(1, np.int64), np.array([0, first.n_frames]))
    offsets, starts, frames = [], [0], []
    end = None
    for _, seq in takes:
        off = 0 if end is None else int(end + gap - seq.frames[0])
        offsets.append(off)
        frames.append(seq.frames + off)
        end = int(frames[-1][-1])
        starts.append(starts[-1] + seq.n_frames)
    seq = SkeletonSequence(first.topology, np.concatenate(frames),
                           np.concatenate([s.positions for _, s in takes]),
                           np.concatenate([s.confidence for _, s in takes]),
                           np.concatenate([s.visible for _, s in takes]), first.fps,
                           first.image_size, first.origin)
    return Library(tuple(names), seq, np.array(offsets, np.int64), np.array(starts, np.int64))


def gap_for(settings) -> int:
    """Frame numbers between two takes: no advance and no stutter reaches across."""
    return max(settings.max_skip, settings.stutter_window) + 2


def at_shared_level(takes: list[tuple[str, SkeletonSequence]], target: SkeletonSequence):
    """(takes, target, level): the target and the takes at the most detailed level of detail
    both sides have (a target's feet are left out against takes without them, and the takes'
    against a target without them). Takes of different skeletons, or skeletons that are no
    level, are left as they are (the library and the match refuse them: the remap bakes every
    take's animation onto one skeleton)."""
    first = takes[0][1].topology if takes else target.topology
    levels = [level_of(first), level_of(target.topology)]
    if (any(s.topology != first for _, s in takes) or first == target.topology
            or not all(levels)):
        return takes, target, level_of(target.topology) if first == target.topology else ""
    level = min(levels, key=list(LEVELS).index)
    topo = human_topology(level)
    return [(n, s.on(topo)) for n, s in takes], target.on(topo), level


def match_takes(takes: list[tuple[str, SkeletonSequence]], target: SkeletonSequence, settings,
                max_memory: str | None = None, progress=None):
    """:func:`usdsprite.match.match` against a library of takes: (the result, whose source
    frames are each take's own, with ``source_takes`` and ``segment_takes`` saying whose; the
    :class:`Library`, in whose sequence ``source_index`` points)."""
    from usdsprite.match.matcher import match
    takes, target, level = at_shared_level(takes, target)
    lib = library(takes, gap_for(settings))
    result = match(lib.sequence, target, lib.on_library(settings), max_memory, progress)
    result.stats["level"] = level
    take, frames = lib.local(result.source_index)
    seg_pos = np.searchsorted(lib.sequence.frames, result.segments[:, 0]) if len(result.segments) \
        else np.zeros(0, np.int64)
    seg_take = lib.take_of(seg_pos)
    segments = result.segments - lib.offsets[seg_take][:, None]
    return replace(result, source_frames=frames, settings=settings, segments=segments,
                   source_takes=take.astype(np.int64), segment_takes=seg_take.astype(np.int64),
                   take_names=lib.names), lib
