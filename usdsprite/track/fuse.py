"""Fusion: the landmark model, Lucas–Kanade's flow and the user's keys, joint by joint.

Each joint's image position is the state of a Kalman filter run out from the first key
both ways in time, and then smoothed (Rauch–Tung–Striebel), so every frame is informed by
the frames on both sides:

- **prediction** — Lucas–Kanade carries the joint from the frame before (its flow is the
  motion); its uncertainty grows by ``lk_noise`` a frame, more with the forward–backward
  error, and by ``lost_noise`` where the step is suspect (lost, over the forward–backward
  threshold, or the window stopped matching: something passed in front);
- **measurement** — BlazePose's landmark for the joint, with an uncertainty of
  ``model_noise`` over its confidence (its visibility score). A landmark the model thinks
  hidden is a weak measurement, not dropped: BlazePose still places a joint behind the body
  from the rest of it, and where the flow is lost too (an arm swung behind the body at
  12 frames/s, whose window then follows the background) it is the only guess there is,
  while a flow that holds barely moves for it (it counts as seen, confirming the flow or
  agreeing with it, from a visibility of ``SEEN``). One farther from the prediction than
  ``gate`` standard deviations is taken for the model's mistake and dropped (a suspect
  step widens the prediction by ``lost_noise``, which is how the model recovers a joint the
  flow lost). When fewer than ``min_agreeing``
  landmarks of a frame pass, the model is lost or sees something else, and none is used.
  Over the first ``agreement_frames`` frames out from the start the model is on probation:
  its presence score is watched (on a person it stays near 1); when its median is under
  ``min_presence`` (or any frame's under half that) the model does not read this figure,
  and the pass goes on with the flow alone; when it passes, those frames are filtered again
  with their landmarks for the joints whose flow was suspect there (fast motion loses the
  flow within four frames: on the treadmill clips at a third of their frame rate this took
  the 90th percentile from 27 px to 15). Later frames whose presence is under 0.5 (the
  person left the crop) are skipped.
  A landmark whose arm or leg matches the other side's prediction much better is a
  left/right swap of the model's and is swapped back first;
- **keys** — the user's joints are hard constraints (no uncertainty): the filter passes
  through them, and the smoother carries each correction to the frames around it. At each
  key the model is run too, and the difference between its joints and the user's (in the
  body's own frame) moves every landmark: the user's clicks say where they want a hip, and
  the model's hip is put there. A pass learns it at each key it reaches, so once both have
  run, and keys past the start taught something, both are filtered again from the
  landmarks they saw (no model run) with what all the keys taught (treadmill clips 27 and
  32, one key in the middle: the frames before it 0.1 px better than with no key before,
  0.65-0.77 px now).

At a level with feet or hands (``TrackSettings.detail``) their points are states of the same
filter, measured by BlazePose's heel, foot-index, index and thumb landmarks; nothing the
body's joints get depends on them (their flow runs on its own crop, swaps and the model's
vote are the body's, a key without them teaches them nothing). A detail joint's flow that
leaves its parent's motion or reach is suspect (:func:`usdsprite.track.lk._steps`), its
landmark is gated :data:`DETAIL_GATE` times wider and counts :data:`DETAIL_NOISE` times as
noisy, and a confident landmark the flow disagrees with makes the step suspect rather than
being dropped; one the start's joints have not starts where the model puts it.

A joint the model is unsure of is carried by the flow; where the model fails outright
(a figure that does not look human) every landmark is dropped and the result is the flow
alone. The next frame's crop follows BlazePose (its alignment landmarks 33 and 34) while
the model's hip centre agrees with the fused pelvis, and is made from the fused joints
when it does not. Pure numpy and OpenCV plus the LiteRT interpreter.
"""

from __future__ import annotations

import numpy as np

from usdsprite.errors import InputError
from usdsprite.track.landmarks import Crop, Landmarks, crop_from_joints
from usdsprite.track.lk import BODY, TrackSettings, Tracks, _detail_scale, _steps

#: Joint index chains of each side (15-joint skeleton), for left/right swaps.
SIDES = (((2, 3, 4), (5, 6, 7)), ((9, 10, 11), (12, 13, 14)))
#: The detail joints that go with each pair of :data:`SIDES` (the hands with the arms, the
#: feet with the legs), by index in the most detailed level.
FOLLOWERS = (((19, 20), (21, 22)), ((15, 16), (17, 18)))
#: A detail joint's landmark is gated this many times wider than a body joint's: the flow of
#: a foot or a hand is the weaker guess (small, fast, against a moving floor).
DETAIL_GATE = 2.0
#: ... and its error is taken for this many times a body joint's at the same confidence (the
#: model's foot points are its least precise ones: chosen on treadmill clips 27 and 32).
DETAIL_NOISE = 2.0
TINY = 1e-6
#: Visibility from which a landmark counts as seen: it confirms a suspect flow (no flag) and
#: counts towards ``min_agreeing``; below it, it is only a weak measurement.
SEEN = 0.3


def fix_sides(z: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, int]:
    """``z`` with each arm/leg pair swapped back where the swap fits ``pred`` much better
    (judged on the body's joints; a hand or a foot goes with its arm or leg)."""
    z = z.copy()
    swaps = 0
    for (right, left), (r_more, l_more) in zip(SIDES, FOLLOWERS):
        r, l = list(right), list(left)
        same = np.nansum((z[r] - pred[r]) ** 2) + np.nansum((z[l] - pred[l]) ** 2)
        cross = np.nansum((z[r] - pred[l]) ** 2) + np.nansum((z[l] - pred[r]) ** 2)
        if cross < 0.25 * same:
            if len(z) > max(r_more + l_more):
                r, l = r + list(r_more), l + list(l_more)
            z[r], z[l] = z[l].copy(), z[r].copy()
            swaps += 1
    return z, swaps


class JointBias:
    """Where the user puts a joint against where the model does, learnt at the keys.

    A model's joints are its own definitions (BlazePose's hip landmarks sit elsewhere than
    OpenPose's or an artist's hips). At every key the difference per joint is taken in the
    crop's own frame (turned with the body, in crop sides), and landmarks are moved by the
    mean difference of the keys learnt, shrunk by ``n / (n + 1)`` for ``n`` keys (one key is
    one noisy look at the model's error as well as its definitions). A key without a detail
    joint (the user gave the body's) teaches that joint nothing.
    """

    def __init__(self, n_joints: int):
        self.total = np.zeros((n_joints, 2))
        self.counts = np.zeros(n_joints)

    @property
    def count(self) -> int:
        """Keys learnt from."""
        return int(self.counts[0])

    def learn(self, lm: Landmarks, key: np.ndarray, crop: Crop, limit: float = 0.06) -> None:
        """Learn from one key; a joint farther off than ``limit`` crop sides is the model's
        mistake on that frame, not a definition, and counts as no difference."""
        joints, _ = fix_sides(lm.joints, key)
        d = key - joints
        if not np.isfinite(d[:BODY]).all() or lm.presence < 0.5:
            return
        given = np.isfinite(d).all(axis=1)
        c, s = np.cos(-crop.rotation), np.sin(-crop.rotation)
        d = (np.where(given[:, None], d, 0.0) @ np.array([[c, -s], [s, c]]).T) / crop.side
        d[np.hypot(d[:, 0], d[:, 1]) > limit] = 0.0
        self.total += d
        self.counts += given

    def correct(self, joints: np.ndarray, crop: Crop) -> np.ndarray:
        if not self.count:
            return joints
        c, s = np.cos(crop.rotation), np.sin(crop.rotation)
        # shrunk towards none: one key is one noisy look
        mean = self.total / (self.counts + 1)[:, None]
        return joints + mean @ np.array([[c, -s], [s, c]]).T * crop.side


def _next_crop(lm: Landmarks, x: np.ndarray) -> Crop:
    if lm.presence >= 0.5 and np.hypot(*(lm.crop.centre - x[8])) <= 0.25 * lm.crop.side:
        return lm.crop
    return crop_from_joints(x[:BODY])


def _agrees(z, pred, ppred, r, settings: TrackSettings) -> np.ndarray:
    """Which landmarks ``z`` (variance ``r``) lie within the gate of the prediction (a
    detail joint's: twice as wide, :data:`DETAIL_GATE`)."""
    e2 = ((z - pred) ** 2).sum(axis=1)
    gate = np.full(len(z), settings.gate)
    gate[BODY:] *= DETAIL_GATE
    return np.isfinite(z).all(axis=1) & (e2 <= gate ** 2 * 2 * (ppred + r))


def _correct(pred, ppred, z, r, ok):
    """The Kalman filter's update of ``pred`` (variance ``ppred``) by the landmarks ``z``
    (variance ``r``) where ``ok``: the new positions and variances."""
    gain = np.where(ok, ppred / (ppred + r), 0.0)
    return pred + gain[:, None] * np.where(ok[:, None], z - pred, 0.0), (1 - gain) * ppred


def _landmark_noise(conf: np.ndarray, settings: TrackSettings) -> np.ndarray:
    """Each landmark's variance (px²) from its confidence; a foot's or a hand's
    :data:`DETAIL_NOISE` times as spread as a body joint's."""
    r = (settings.model_noise / np.maximum(conf, 0.05)) ** 2
    r[BODY:] *= DETAIL_NOISE ** 2
    return r


def _regate_detail(z, conf, ok, pred, ppred, r, settings: TrackSettings):
    """A confident landmark of a foot or a hand the flow disagrees with: the flow is the
    likelier to be wrong, so the step is taken for suspect (its variance widened by
    ``lost_noise``) and the landmark gated again. ``(ok, ppred, refused)``."""
    refused = ~ok & (conf >= SEEN) & np.isfinite(z).all(axis=1)
    refused[:BODY] = False
    if not refused.any():
        return ok, ppred, refused
    ppred = ppred + np.where(refused, settings.lost_noise ** 2, 0.0)
    return ok | (refused & _agrees(z, pred, ppred, r, settings)), ppred, refused


def _filter(frames, colour, order, start_pos, start_var, keys, model, settings: TrackSettings,
            crop: Crop | None, progress, bias: JointBias | None, again: dict | None = None):
    """One filtering pass over the frame indices ``order`` (from the start frame out).

    ``again``: what an earlier run of this pass saw (``landmarks``: each frame's landmarks
    and crop; ``model_fails``: its probation's verdict): the pass is filtered again from
    them, with no model run and nothing learnt, so that every frame gets the joint
    definitions all the keys taught ``bias``, not only the keys before it.
    """
    m = len(order)
    n_j = start_pos.shape[0]
    xf = np.zeros((m, n_j, 2))
    pf = np.zeros((m, n_j))
    xp = np.zeros((m, n_j, 2))
    pp = np.zeros((m, n_j))
    fb = np.zeros((m, n_j))
    suspect = np.zeros((m, n_j), dtype=bool)
    used = np.zeros((m, n_j), dtype=bool)
    x, p = start_pos.astype(np.float64), np.broadcast_to(start_var, n_j).astype(np.float64)
    xf[0], pf[0], xp[0], pp[0] = x, p, x, p
    used[0] = True
    crop = start_crop = crop or crop_from_joints(x[:BODY])
    scale = _detail_scale(x)  # the yardstick of a detail joint's reach from its parent
    swaps = 0
    seen: list[float] = []
    held: dict[int, tuple] = again["landmarks"] if again else {}  # each frame's (landmarks, crop)
    model_fails = again["model_fails"] if again else False
    replaying = passed = False  # the probation's frames again, once it is passed
    k = 1
    while k < m:
        i, prev = order[k], order[k - 1]
        nxt, fbe, bad = _steps(frames[prev], frames[i], x, settings, scale)
        q = settings.lk_noise ** 2 + (settings.fb_noise_scale * fbe) ** 2
        q = np.where(bad, q + settings.lost_noise ** 2, q)
        pred, ppred = nxt, p + q
        xp[k], pp[k], fb[k], suspect[k] = pred, ppred, fbe, bad
        stored = replaying or again is not None
        if not stored:
            image = colour(i) if colour is not None else None  # taken, so the decoder goes on
        early = k <= settings.agreement_frames
        probation = model is not None and early and not stored
        if i in keys:
            key = keys[i].astype(np.float64)
            given = np.isfinite(key).all(axis=1)  # the body's always; a detail joint maybe
            x, p = np.where(given[:, None], key, pred), np.where(given, TINY, ppred)
            used[k] = given
            if model is not None:
                if not stored:
                    crop = crop_from_joints(key[:BODY])
                    held[k] = model(image, crop), crop
                    bias.learn(held[k][0], key, crop)
                lm, crop = held[k]
                if not given.all() and not model_fails and lm.presence >= 0.5:
                    # the detail the key has not: the model's, as on any frame
                    z, _ = fix_sides(bias.correct(lm.joints, crop), x)
                    r = _landmark_noise(lm.confidence, settings)
                    ok = ~given & _agrees(z, x, p, r, settings)
                    x, p = _correct(x, p, z, r, ok)
                    used[k] |= ok & (lm.confidence >= SEEN)
        elif model is not None:
            if stored:
                lm, crop = held[k]
            else:
                lm = model(image, crop)
                held[k] = lm, crop
            joints = bias.correct(lm.joints, crop) if bias is not None else lm.joints
            z, s = fix_sides(joints, pred)
            conf = lm.confidence
            r = _landmark_noise(conf, settings)
            ok = _agrees(z, pred, ppred, r, settings)
            if probation:
                # is there a person the model reads? (its own presence score: on a person it
                # stays near 1, on a figure it does not read it wanders)
                seen.append(lm.presence)
                ok[:] = False
                if k == settings.agreement_frames:
                    model_fails = (np.median(seen) < settings.min_presence
                                   or min(seen) < settings.min_presence / 2)
            elif (model_fails or (ok & (conf >= SEEN))[:BODY].sum() < settings.min_agreeing
                  or lm.presence < 0.5):
                ok[:] = False  # the model is lost or sees something else: the flow carries on
            elif early:
                ok &= bad  # the probation's frames, passed: only where the flow was lost
            if n_j > BODY and not early and ok[:BODY].any():
                ok, ppred, refused = _regate_detail(z, conf, ok, pred, ppred, r, settings)
                pp[k], suspect[k] = ppred, suspect[k] | refused
            swaps += s if ok[:BODY].any() else 0
            x, p = _correct(pred, ppred, z, r, ok)
            used[k] = ok & (conf >= SEEN)  # a hidden joint's guess confirms nothing
            crop = _next_crop(lm, x)
        else:
            x, p = pred, ppred
        xf[k], pf[k] = x, p
        if progress is not None and not stored:
            progress()
        if probation and k == settings.agreement_frames and not model_fails:
            # the model reads this person: the probation's frames again, with its landmarks
            replaying, passed, k = True, True, 1
            x, p = xf[0].copy(), pf[0].copy()
            crop = start_crop
            continue
        if replaying and k == settings.agreement_frames:
            replaying = False
        k += 1
    # a pass too short to finish the probation never used the model: nor does its rerun
    seen_again = {"landmarks": held, "model_fails": model_fails if again else not passed}
    return (xf, pf, xp, pp, fb, suspect, used, swaps), seen_again


def _smooth(xf, pf, xp, pp):
    """Rauch–Tung–Striebel: each frame informed by the frames after it in the pass."""
    xs, ps = xf.copy(), pf.copy()
    for k in range(len(xf) - 2, -1, -1):
        c = pf[k] / np.maximum(pp[k + 1], TINY)
        xs[k] = xf[k] + c[:, None] * (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + c ** 2 * (ps[k + 1] - pp[k + 1])
    return xs, ps


def track_fused(frames, colour, keys: dict[int, np.ndarray], start: int, model,
                settings: TrackSettings = TrackSettings(), start_var: float = TINY,
                start_crop: Crop | None = None, progress=None,
                start_image: np.ndarray | None = None) -> tuple[Tracks, dict]:
    """Track from frame index ``start`` both ways through ``frames`` (grey images), with
    ``colour(i)`` giving frame ``i``'s BGR image for ``model`` (a :class:`LandmarkModel`,
    or None for the flow and the keys alone). ``keys`` includes ``start``; ``start_var`` is
    the start position's variance (0 for clicked joints, the model's for a detection);
    ``start_image`` (the start frame in colour, with clicked joints) lets the model's
    joint definitions be fitted to the user's there, as at every other key
    (:class:`JointBias`).

    Returns the tracks (flagged: the flow was suspect and no landmark confirmed the joint)
    and counts (``model_share``: joint-frames a landmark was used for; ``side_swaps``).
    """
    n = len(frames)
    n_j = keys[start].shape[0]
    pos = np.zeros((n, n_j, 2))
    fb = np.zeros((n, n_j))
    flagged = np.zeros((n, n_j), dtype=bool)
    used_all = np.zeros((n, n_j), dtype=bool)
    swaps = 0
    tick = (lambda: progress(1)) if progress is not None else None
    bias = JointBias(n_j) if model is not None else None  # taught by every key, both ways
    first, first_var = keys[start].astype(np.float64), np.full(n_j, float(start_var))
    if bias is not None and start_image is not None:  # clicked joints at the start
        key_crop = crop_from_joints(first[:BODY])
        lm = model(start_image, key_crop)
        bias.learn(lm, first, key_crop)
        # a detail joint not clicked starts where the model puts it
        z, _ = fix_sides(bias.correct(lm.joints, key_crop), first)
        lost = ~np.isfinite(first).all(axis=1)
        first[lost] = z[lost]
        first_var[lost] = (settings.model_noise / np.maximum(lm.confidence[lost], 0.05)) ** 2
    if not np.isfinite(first).all():
        raise InputError("tracking a joint not given at the start needs the landmark model")
    orders = (list(range(start, -1, -1)), list(range(start, n)))
    taught = bias.count if bias is not None else 0
    runs = [_filter(frames, colour, order, first, first_var, keys, model, settings,
                    start_crop, tick, bias) for order in orders]
    if bias is not None and bias.count > taught:
        # keys past the start moved the model's joints only for the frames after them in
        # each pass: both passes again, from what they saw, with what all the keys taught
        runs = [_filter(frames, colour, order, first, first_var, keys, model, settings,
                        start_crop, None, bias, again) for order, (_, again) in zip(orders, runs)]
    for order, ((xf, pf, xp, pp, fbe, bad, used, s), _) in zip(orders, runs):
        xs, _ = _smooth(xf, pf, xp, pp)
        idx = np.array(order)
        pos[idx], fb[idx] = xs, fbe
        flagged[idx] = bad & ~used
        used_all[idx] |= used
        swaps += s
    flagged[start] = False
    share = float(used_all[:, :BODY].mean()) if model is not None else 0.0
    stats = {"model_share": share, "side_swaps": swaps}
    return Tracks(pos, fb, flagged), stats
