"""Pose features and the pose cost: what the viewer compares when a filmed frame stands in
for a target pose.

Three kinds of term, each with its own weight in :class:`MatchSettings`:

- **relative angles** (the paper's): for every two limbs that share a joint, with ``u``
  and ``v`` pointing away from it, ``theta = angle(v) - angle(u)``; term
  ``angle_weight * (2 - 2 cos(theta_i - theta_j))``;
- **length ratios**: ``rho = log(|v| / |u|)`` of the same pairs, minus that pair's median
  over the whole sequence, so another body's proportions (limbs 20 % longer) shift
  nothing and only foreshortening is compared; term ``ratio_weight * (rho_i - rho_j)^2``;
- **on-screen directions**: for every limb, the angle ``phi`` it points at in the image;
  term ``direction_weight * (2 - 2 cos(phi_i - phi_j))``.

Why the third: the sprite is shown as filmed, nothing rotates it. Relative angles alone
let errors add up along each chain (shoulder, elbow and wrist each a little off give a
hand pointing elsewhere) and cannot tell a standing pose from the same pose lying down;
the viewer sees directions on screen. The directions do depend on camera roll, which the
first two terms ignore: a target filmed with a slightly rolled camera is handled by the
matcher's roll estimate (``max_roll``, see :func:`estimate_roll`), which turns the target's
directions back by the roll between the two sequences before they are compared.
The defaults weigh the directions alone (``angle_weight`` and ``ratio_weight`` 0): the
grid of ``benchmarks/match_quality.py --tune`` chose them on the tuned cases, where the
relative angles added error on screen; the roll estimate still compares relative angles.

The cost between two frames is the weighted mean of the terms over the limbs and pairs,
each kind averaged on its own and the kinds added; a term missing in either frame (a joint
not visible, confidence below ``min_confidence``) contributes ``missing_cost`` times its
kind's weight instead, the same for every candidate frame, so it neither attracts nor
repels. The fast path writes this as one matrix product of embedded feature vectors
(:func:`embed`); :func:`cost_reference` is the readable definition the tests hold it to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdsprite.core.skeleton import SkeletonSequence, Topology
from usdsprite.errors import MatchError
from usdsprite.match.settings import MatchSettings


def limb_pairs(topology: Topology) -> np.ndarray:
    """``int64 (P, 3)``: (shared joint, end of limb a, end of limb b) of every adjacent pair."""
    neighbours = [[] for _ in range(topology.n_joints)]
    for parent, child in topology.limbs:
        neighbours[parent].append(int(child))
        neighbours[child].append(int(parent))
    pairs = []
    for j, nb in enumerate(neighbours):
        nb = sorted(nb)
        for x in range(len(nb)):
            for y in range(x + 1, len(nb)):
                pairs.append((j, nb[x], nb[y]))
    return np.array(pairs, dtype=np.int64).reshape(-1, 3)


def _part_weights(topology: Topology, settings: MatchSettings) -> np.ndarray:
    """Per joint, the weight of the part of detail it belongs to (``foot_weight`` for heels
    and toes, ``hand_weight`` for index and thumb), 1 for the body's joints."""
    from usdsprite.core.skeleton import DETAIL
    w = np.ones(topology.n_joints)
    for part, weight in (("feet", settings.foot_weight), ("hands", settings.hand_weight)):
        for joint, _ in DETAIL[part]:
            if joint in topology.names:
                w[topology.names.index(joint)] = weight
    return w


def _joint_weights(topology: Topology, joint_weights=()) -> np.ndarray:
    w = np.ones(topology.n_joints)
    for name, value in joint_weights:
        try:
            w[topology.index(name)] = value
        except Exception as exc:
            raise MatchError(f"joint weight for {name!r}: {exc}") from None
    return w


def limb_angles(positions: np.ndarray, topology: Topology) -> np.ndarray:
    """``float64 (F, L)``: the on-screen angle of every limb, parent to child (NaN where missing)."""
    limbs = topology.limbs
    d = positions[:, limbs[:, 1]] - positions[:, limbs[:, 0]]
    return np.arctan2(d[..., 1], d[..., 0])


def mean_gap(da: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Degrees: the mean over the last axis (limbs) of how far apart two sets of limb angles
    (:func:`limb_angles`) point, over the limbs present in both; broadcasts."""
    d = np.abs((da - db + np.pi) % (2 * np.pi) - np.pi)
    both = np.isfinite(d)
    return np.degrees(np.where(both, d, 0).sum(axis=-1) / np.maximum(both.sum(axis=-1), 1))


@dataclass(frozen=True)
class PoseFeatures:
    """Features of every frame of one sequence: ``N`` terms (limb pairs, then limbs).

    Attributes
    ----------
    values : float64 (F, N, 3)
        Per term its feature vector, the kind's weight folded in: a pair's
        ``sqrt(aw) cos theta, sqrt(aw) sin theta, sqrt(rw) rho``, a limb's
        ``sqrt(dw) cos phi, sqrt(dw) sin phi, 0`` (0 where missing).
    mask : bool (F, N)
        Term usable in that frame.
    weights : float64 (N,)
        Term weights: joint weights, normalised to sum to 1 within each kind.
    missing : float64 (N,)
        What a term contributes when it is missing in one of the two frames.
    columns : bool (N, 3)
        Which of the three values a term has (limbs have two).
    usable : bool (F,)
        Frame has at least ``min_terms`` usable terms of non-zero weight.
    """

    values: np.ndarray
    mask: np.ndarray
    weights: np.ndarray
    missing: np.ndarray
    columns: np.ndarray
    usable: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    def take(self, index) -> "PoseFeatures":
        """The features of the frames at ``index`` (positions in this sequence)."""
        index = np.atleast_1d(np.asarray(index))
        return PoseFeatures(self.values[index], self.mask[index], self.weights, self.missing,
                            self.columns, self.usable[index])

    @property
    def constant(self) -> float:
        """The cost two frames would have if every term were missing."""
        return float((self.weights * self.missing).sum())


def _median_where(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(N,)``: the median of each column of ``x`` over the rows where ``mask`` holds (0 if none)."""
    out = np.zeros(x.shape[1])
    for n in range(x.shape[1]):
        if mask[:, n].any():
            out[n] = np.median(x[mask[:, n], n])
    return out


def estimate_roll(source: SkeletonSequence, target: SkeletonSequence, settings: MatchSettings,
                  max_frames: int = 1500) -> float:
    """Radians the target's camera is rolled against the source's, within ``max_roll``.

    Each of (at most ``max_frames``, evenly spread) target frames is paired with its nearest
    source frame by the roll-free terms (relative angles and ratios); the roll is the median
    difference of the on-screen limb directions over the better-matched half of those pairs,
    then clipped to ``+-max_roll``. A target whose people really lean differently from the
    source's can move the estimate by at most that much.
    """
    limit = np.radians(settings.max_roll)
    if limit <= 0 or settings.direction_weight <= 0:
        return 0.0
    free = settings.replace(direction_weight=0.0, angle_weight=max(settings.angle_weight, 1.0))
    ti = np.unique(np.linspace(0, target.n_frames - 1, min(max_frames, target.n_frames)).astype(int))
    si = np.unique(np.linspace(0, source.n_frames - 1, min(4 * max_frames, source.n_frames)).astype(int))
    tf, sf = pose_features(target.take(ti), free), pose_features(source.take(si), free)
    if not tf.usable.any() or not sf.usable.any():
        return 0.0
    c = cost_matrix(tf, sf)
    c[:, ~sf.usable] = np.inf
    nn = np.argmin(c, axis=1)
    best = c[np.arange(len(nn)), nn]
    keep = tf.usable & (best <= np.median(best[tf.usable]))
    ok_t, ok_s = _usable_joints(target, settings)[ti], _usable_joints(source, settings)[si]
    limbs = target.topology.limbs
    d = limb_angles(target.positions[ti], target.topology) - limb_angles(source.positions[si][nn],
                                                                          target.topology)
    both = ok_t[:, limbs].all(axis=2) & ok_s[nn][:, limbs].all(axis=2) & keep[:, None]
    if not both.any():
        return 0.0
    d = (d[both] + np.pi) % (2 * np.pi) - np.pi
    return float(np.clip(np.median(d), -limit, limit))


def direction_noise(seq: SkeletonSequence, settings: MatchSettings, most: int = 4096) -> float:
    """Radians: the typical noise of one limb's on-screen direction in ``seq``, a frame's own.

    A direction's second difference over three consecutive frames, ``phi[t-1] - 2 phi[t] +
    phi[t+1]``, is about 0 for motion (smooth at the frame rate) and has ``6 sigma^2``
    variance for noise of ``sigma`` each frame. Per frame (at most ``most`` of them, evenly
    spread) the mean absolute second difference over the limbs present in all three frames;
    the median over the frames, taken as the mean absolute value of a Gaussian (``0.798`` of
    its spread), over ``sqrt(6)``. A detector's jitter, leg swaps and dropped joints raise
    it; motion capture and tracked footage stay low.
    """
    limbs = seq.topology.limbs
    frames = seq.frames
    if seq.n_frames < 3 or not len(limbs):
        return 0.0
    centre = np.flatnonzero((frames[1:-1] - frames[:-2] == 1) & (frames[2:] - frames[1:-1] == 1)) + 1
    if not len(centre):
        return 0.0
    centre = centre[np.unique(np.linspace(0, len(centre) - 1, min(most, len(centre))).astype(np.int64))]
    rows = np.stack([centre - 1, centre, centre + 1])  # (3, K)
    ok = _usable_joints(seq, settings)[rows][..., limbs].all(axis=-1)
    phi = np.where(ok, limb_angles(seq.positions[rows.ravel()], seq.topology).reshape(3, len(centre), -1),
                   np.nan)
    d2 = np.abs((phi[0] - 2 * phi[1] + phi[2] + np.pi) % (2 * np.pi) - np.pi)
    present = np.isfinite(d2)
    counts = present.sum(axis=1)
    if not (counts > 0).any():
        return 0.0
    per_frame = np.where(present, d2, 0.0).sum(axis=1)[counts > 0] / counts[counts > 0]
    return float(np.median(per_frame) / 0.798 / np.sqrt(6.0))


def _usable_joints(seq: SkeletonSequence, settings: MatchSettings) -> np.ndarray:
    return seq.visible & (seq.confidence >= settings.min_confidence) & ~seq.missing


#: Frames worked on at a time: whole-sequence temporaries of a 216,000-frame source came to
#: gigabytes, and fresh memory is slow to fault in on virtual machines.
ROWS = 16384


def _pair_terms(pos, ok, pairs):
    """cos, sin and log length ratio of every adjacent pair, and where they are usable."""
    centre, a, b = pos[:, pairs[:, 0]], pos[:, pairs[:, 1]], pos[:, pairs[:, 2]]
    u, v = a - centre, b - centre
    lu, lv = np.hypot(u[..., 0], u[..., 1]), np.hypot(v[..., 0], v[..., 1])
    mask = ok[:, pairs].all(axis=2) & (lu > 1e-6) & (lv > 1e-6)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = lu * lv
        cos = (u * v).sum(axis=-1) / norm
        sin = (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]) / norm
        rho = np.log(lv / lu)
    return cos, sin, rho, mask


def _frame_values(pos, ok, topology, pair_terms, settings, roll, rho_median):
    """Values and masks of a block of frames (pairs, then limbs), 0 where missing;
    ``pair_terms``: the block's :func:`_pair_terms` (None without pair terms)."""
    aw, rw, dw = settings.angle_weight, settings.ratio_weight, settings.direction_weight
    limbs = topology.limbs
    values, masks = [], []
    if pair_terms is not None:
        cos, sin, rho, mask = pair_terms
        rho = rho - rho_median  # this body's proportions taken out
        with np.errstate(invalid="ignore"):  # where a pair is missing (masked below)
            values.append(np.stack([np.sqrt(aw) * cos, np.sqrt(aw) * sin, np.sqrt(rw) * rho], axis=-1))
        masks.append(mask)
    if dw > 0 and len(limbs):
        phi = limb_angles(pos, topology) - roll
        d = pos[:, limbs[:, 1]] - pos[:, limbs[:, 0]]
        mask = ok[:, limbs].all(axis=2) & (np.hypot(d[..., 0], d[..., 1]) > 1e-6)
        zero = np.zeros_like(phi)
        values.append(np.stack([np.sqrt(dw) * np.cos(phi), np.sqrt(dw) * np.sin(phi), zero], axis=-1))
        masks.append(mask)
    values = np.concatenate(values, axis=1)
    mask = np.concatenate(masks, axis=1)
    return np.where(mask[..., None], values, 0.0), mask


def pose_features(seq: SkeletonSequence, settings: MatchSettings, roll: float = 0.0) -> PoseFeatures:
    """The features of every frame of ``seq``; ``roll`` (radians) is taken off its directions."""
    pairs = limb_pairs(seq.topology)
    limbs = seq.topology.limbs
    aw, rw, dw = settings.angle_weight, settings.ratio_weight, settings.direction_weight
    if len(pairs) == 0 and aw + rw > 0:
        raise MatchError("the skeleton has no two adjacent limbs to compare")
    jw = _joint_weights(seq.topology, settings.joint_weights)
    part = _part_weights(seq.topology, settings)
    ok = _usable_joints(seq, settings)
    pos = seq.positions
    blocks = range(0, seq.n_frames, ROWS)
    weights, missing, columns = [], [], []
    rho_median, terms = 0.0, [None] * len(blocks)
    if aw + rw > 0:  # the pairs' terms first: the ratios' medians are over the whole sequence
        terms = [_pair_terms(pos[b:b + ROWS], ok[b:b + ROWS], pairs) for b in blocks]
        rho_median = _median_where(np.concatenate([t[2] for t in terms]),
                                   np.concatenate([t[3] for t in terms]))
        factor = np.ones(len(pairs))  # a pair with a detail joint weighs that part's weight
        for k in range(3):
            detail = part[pairs[:, k]] != 1
            factor[detail] = part[pairs[detail, k]]
        weights.append(jw[pairs].min(axis=1) * factor)
        missing.append(np.full(len(pairs), settings.missing_cost * (aw + rw)))
        columns.append(np.tile([True, True, rw > 0], (len(pairs), 1)))
    if dw > 0 and len(limbs):
        weights.append(jw[limbs].min(axis=1) * part[limbs[:, 1]])
        missing.append(np.full(len(limbs), settings.missing_cost * dw))
        columns.append(np.tile([True, True, False], (len(limbs), 1)))
    if not weights:
        raise MatchError("every pose term has weight 0 (angle, ratio and direction weights): "
                         "nothing left to match")
    n_first = len(weights[0])
    for k, w in enumerate(weights):
        total = w.sum()
        if total <= 0:
            raise MatchError("every limb has joint weight 0: nothing left to match")
        weights[k] = w / total
    weights = np.concatenate(weights)
    n_terms = len(weights)
    values = np.empty((seq.n_frames, n_terms, 3))
    mask = np.empty((seq.n_frames, n_terms), dtype=bool)
    for b, pair_terms in zip(blocks, terms):
        values[b:b + ROWS], mask[b:b + ROWS] = _frame_values(
            pos[b:b + ROWS], ok[b:b + ROWS], seq.topology, pair_terms, settings, roll, rho_median)
    usable = (mask[:, :n_first] & (weights[:n_first] > 0)).sum(axis=1) >= max(settings.min_terms, 1)
    return PoseFeatures(values, mask, weights, np.concatenate(missing), np.concatenate(columns),
                        usable)


def cost_reference(fa: PoseFeatures, fb: PoseFeatures, settings: MatchSettings | None = None) -> np.ndarray:
    """``float64 (Fa, Fb)``: the pose cost, term by term (the definition; slow)."""
    w, c = fa.weights, fa.missing
    out = np.empty((fa.n_frames, fb.n_frames))
    for i in range(fa.n_frames):
        for j in range(fb.n_frames):
            total = 0.0
            for p in range(len(w)):
                if fa.mask[i, p] and fb.mask[j, p]:
                    d = float(((fa.values[i, p] - fb.values[j, p]) ** 2).sum())
                else:
                    d = c[p]
                total += w[p] * d
            out[i, j] = total
    return out


def term_names(topology: Topology, settings: MatchSettings) -> list[str]:
    """The name of every term of :func:`pose_features`, in its order: a pair of limbs
    ``"l_elbow: l_shoulder/l_wrist"`` (its joint first), a limb ``"l_elbow-l_wrist"``."""
    n = topology.names
    names = []
    if settings.angle_weight + settings.ratio_weight > 0:
        names += [f"{n[j]}: {n[a]}/{n[b]}" for j, a, b in limb_pairs(topology).tolist()]
    if settings.direction_weight > 0:
        names += [f"{n[a]}-{n[b]}" for a, b in topology.limbs.tolist()]
    return names


def term_costs(fa: PoseFeatures, i: int, fb: PoseFeatures, j: int) -> np.ndarray:
    """``float64 (N,)``: what each term adds to the pose cost of frame ``i`` of ``fa`` against
    frame ``j`` of ``fb`` (they sum to :func:`cost_reference`'s entry: the cost split per limb)."""
    both = fa.mask[i] & fb.mask[j]
    d = ((fa.values[i] - fb.values[j]) ** 2).sum(axis=-1)
    return fa.weights * np.where(both, d, fa.missing)


def embed(feat: PoseFeatures, side: str, compact: bool = False) -> np.ndarray:
    """``float32 (F, E)`` vectors whose products plus :attr:`PoseFeatures.constant` give the cost.

    With ``a = w m (|f|^2 - c/2)``: left ``[a, m, -2 w m f]``, right ``[m, a, m f]``, so
    ``left_i . right_j = sum_n w m_i m_j (d_n - c_n)``. When no term is missing in either
    sequence, ``compact`` sums the first two blocks to one column each. Made :data:`ROWS`
    frames at a time.
    """
    cols = feat.columns.ravel()
    wf = np.repeat(feat.weights, 3)[cols][None, :]
    w = feat.weights[None, :]
    n_terms = len(feat.weights)
    out = np.empty((feat.n_frames, (2 if compact else 2 * n_terms) + int(cols.sum())), np.float32)
    for b in range(0, feat.n_frames, ROWS):
        values, m = feat.values[b:b + ROWS], feat.mask[b:b + ROWS].astype(np.float64)
        n = len(m)
        sq = (values ** 2).sum(axis=-1)
        a = w * m * (sq - feat.missing[None, :] / 2)
        f = (values * m[..., None]).reshape(n, -1)[:, cols]
        if compact:
            one = np.ones((n, 1))
            a = a.sum(axis=1, keepdims=True)
            parts = [a, one, -2 * wf * f] if side == "left" else [one, a, f]
        else:
            parts = [a, m, -2 * wf * f] if side == "left" else [m, a, f]
        out[b:b + n] = np.concatenate(parts, axis=1)
    return out


def cost_block(left: np.ndarray, right: np.ndarray, constant: float) -> np.ndarray:
    """``float32 (len(left), len(right))`` pose costs from embedded vectors (one GEMM)."""
    out = left @ right.T
    out += np.float32(constant)
    np.maximum(out, 0.0, out=out)  # float rounding can dip a perfect match below zero
    return out


def cost_matrix(fa: PoseFeatures, fb: PoseFeatures, settings: MatchSettings | None = None) -> np.ndarray:
    """``float32 (Fa, Fb)``: all pose costs at once (for small inputs and tests)."""
    return cost_block(embed(fa, "left"), embed(fb, "right"), fa.constant)


def baseline_vectors(feat: PoseFeatures) -> np.ndarray:
    """``float64 (F, E)``: weighted features as plain vectors (0 where missing), for DTW and k-NN."""
    v = feat.values * np.sqrt(feat.weights)[None, :, None]
    return v.reshape(feat.n_frames, -1)[:, feat.columns.ravel()]
