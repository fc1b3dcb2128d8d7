"""The matcher's settings: one frozen dataclass, every field documented, saved with every remap.

Modelled on dtaidistance's ``DTWSettings``: the dict form goes into the
remap stage's ``customData``, the ``sprite:remap:settings`` attribute and the
JSON remap, so any result says how it was made. The CLI offers an option for
every field (``--freeze-penalty 0.05``), generated from this class.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from usdsprite.errors import MatchError


def _doc(text: str, **kw):
    return field(metadata={"doc": text}, **kw)


def _steer(item, what: str) -> tuple:
    """A pin ``(t, s)`` / exclude ``(a, b)``, or either with a take's name as third entry
    (an empty name is no name)."""
    if len(item) not in (2, 3) or (len(item) == 3 and not isinstance(item[2], str)):
        raise MatchError(f"bad match settings: a {what} is two frame numbers and, against a "
                         f"library of takes, a take's name; got {list(item)!r}")
    head = (int(item[0]), int(item[1]))
    return head + ((item[2],) if len(item) == 3 and item[2] else ())


@dataclass(frozen=True)
class MatchSettings:
    """How target frames are matched to source frames (articulated video sprites)."""

    # --- pose cost ---------------------------------------------------------
    angle_weight: float = _doc(
        "weight of the relative angle of two adjacent limbs (2 - 2 cos of the difference, "
        "averaged over the pairs; 0 by default: on the benchmark the directions alone did "
        "better, and the roll estimate uses these angles whatever the weight)", default=0.0)
    ratio_weight: float = _doc(
        "weight of the log length ratio of two adjacent limbs, each taken against its median "
        "over the sequence so that another body's proportions do not count", default=0.0)
    direction_weight: float = _doc(
        "weight of the direction each limb points at on screen (2 - 2 cos of the difference, "
        "averaged over the limbs): the sprite is shown as filmed, nothing rotates it",
        default=4.0)
    max_roll: float = _doc(
        "largest camera roll, degrees, between target and source that the matcher estimates "
        "and takes off the target's directions (0: none)", default=10.0)
    missing_cost: float = _doc(
        "cost of a term whose limbs are missing in one of the two frames: a neutral value, so "
        "missing joints neither attract nor repel a match", default=0.5)
    min_confidence: float = _doc(
        "joints below this confidence, or not visible, count as missing", default=0.1)
    cost_cap_scale: float = _doc(
        "pose costs above this many times the target's typical cost count only cost_cap_slope "
        "of the excess in the search, so one frame a detector spoiled cannot pay for jumps "
        "away and back (0: off)",
        default=6.0)
    cost_cap: float = _doc(
        "the cap as a pose cost instead (over 0: used as it is, cost_cap_scale ignored); the "
        "cap a match used is in its stats as cost_cap", default=0.0)
    cost_cap_slope: float = _doc(
        "share of a pose cost above the cap that still counts (over 0, at most 1)", default=0.1)
    min_terms: int = _doc(
        "a frame needs this many usable limb pairs; source frames with fewer are not used, "
        "target frames with fewer are bridged by the time model (reported as fallback frames)",
        default=3)
    joint_weights: tuple = _doc(
        "(joint, weight) pairs; a limb pair weighs the smallest weight of its joints "
        "(all 1 by default; 0 on the legs matches the upper body only)", default=())
    foot_weight: float = _doc(
        "weight of the feet's joints (heels, toes) where both skeletons have them, times their "
        "joint weights: the directions the feet point count as much as a limb's at 1",
        default=1.0)
    hand_weight: float = _doc(
        "weight of the hands' joints (index, thumb) where both skeletons have them, times "
        "their joint weights", default=1.0)

    # --- time model --------------------------------------------------------
    max_skip: int = _doc(
        "largest forward step through the source that counts as playing on (1 = next frame)",
        default=3)
    skip_penalty: float = _doc(
        "cost per source frame skipped beyond the next one", default=0.01)
    hold_penalty: float = _doc(
        "cost of showing the same source frame again (what a slower target needs now and then)",
        default=0.005)
    freeze_penalty: float = _doc(
        "extra cost of each further repeat, times the repeats beyond the first "
        "(so a freeze costs more the longer it lasts)", default=0.2)
    max_freeze: int = _doc(
        "most repeats of one source frame in a row (1-7): a frame is shown at most "
        "max_freeze + 1 times running", default=2)
    jump_penalty: float = _doc(
        "fixed cost of a jump (any move that is not a hold or a forward step)", default=0.4)
    jump_noise_frames: float = _doc(
        "a jump (or cut) costs, on top of jump_penalty, the direction cost the target's own "
        "noise adds to this many frames (its limb directions' frame-to-frame noise, measured "
        "on the target: see features.direction_noise), so that a detector's jitter cannot pay "
        "for jumps between like poses; the price used is in a match's stats as jump_price",
        default=2.0)
    jump_distance_weight: float = _doc(
        "weight of the pose distance between the landing frame and the frame that would "
        "have followed the departure", default=0.3)
    jump_candidates: int = _doc(
        "landing frames considered per departure: the source frames whose poses are nearest "
        "to the frame that would follow it, each the best in its neighbourhood; 0 leaves "
        "jumps to cuts alone, which is 2-3 times faster on long sources", default=0)
    jump_search_stride: int = _doc(
        "landing places are searched on every n-th source frame and then refined to the best "
        "frame around each (0: 1 for sources up to 6000 frames, else ceil(frames / 6000))",
        default=0)
    stutter_penalty: float = _doc(
        "extra cost of jumping back to a frame shown shortly before (going back and forth)",
        default=2.0)
    stutter_window: int = _doc(
        "a backward jump of at most this many source frames is a stutter (going back and "
        "forth); longer ones are loops, as in video textures", default=10)

    # --- refinement by movements -------------------------------------------
    refine: bool = _doc(
        "after the global pass, match again so that one movement of the target is built "
        "from one movement of the source", default=True)
    movement_min_length: int = _doc(
        "shortest source movement, in frames, between two boundaries", default=8)
    min_run: int = _doc(
        "a stay in one source movement shorter than this many target frames is merged into "
        "its neighbour", default=4)
    large_jump_penalty: float = _doc(
        "cost, per movement length jumped, of a jump inside one movement during refinement "
        "(0 switches it off)", default=2.0)
    smoothing_window: int = _doc(
        "width of the averaging window applied inside each movement (0 or 1 switches it off)",
        default=5)

    # --- user steering -----------------------------------------------------
    pins: tuple = _doc("(target frame, source frame) pairs the result must honour, or (target "
                       "frame, source frame, take) against a library of takes", default=())
    exclude: tuple = _doc("(first, last) source frame ranges, inclusive, never to use, or (first, "
                          "last, take) against a library of takes", default=())
    max_reuse: float = _doc(
        "a target longer than this many times the usable source is refused", default=200.0)

    def __post_init__(self):
        problems = []
        for name in ("angle_weight", "ratio_weight", "direction_weight", "foot_weight", "hand_weight",
                     "missing_cost", "skip_penalty", "hold_penalty", "freeze_penalty",
                     "jump_penalty", "jump_noise_frames", "jump_distance_weight", "stutter_penalty",
                     "large_jump_penalty", "cost_cap", "cost_cap_scale"):
            if not getattr(self, name) >= 0:
                problems.append(f"{name} must be >= 0")
        if not 0 <= self.max_roll <= 45:
            problems.append("max_roll must lie in 0..45 degrees")
        if not 0 <= self.min_confidence <= 1:
            problems.append("min_confidence must lie in [0, 1]")
        if not 0 < self.cost_cap_slope <= 1:
            problems.append("cost_cap_slope must lie in (0, 1]")
        if not 1 <= self.max_skip <= 8:
            problems.append("max_skip must lie in 1..8")
        if not 1 <= self.max_freeze <= 7:
            problems.append("max_freeze must lie in 1..7")
        if not 0 <= self.jump_candidates <= 16:
            problems.append("jump_candidates must lie in 0..16")
        if self.jump_search_stride < 0:
            problems.append("jump_search_stride must be >= 0")
        for name in ("min_terms", "stutter_window", "movement_min_length", "min_run",
                     "smoothing_window"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0")
        if not self.max_reuse > 0:
            problems.append("max_reuse must be positive")
        object.__setattr__(self, "joint_weights", tuple((str(j), float(w)) for j, w in self.joint_weights))
        object.__setattr__(self, "pins", tuple(sorted(_steer(p, "pin") for p in self.pins)))
        object.__setattr__(self, "exclude", tuple(sorted((_steer(e, "exclude") for e in self.exclude),
                                                          key=lambda e: (e[2:], e[:2]))))
        if any(w < 0 for _, w in self.joint_weights):
            problems.append("joint weights must be >= 0")
        if any(e[0] > e[1] for e in self.exclude):
            problems.append("an excluded range has its first frame after its last")
        targets = [p[0] for p in self.pins]
        if len(set(targets)) != len(targets):
            problems.append("a target frame is pinned twice")
        if problems:
            raise MatchError("bad match settings: " + "; ".join(problems))

    def as_dict(self) -> dict:
        """Plain JSON-ready dict (tuples become lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = [list(x) for x in v] if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "MatchSettings":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise MatchError(f"unknown match settings: {', '.join(sorted(unknown))}")
        kw = {k: (tuple(tuple(x) for x in v) if isinstance(v, list) else v) for k, v in data.items()}
        return cls(**kw)

    def replace(self, **changes) -> "MatchSettings":
        return dataclasses.replace(self, **changes)
