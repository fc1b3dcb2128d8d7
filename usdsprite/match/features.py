"""Pose features and the pose cost: relative angles and length ratios of adjacent limbs.

Two limbs are adjacent when they share a joint. For each such pair, with
``u`` and ``v`` the limbs pointing away from the shared joint, the feature is
the relative angle ``theta = angle(v) - angle(u)`` and the log length ratio
``rho = log(|v| / |u|)``. Both ignore where the person stands, how large they
are and a camera roll; the ratios carry some foreshortening.

The cost between two frames is the weighted mean over pairs of

    d = (cos ti - cos tj)^2 + (sin ti - sin tj)^2 + ratio_weight * (rho_i - rho_j)^2

(``2 - 2 cos`` of the angle difference plus the ratio term); a pair missing in
either frame contributes ``missing_cost`` instead, which is the same for every
candidate frame and so removes the term from the comparison rather than
poisoning it. The fast path writes this as one matrix product of embedded
feature vectors (:func:`embed`); :func:`cost_reference` is the readable
definition the tests hold it to.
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


def pair_weights(topology: Topology, joint_weights=()) -> np.ndarray:
    """``float64 (P,)``: each pair weighs the smallest weight of its three joints."""
    w = np.ones(topology.n_joints)
    for name, value in joint_weights:
        try:
            w[topology.index(name)] = value
        except Exception as exc:
            raise MatchError(f"joint weight for {name!r}: {exc}") from None
    pairs = limb_pairs(topology)
    return w[pairs].min(axis=1) if len(pairs) else np.zeros(0)


@dataclass(frozen=True)
class PoseFeatures:
    """Features of every frame of one sequence.

    Attributes
    ----------
    values : float64 (F, P, 3)
        ``cos theta``, ``sin theta``, ``sqrt(ratio_weight) * rho`` per pair (0 where missing).
    mask : bool (F, P)
        Pair usable in that frame.
    weights : float64 (P,)
        Pair weights.
    usable : bool (F,)
        Frame has at least ``min_terms`` usable pairs of non-zero weight.
    """

    values: np.ndarray
    mask: np.ndarray
    weights: np.ndarray
    usable: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]


def pose_features(seq: SkeletonSequence, settings: MatchSettings) -> PoseFeatures:
    """The pair features of every frame of ``seq``."""
    pairs = limb_pairs(seq.topology)
    if len(pairs) == 0:
        raise MatchError("the skeleton has no two adjacent limbs to compare")
    weights = pair_weights(seq.topology, settings.joint_weights)
    if weights.sum() <= 0:
        raise MatchError("every limb pair has weight 0: nothing left to match")
    ok = seq.visible & (seq.confidence >= settings.min_confidence) & ~seq.missing
    pos = seq.positions
    centre, a, b = pos[:, pairs[:, 0]], pos[:, pairs[:, 1]], pos[:, pairs[:, 2]]
    u, v = a - centre, b - centre
    lu, lv = np.hypot(u[..., 0], u[..., 1]), np.hypot(v[..., 0], v[..., 1])
    mask = ok[:, pairs].all(axis=2) & (lu > 1e-6) & (lv > 1e-6)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = lu * lv
        cos = (u * v).sum(axis=-1) / norm
        sin = (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]) / norm
        rho = np.log(lv / lu)
    values = np.stack([cos, sin, np.sqrt(settings.ratio_weight) * rho], axis=-1)
    values = np.where(mask[..., None], values, 0.0)
    usable = (mask & (weights > 0)).sum(axis=1) >= max(settings.min_terms, 1)
    return PoseFeatures(values, mask, weights, usable)


def cost_reference(fa: PoseFeatures, fb: PoseFeatures, settings: MatchSettings) -> np.ndarray:
    """``float64 (Fa, Fb)``: the pose cost, term by term (the definition; slow)."""
    w, c = fa.weights, settings.missing_cost
    out = np.empty((fa.n_frames, fb.n_frames))
    for i in range(fa.n_frames):
        for j in range(fb.n_frames):
            total = 0.0
            for p in range(len(w)):
                if fa.mask[i, p] and fb.mask[j, p]:
                    d = float(((fa.values[i, p] - fb.values[j, p]) ** 2).sum())
                else:
                    d = c
                total += w[p] * d
            out[i, j] = total / w.sum()
    return out


def embed(feat: PoseFeatures, settings: MatchSettings, side: str, compact: bool = False) -> np.ndarray:
    """``float32 (F, 5P)`` vectors whose products give the cost (see :func:`cost_block`).

    With ``a = w m (|f|^2 - c/2)``: left ``[a, m, -2 w m f]``, right ``[m, a, m f]``, so
    ``left_i . right_j = sum_p w m_i m_j (d_p - c)``. When no pair is missing in either
    sequence, ``compact`` sums the first two blocks to one column each (3P + 2 wide).
    """
    m = feat.mask.astype(np.float64)
    w = feat.weights[None, :]
    sq = (feat.values ** 2).sum(axis=-1)
    a = w * m * (sq - settings.missing_cost / 2)
    f = feat.values * m[..., None]
    if compact:
        one = np.ones((len(m), 1))
        a = a.sum(axis=1, keepdims=True)
        parts = ([a, one, (-2 * w[..., None] * f).reshape(len(m), -1)] if side == "left"
                 else [one, a, f.reshape(len(m), -1)])
        return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float32)
    if side == "left":
        parts = [a, m, (-2 * w[..., None] * f).reshape(len(m), -1)]
    else:
        parts = [m, a, f.reshape(len(m), -1)]
    return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float32)


def cost_block(left: np.ndarray, right: np.ndarray, weights: np.ndarray,
               settings: MatchSettings) -> np.ndarray:
    """``float32 (len(left), len(right))`` pose costs from embedded vectors (one GEMM)."""
    total = float(weights.sum())
    out = left @ right.T
    out += np.float32(settings.missing_cost * total)
    out *= np.float32(1.0 / total)
    np.maximum(out, 0.0, out=out)  # float rounding can dip a perfect match below zero
    return out


def cost_matrix(fa: PoseFeatures, fb: PoseFeatures, settings: MatchSettings) -> np.ndarray:
    """``float32 (Fa, Fb)``: all pose costs at once (for small inputs and tests)."""
    return cost_block(embed(fa, settings, "left"), embed(fb, settings, "right"), fa.weights, settings)


def baseline_vectors(feat: PoseFeatures) -> np.ndarray:
    """``float64 (F, 3P)``: weighted features as plain vectors (0 where missing), for DTW and k-NN."""
    return (feat.values * np.sqrt(feat.weights)[None, :, None]).reshape(feat.n_frames, -1)
