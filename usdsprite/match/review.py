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


#: A pose is "not in the source" where even its nearest source frame (time ignored) is this
#: many degrees off on average, and twice as far as the shot's typical nearest frame.
MISSING_POSE_DEGREES = 15.0
#: A pin is worth suggesting where a source frame is this many degrees closer than the pick.
PIN_GAIN_DEGREES = 8.0
#: Target frames compared with every source frame for the advice (the worst ones, then evenly).
ADVICE_FRAMES = 400


def _common_limbs(source: SkeletonSequence, target: SkeletonSequence):
    """Limb indices of both skeletons, by joint names, and the limbs' names."""
    def named(seq):
        n = seq.topology.names
        return {(n[a], n[b]): k for k, (a, b) in enumerate(seq.topology.limbs.tolist())}
    s, t = named(source), named(target)
    both = [key for key in s if key in t]
    return (np.array([s[k] for k in both], np.int64), np.array([t[k] for k in both], np.int64),
            [f"{a}-{b}" for a, b in both])


def pick_degrees(source: SkeletonSequence, picks, target: SkeletonSequence, target_frames):
    """Per target frame, how far the pick's limbs point from the target's on screen: the
    mean over the limbs both have, in degrees (the error a viewer sees; the pose cost is the
    matcher's own scale). ``None`` if the two skeletons share no limb, or the target lacks
    one of ``target_frames``."""
    from usdsprite.match.features import limb_angles, mean_gap
    ls, lt, _ = _common_limbs(source, target)
    rows = np.searchsorted(target.frames, target_frames)
    if not len(ls) or (rows >= target.n_frames).any() or (target.frames[np.minimum(rows, target.n_frames - 1)]
                                                          != target_frames).any():
        return None
    a = limb_angles(source.positions[np.asarray(picks)], source.topology)[:, ls]
    b = limb_angles(target.positions[rows], target.topology)[:, lt]
    return mean_gap(a, b)


def advise(review: Review, target_frames, picks, source: SkeletonSequence, target: SkeletonSequence,
           name_of=None, degrees=None) -> list[str]:
    """Why a remap glitches and what would help, one line each (see the module's
    documentation): the source is short for the target; the target's poses at some frames are
    not in the source (even the nearest source frame is far off there: which limbs, and that
    footage of those poses would help); a pin where a source frame is much closer than the
    pick. Empty when nothing is wrong. ``degrees``: :func:`pick_degrees` of the picks, if
    already known."""
    from usdsprite.match.features import limb_angles, mean_gap
    name = name_of or str
    target_frames = np.asarray(target_frames, dtype=np.int64)
    picks = np.asarray(picks, dtype=np.int64)
    n, s = len(target_frames), source.n_frames
    out = []
    glitches = review.counts["jumps"] + review.counts["stutters"]
    if s < n and (review.loops or glitches > n / 20):
        out.append(f"why: the source is short for this target ({s} source frames for {n} target "
                   f"frames), so the match replays frames and jumps ({review.counts['jumps']} jumps, "
                   f"{review.counts['stutters']} stutters, {len(review.loops)} loops); what would "
                   "help: longer takes of these movements, or more takes (match --source A.usda "
                   "--source B.usda)")
    ls, lt, limb_names = _common_limbs(source, target)
    rows = np.searchsorted(target.frames, target_frames)
    if not len(ls) or (rows >= target.n_frames).any():
        return out
    picked = degrees if degrees is not None else pick_degrees(source, picks, target, target_frames)
    if picked is None:
        return out
    # the target frames to look at: the worst picks first, then evenly over the shot
    worst = np.argsort(-np.nan_to_num(picked))[:ADVICE_FRAMES // 2]
    even = np.linspace(0, n - 1, min(n, ADVICE_FRAMES // 2)).round().astype(np.int64)
    look = np.unique(np.r_[worst, even])
    src = limb_angles(source.positions, source.topology)[:, ls]
    tgt = limb_angles(target.positions[rows[look]], target.topology)[:, lt]
    best = np.empty(len(look))
    nearest = np.empty(len(look), np.int64)
    chunk = max(1, 2_000_000 // max(s * len(ls), 1))
    for a in range(0, len(look), chunk):
        gaps = mean_gap(tgt[a:a + chunk, None, :], src[None, :, :])
        nearest[a:a + chunk] = np.argmin(gaps, axis=1)
        best[a:a + chunk] = gaps[np.arange(len(gaps)), nearest[a:a + chunk]]
    typical = float(np.median(best))
    missing = look[best > max(MISSING_POSE_DEGREES, 2 * typical)]
    if len(missing):
        per_limb = np.abs((src[nearest[np.isin(look, missing)]] - tgt[np.isin(look, missing)] + np.pi)
                          % (2 * np.pi) - np.pi)
        seen = np.isfinite(per_limb)  # a limb missing throughout (a heel the rig lacks) says nothing
        off = np.degrees(np.where(seen, per_limb, 0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1))
        off[~seen.any(axis=0)] = np.nan
        limbs = ", ".join(f"{limb_names[k]} {off[k]:.0f}°" for k in np.argsort(-np.nan_to_num(off))[:3])
        spacing = max(MERGE_GAP, n // max(len(even), 1))
        runs = []
        for a, b in ranges_of(target_frames[missing]):  # samples close together are one stretch
            if runs and a - runs[-1][1] <= spacing:
                runs[-1] = (runs[-1][0], b)
            else:
                runs.append((a, b))
        ranges = format_ranges(runs)
        out.append(f"why: the target's poses at frames {ranges} are not in the source: even the "
                   f"nearest source frame is {float(np.median(best[np.isin(look, missing)])):.0f}° off "
                   f"there (most off: {limbs}), against {typical:.0f}° over the shot; what would "
                   "help: footage of those poses")
    gain = picked[look] - best
    for k in np.argsort(-gain)[:3]:
        if gain[k] < PIN_GAIN_DEGREES or look[k] in missing:
            continue
        i = int(look[k])
        out.append(f"help: --pin {int(target_frames[i])}={name(int(source.frames[nearest[k]]))} (that "
                   f"source frame is {best[k]:.0f}° off the pose at target frame {int(target_frames[i])}, "
                   f"the pick {name(int(source.frames[picks[i]]))} {picked[i]:.0f}°: the time model "
                   "chose it to spare a jump)")
    return out
