"""Joint tracking through footage: pyramidal Lucas–Kanade with a forward–backward check.

Lucas & Kanade (1981), in OpenCV's pyramidal form (Bouguet 2000). From every
key frame (the initial joints and each correction) the joints are tracked
forward and backward to the neighbouring keys; between two keys the two tracks
are blended linearly, each weighted by its nearness to its own key, so one
correction fixes drift on both sides. Every step is also tracked back; a
joint whose back-tracked position misses where it came from by more than
``fb_threshold`` pixels (Kalal et al. 2010), whose window stops matching (mean
grey-level difference over ``max_residual``: something passed in front), or that
OpenCV loses, is flagged.

At a level with feet or hands the detail joints' flow runs apart from the body's (its own
crop, so the body's steps are the same with them), and a detail joint lost, or carried
away from its ankle or wrist, moves with it (:func:`_steps`).

Occluded stretches given by the user are replaced by a smooth curve through
several frames on either side, marked not visible, with lowered confidence.
Pure numpy and OpenCV: no pxr, no OpenImageIO.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from usdsprite.core.skeleton import HUMAN15, human_topology
from usdsprite.errors import InputError


@dataclass(frozen=True)
class TrackSettings:
    """How joints are tracked through footage."""

    window: int = dataclasses.field(default=21, metadata={"doc": "Lucas–Kanade window, pixels (odd)"})
    levels: int = dataclasses.field(default=3, metadata={"doc": "pyramid levels above full resolution"})
    fb_threshold: float = dataclasses.field(
        default=1.0, metadata={"doc": "forward–backward error, pixels, above which a joint is flagged"})
    max_residual: float = dataclasses.field(
        default=14.0, metadata={"doc": "mean absolute grey-level difference of a tracked window "
                                       "between two frames above which a joint is flagged"})
    occluded_confidence: float = dataclasses.field(
        default=0.3, metadata={"doc": "confidence given to interpolated (occluded) joints"})
    support: int = dataclasses.field(
        default=6, metadata={"doc": "frames on each side of an occluded stretch the curve is fitted to"})
    model: str = dataclasses.field(
        default="blazepose-full", metadata={"doc": "landmark model fused with the flow: none, or "
                                         "blazepose-lite, -full or -heavy"})
    mirror: bool = dataclasses.field(
        default=True, metadata={"doc": "with a model: it also sees each crop mirrored, and the two "
                                       "answers are averaged (less error, 1.7 times the model's time)"})
    lk_noise: float = dataclasses.field(
        default=3.0, metadata={"doc": "with a model: how far, pixels, the flow may drift in one "
                                      "frame (its standard deviation)"})
    fb_noise_scale: float = dataclasses.field(
        default=1.0, metadata={"doc": "with a model: the flow's drift grows by this times its "
                                      "forward-backward error"})
    lost_noise: float = dataclasses.field(
        default=25.0, metadata={"doc": "with a model: the flow's drift, pixels, on a suspect step"})
    model_noise: float = dataclasses.field(
        default=5.0, metadata={"doc": "with a model: a landmark's error, pixels, at confidence 1 "
                                      "(it grows as the confidence falls)"})
    min_agreeing: int = dataclasses.field(
        default=8, metadata={"doc": "with a model: a frame's landmarks are used only when at least "
                                    "this many of the 15 agree with the flow"})
    min_presence: float = dataclasses.field(
        default=0.9, metadata={"doc": "with a model: the model is used when its median presence "
                                      "score over the first agreement_frames frames reaches this"})
    agreement_frames: int = dataclasses.field(
        default=4, metadata={"doc": "with a model: frames from the start, tracked by the flow "
                                    "alone, over which the model's presence is judged"})
    gate: float = dataclasses.field(
        default=3.0, metadata={"doc": "with a model: a landmark this many standard deviations from "
                                      "the flow's prediction is dropped (unless the flow is suspect)"})
    detail: str = dataclasses.field(
        default="body", metadata={"doc": "the skeleton's level: body (15 joints), body+feet (heels "
                                         "and toes too) or body+feet+hands (index and thumb too)"})

    def __post_init__(self):
        if self.window < 5 or self.window % 2 == 0:
            raise InputError(f"window must be odd and at least 5, got {self.window}")
        if not 0 <= self.levels <= 6:
            raise InputError(f"levels must lie in 0..6, got {self.levels}")
        if not self.fb_threshold > 0:
            raise InputError("fb_threshold must be positive")
        if not self.max_residual > 0:
            raise InputError("max_residual must be positive")
        if not 0 < self.occluded_confidence <= 1:
            raise InputError("occluded_confidence must lie in (0, 1]")
        if self.support < 1:
            raise InputError("support must be at least 1")
        if self.model not in ("none", "blazepose-lite", "blazepose-full", "blazepose-heavy"):
            raise InputError(f"unknown model {self.model!r}; use none, blazepose-lite, "
                             "blazepose-full or blazepose-heavy")
        for name in ("lk_noise", "lost_noise", "model_noise", "gate"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be positive")
        if not self.fb_noise_scale >= 0:
            raise InputError("fb_noise_scale must be >= 0")
        human_topology(self.detail)  # an unknown level: one line naming the levels

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Tracks:
    """Tracked joints of every frame.

    Attributes
    ----------
    positions : float64 (F, J, 2)
        Pixels, x right, y down.
    fb_error : float64 (F, J)
        Forward–backward error of the step that reached each position (0 at keys).
    flagged : bool (F, J)
        Joints that need a look: lost, or over the forward–backward threshold.
    """

    positions: np.ndarray
    fb_error: np.ndarray
    flagged: np.ndarray


#: The body's joints: each level's first (:data:`usdsprite.core.skeleton.LEVELS`).
BODY = 15
#: Each joint's parent in the most detailed level (a detail joint's is its ankle or wrist).
DETAIL_PARENTS = tuple(int(j) for j in human_topology("body+feet+hands").parents)

_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


#: Largest motion between two frames the crop around the joints allows for, pixels.
MAX_MOTION = 96


def _crop(pts, shape, settings):
    """The region LK can reach from ``pts``: their bounding box plus the pyramid's reach."""
    reach = (settings.window // 2 + 2) * 2 ** settings.levels + MAX_MOTION
    h, w = shape
    x0 = int(max(0, np.floor(pts[:, 0].min()) - reach))
    y0 = int(max(0, np.floor(pts[:, 1].min()) - reach))
    x1 = int(min(w, np.ceil(pts[:, 0].max()) + reach + 1))
    y1 = int(min(h, np.ceil(pts[:, 1].max()) + reach + 1))
    return x0, y0, x1, y1


def _step(img_a, img_b, pts, settings):
    """Track ``pts`` from a to b and back: new points, FB error, lost and suspect flags.

    Both images are cropped to what the joints can reach: the pyramids are built on the
    person, not on the whole frame (the dominant cost on 1080p footage).
    """
    win = (settings.window, settings.window)
    x0, y0, x1, y1 = _crop(pts, img_a.shape, settings)
    img_a, img_b = img_a[y0:y1, x0:x1], img_b[y0:y1, x0:x1]
    offset = np.array([x0, y0], dtype=np.float64)
    p0 = (pts - offset).astype(np.float32).reshape(-1, 1, 2)
    # (OpenCV 5's Python binding takes images, not the pyramids of buildOpticalFlowPyramid)
    p1, st1, err = cv2.calcOpticalFlowPyrLK(img_a, img_b, p0, None, winSize=win,
                                            maxLevel=settings.levels, criteria=_CRITERIA)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(img_b, img_a, p1, None, winSize=win,
                                            maxLevel=settings.levels, criteria=_CRITERIA)
    p1 = p1.reshape(-1, 2).astype(np.float64) + offset
    back = back.reshape(-1, 2).astype(np.float64) + offset
    fb = np.linalg.norm(back - pts, axis=1)
    lost = (st1.ravel() == 0) | (st2.ravel() == 0) | ~np.isfinite(p1).all(axis=1)
    # a window whose content changes (something passes in front) matches badly
    suspect = lost | (fb > settings.fb_threshold) | (err.ravel() > settings.max_residual)
    return p1, fb, lost, suspect


def _steps(img_a, img_b, x, settings, scale):
    """:func:`_step` for the body's joints, and apart (each on its own crop, so the body's
    steps are what they are without them) for the detail's. A detail joint the flow loses,
    moves a tenth of its ``scale`` (:func:`_detail_scale`) otherwise than its parent (the
    ankle, the wrist) in one frame, or ends farther than 0.75 of it from its parent (no
    foot is that long) is taken where its parent's step takes it, with that step's
    forward-backward error, and the step is suspect: the flow of a toe on a moving treadmill
    belt follows the belt."""
    nxt, fbe, lost, bad = _step(img_a, img_b, x[:BODY], settings)
    nxt[lost] = x[:BODY][lost]
    if len(x) <= BODY:  # the body (or any points, for the flow alone)
        return nxt, fbe, bad
    more, fb_more, lost_more, bad_more = _step(img_a, img_b, x[BODY:], settings)
    parents = list(DETAIL_PARENTS[BODY:len(x)])
    carried = x[BODY:] + (nxt[parents] - x[parents])  # moved as its parent moved
    lost_more |= np.hypot(*(more - carried).T) > 0.1 * scale
    lost_more |= np.hypot(*(more - nxt[parents]).T) > 0.75 * scale
    more[lost_more] = carried[lost_more]
    fb_more[lost_more] = fbe[parents][lost_more]  # the step taken is its parent's
    return np.vstack([nxt, more]), np.r_[fbe, fb_more], np.r_[bad, bad_more | lost_more]


def _detail_scale(x: np.ndarray) -> np.ndarray:
    """Each detail joint's yardstick, pixels: the longer shin for the feet, the longer
    forearm for the hands, on the joints ``x``."""
    def longer(upper: str, lower: str) -> float:
        return max(np.hypot(*(x[HUMAN15.index(f"{side}_{lower}")] - x[HUMAN15.index(f"{side}_{upper}")]))
                   for side in "rl")
    shin, forearm = longer("knee", "ankle"), longer("elbow", "wrist")
    return np.array([shin if HUMAN15.names[p].endswith("ankle") else forearm
                     for p in DETAIL_PARENTS[BODY:len(x)]])


def _run(frames, start, stop, pts, settings):
    """Track from index ``start`` towards ``stop`` (exclusive), one frame at a time: yields
    each frame's ``(index, positions, forward-backward error, suspect)``."""
    step = 1 if stop > start else -1
    n = len(frames)
    cur = pts.astype(np.float64)
    scale = _detail_scale(cur) if len(cur) > BODY else None
    for i in range(start + step, stop, step):
        if not 0 <= i < n:
            break
        # a lost joint stays where it was last seen (a detail joint moves with its parent)
        nxt, fb, suspect = _steps(frames[i - step], frames[i], cur, settings, scale)
        yield i, nxt, fb, suspect
        cur = nxt


def track(frames, keys: dict[int, np.ndarray], settings: TrackSettings = TrackSettings(),
          progress=None) -> Tracks:
    """Track joints through ``frames`` (a sequence of uint8 grey images) from ``keys``
    {frame index: (J, 2)}. Frames are visited in order from each key, so a sequence that
    decodes on demand (:class:`usdsprite.formats.media.StreamedFrames`) works too."""
    if not keys:
        raise InputError("tracking needs the joints on at least one frame")
    n = len(frames)
    order = sorted(keys)
    n_j = keys[order[0]].shape[0]
    pos = np.zeros((n, n_j, 2))
    fb = np.zeros((n, n_j))
    flagged = np.zeros((n, n_j), dtype=bool)
    for k in order:
        pos[k] = keys[k]
    bounds = [-1] + order + [n]
    done = 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        # forward from the key before into the arrays, then back from the key after, blended
        # with it frame by frame (no track of the whole stretch held on the side)
        if a >= 0:
            for i, pf, ef, lf in _run(frames, a, b, keys[a], settings):
                pos[i], fb[i], flagged[i] = pf, ef, lf
        if b < n:
            for i, pb, eb, lb in _run(frames, b, a, keys[b], settings):
                if a < 0:
                    pos[i], fb[i], flagged[i] = pb, eb, lb
                    continue
                wf = (b - i) / (b - a)  # nearer its own key, a track is trusted more
                pf, ef, lf = pos[i], fb[i], flagged[i]
                w = np.where(lf & ~lb, 0.0, np.where(lb & ~lf, 1.0, wf))[:, None]
                pos[i], fb[i], flagged[i] = (w * pf + (1 - w) * pb, w[:, 0] * ef + (1 - w[:, 0]) * eb,
                                             np.where(w[:, 0] >= 0.5, lf, lb))  # the one counting more
        for _ in range(a + 1, b):
            done += 1
            if progress is not None:
                progress(done)
    return Tracks(pos, fb, flagged)


def fill_occlusion(positions: np.ndarray, joint: int, first: int, last: int, support: int,
                   blocked: np.ndarray) -> np.ndarray:
    """Positions of ``joint`` over indices first..last from a curve through up to ``support``
    usable frames on each side (cubic when there are enough, lower order otherwise)."""
    n = positions.shape[0]
    before = [i for i in range(first - 1, -1, -1) if not blocked[i, joint]][:support]
    after = [i for i in range(last + 1, n) if not blocked[i, joint]][:support]
    t = np.array(sorted(before + after), dtype=np.float64)
    if len(t) == 0:
        raise InputError("the whole footage is marked occluded for this joint; nothing to "
                         "interpolate from")
    inside = np.arange(first, last + 1, dtype=np.float64)
    if len(t) == 1:
        return np.repeat(positions[int(t[0]), joint][None], len(inside), axis=0)
    deg = min(3, len(t) - 1) if before and after else 1
    centre = t.mean()
    out = np.empty((len(inside), 2))
    for c in range(2):
        coef = np.polyfit(t - centre, positions[t.astype(int), joint, c], deg)
        out[:, c] = np.polyval(coef, inside - centre)
    return out
