"""What a supervisor should look at in a remap before approving it (pure numpy).

- **worst stretches**: runs of target frames whose pose cost is above a threshold:
  ``PEAK_FACTOR`` times the remap's median cost, and at least the cost of a frame whose
  every limb and every pair of limbs is ``PEAK_FLOOR_DEGREES`` off (so that a near-perfect
  match, median close to 0, does not turn every small difference into a peak); runs closer
  than ``MERGE_GAP`` frames are one stretch;
- **jumps**: moves that are neither a hold nor an advance within a clip;
- **loops**: target stretches that play the same few source frames again and again (within
  ``LOOP_WINDOW`` target frames the picks go back at least ``LOOP_BACKS`` times, over at most
  a third as many distinct source frames): the source has too few frames of those poses;
- **warnings**, each one line: few source frames used for the length of the target (the
  pose was found in few frames, often because tracking went wrong elsewhere), target frames
  bridged by the time model (no usable joints), worst stretches, loops, and a high share of
  tracker-flagged joints among the source frames used.

``match`` prints the warnings; ``report`` shows them at the top of the page and marks the
stretches and jumps on its plots.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usdsprite.core.skeleton import SkeletonSequence, format_ranges, ranges_of
from usdsprite.match.settings import MatchSettings
from usdsprite.match.stats import JUMP, classify_moves, remap_stats

PEAK_FACTOR = 3.0
PEAK_FLOOR_DEGREES = 20.0
MERGE_GAP = 3
#: Fewer distinct source frames than this share of min(target length, source length) is suspect.
MIN_USED_SHARE = 0.25
#: More flagged joint-frames than this share among the source frames used is suspect.
MAX_FLAG_RATE = 0.05
#: A loop: within this many target frames the picks go back LOOP_BACKS times or more, over at
#: most a third as many distinct source frames.
LOOP_WINDOW = 12
LOOP_BACKS = 3


@dataclass(frozen=True)
class Loop:
    """Target frames ``first``..``last`` playing source frames ``low``..``high``, going back
    ``backs`` times."""

    first: int
    last: int
    low: int
    high: int
    backs: int


def loops_in(target_frames: np.ndarray, source_frames: np.ndarray, window: int = LOOP_WINDOW,
             backs: int = LOOP_BACKS) -> list[Loop]:
    """The loops of a remap (see the module's documentation), as target-frame stretches."""
    target_frames = np.asarray(target_frames, dtype=np.int64)
    src = np.asarray(source_frames, dtype=np.int64)
    if len(src) < window:
        return []
    back = np.r_[src[1:] < src[:-1], False].astype(np.int64)  # the move i -> i + 1 goes back
    views = np.lib.stride_tricks.sliding_window_view(src, window)
    ordered = np.sort(views, axis=1)
    distinct = 1 + (np.diff(ordered, axis=1) != 0).sum(axis=1)
    backs_in = np.convolve(back[:-1], np.ones(window - 1, np.int64), mode="valid")
    looping = np.flatnonzero((backs_in >= backs) & (distinct <= window // 3))
    out = []
    for start in looping.tolist():
        stop = start + window
        if out and start <= out[-1][1]:
            out[-1][1] = stop
        else:
            out.append([start, stop])
    return [Loop(int(target_frames[a]), int(target_frames[b - 1]), int(src[a:b].min()),
                 int(src[a:b].max()), int(back[a:b - 1].sum())) for a, b in out]


@dataclass(frozen=True)
class Stretch:
    """Target frames ``first``..``last`` (inclusive), positions ``start``..``stop - 1``."""

    start: int
    stop: int
    first: int
    last: int
    peak: int          #: position of the highest cost in the stretch
    peak_cost: float
    mean_cost: float

    @property
    def length(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Review:
    threshold: float
    median_cost: float
    stretches: list[Stretch]
    jumps: np.ndarray            #: positions ``i`` whose move ``i -> i + 1`` is a jump
    used: int                    #: distinct source frames shown
    used_share: float            #: ``used / min(target frames, source frames)``
    fallback: list[tuple[int, int]]
    flagged_mask: np.ndarray     #: ``bool (S, J)``: joints ``track`` flagged in each source frame
    flag_rate: float             #: flagged joint-frames among the distinct source frames used
    counts: dict                 #: :func:`~usdsprite.match.stats.remap_stats` of the picks
    loops: list[Loop] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def peak_threshold(cost: np.ndarray, settings: dict) -> float:
    s = {**MatchSettings().as_dict(), **settings}
    floor = (float(s["angle_weight"]) + float(s["direction_weight"])) * (
        2 - 2 * np.cos(np.radians(PEAK_FLOOR_DEGREES)))
    finite = np.asarray(cost, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    median = float(np.median(finite)) if len(finite) else 0.0
    return max(PEAK_FACTOR * median, floor)


def stretches_above(cost: np.ndarray, frames: np.ndarray, threshold: float,
                    merge_gap: int = MERGE_GAP) -> list[Stretch]:
    """Runs of ``cost > threshold`` (gaps of fewer than ``merge_gap`` frames bridged),
    worst peak first."""
    cost = np.nan_to_num(np.asarray(cost, dtype=np.float64), nan=np.inf)
    high = np.flatnonzero(cost > threshold)
    if not len(high):
        return []
    breaks = np.flatnonzero(np.diff(high) > merge_gap)
    starts = np.concatenate([[high[0]], high[breaks + 1]])
    ends = np.concatenate([high[breaks], [high[-1]]]) + 1
    out = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        peak = a + int(np.argmax(cost[a:b]))
        out.append(Stretch(a, b, int(frames[a]), int(frames[b - 1]), peak, float(cost[peak]),
                           float(np.mean(cost[a:b]))))
    return sorted(out, key=lambda s: -s.peak_cost)


def review_remap(target_frames, source_index, cost, source: SkeletonSequence, settings: dict,
                 fallback_frames=(), name_of=None) -> Review:
    """The :class:`Review` of a remap: ``source_index`` are positions in ``source``;
    ``name_of(frame)`` says a source frame number as the user knows it (a library's
    ``take:frame``; the number itself by default)."""
    target_frames = np.asarray(target_frames, dtype=np.int64)
    source_index = np.asarray(source_index, dtype=np.int64)
    s = {**MatchSettings().as_dict(), **settings}
    threshold = peak_threshold(cost, settings)
    finite = np.asarray(cost, dtype=np.float64)
    median = float(np.median(finite[np.isfinite(finite)])) if np.isfinite(finite).any() else 0.0
    stretches = stretches_above(cost, target_frames, threshold)
    moves = classify_moves(source_index, source.frames, int(s["max_skip"]))
    jumps = np.flatnonzero(moves == JUMP)
    used_frames = np.unique(source_index)
    used = len(used_frames)
    share = used / max(min(len(target_frames), source.n_frames), 1)
    mask = source.flagged
    rate = float(mask[used_frames].sum()) / max(used * source.n_joints, 1)
    fallback = ranges_of(fallback_frames)

    warnings = []
    if share < MIN_USED_SHARE and len(target_frames) > 1:
        warnings.append(
            f"uses {used} of {source.n_frames} source frames ({100 * used / source.n_frames:.1f} %) "
            f"for {len(target_frames)} target frames: few source poses fit; look at the tracking "
            "of the frames not used")
    if fallback:
        n = sum(b - a + 1 for a, b in fallback)
        warnings.append(f"{n} target frames have too few usable joints and were bridged by the "
                        f"time model, not matched: {format_ranges(fallback)}")
    if stretches:
        n = sum(x.length for x in stretches)
        ranges = sorted((x.first, x.last) for x in stretches)
        warnings.append(f"{n} target frames cost more than {threshold:.2f} (median {median:.2f}): "
                        f"{format_ranges(ranges)}")
    loops = loops_in(target_frames, source.frames[source_index], window=LOOP_WINDOW,
                     backs=LOOP_BACKS)
    for loop in loops:
        name = name_of or str
        warnings.append(f"target frames {loop.first}-{loop.last} play source frames {name(loop.low)}-"
                        f"{name(loop.high)} again and again (back {loop.backs} times): the source has "
                        "few frames of these poses; film more of them, or pin (--pin) other "
                        "frames there")
    if rate > MAX_FLAG_RATE:
        warnings.append(f"{100 * rate:.1f} % of the joints in the source frames used were flagged "
                        "by the tracker (lost, or failed the flow check)")
    counts = remap_stats(source_index, source.frames, int(s["max_skip"]), int(s["stutter_window"]))
    return Review(threshold, median, stretches, jumps, used, share, fallback, mask, rate, counts,
                  loops, warnings)
