"""Where each chosen frame goes on the target's screen: ``render --place target``.

For target frame ``t`` showing source frame ``r(t)``, a 2D similarity (a scale ``s`` and a
shift ``d``, no rotation: the sprite is shown as filmed) lands the source skeleton's root
(the pelvis) and body size on the target's::

    s * root_source(r(t)) + d = root_target(t),   s = size_target(t) / size_source(r(t))

Both sides are smoothed before they meet, so the tracker's jitter does not shake the
sprite: the target's root path and size over the whole shot (the target moves on
continuously), the source's root and size within each piece between two cuts (a piece plays
one stretch of footage). A steady target gives a steady sprite, and at a cut the sprite
stays where the target is instead of jumping to where the new frame was filmed.

The matrices map source pixels to target pixels, ``[[s, 0, dx], [0, s, dy], [0, 0, 1]]``
(x right, y down): what the remap stage records per target frame, the EXR header per file,
and the Nuke export as a Transform's curves. Pure numpy.
"""

from __future__ import annotations

import warnings

import numpy as np

from usdsprite.core.skeleton import Topology

ROOT = "pelvis"
#: Frames averaged around each frame (a centred window) when the paths are smoothed.
WINDOW = 9


def body_size(positions: np.ndarray, topology: Topology) -> np.ndarray:
    """``(F,)`` pixels: the mean on-screen length of the limbs present in each frame (NaN
    where none is)."""
    a, b = topology.limbs[:, 0], topology.limbs[:, 1]
    length = np.linalg.norm(positions[:, a] - positions[:, b], axis=2)
    present = np.isfinite(length)
    with np.errstate(invalid="ignore"):
        return np.where(present.any(axis=1), np.where(present, length, 0).sum(axis=1)
                        / np.maximum(present.sum(axis=1), 1), np.nan)


def root_path(positions: np.ndarray, topology: Topology) -> np.ndarray:
    """``(F, 2)``: the root joint, or the mean of the joints present where it is missing."""
    names = list(topology.names)
    root = positions[:, names.index(ROOT)] if ROOT in names else np.full(positions[:, 0].shape, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no joint: NaN, as meant
        mean = np.nanmean(positions, axis=1)
    return np.where(np.isfinite(root), root, mean)


def smoothed(values: np.ndarray, pieces: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """``values`` (F, D) averaged over a centred ``window`` inside each run of one piece
    label (the window shrinks at a piece's ends); NaNs are left out of the means, and a
    frame whose whole window is NaN takes the nearest finite value of its piece."""
    values = np.asarray(values, dtype=np.float64)
    flat = values.reshape(len(values), -1)
    out = np.empty_like(flat)
    edges = np.flatnonzero(np.diff(pieces)) + 1
    half = max(int(window), 1) // 2
    for a, b in zip(np.r_[0, edges], np.r_[edges, len(values)]):
        v = flat[a:b]
        ok = np.isfinite(v)
        csum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(np.where(ok, v, 0), axis=0)])
        ccount = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(ok, axis=0)])
        i = np.arange(b - a)
        lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, b - a)
        count = ccount[hi] - ccount[lo]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = (csum[hi] - csum[lo]) / count
        for d in range(v.shape[1]):
            good = np.flatnonzero(count[:, d] > 0)
            if len(good) and len(good) < len(i):
                near = good[np.clip(np.searchsorted(good, i), 0, len(good) - 1)]
                left = good[np.clip(np.searchsorted(good, i) - 1, 0, len(good) - 1)]
                near = np.where(np.abs(left - i) < np.abs(near - i), left, near)
                mean[:, d] = mean[near, d]
        out[a:b] = mean
    return out.reshape(values.shape)


def pieces_of(source_takes: np.ndarray, source_frames: np.ndarray, max_skip: int) -> np.ndarray:
    """``(T,)`` a label per target frame that changes at every cut: a move that is neither a
    hold nor a step of at most ``max_skip`` frames forward in one take."""
    step = np.diff(np.asarray(source_frames, dtype=np.int64))
    same = np.diff(np.asarray(source_takes, dtype=np.int64)) == 0
    cut = ~(same & (step >= 0) & (step <= max_skip))
    return np.r_[0, np.cumsum(cut)]


def placements(source_positions: np.ndarray, target_positions: np.ndarray, topology: Topology,
               pieces: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """``float64 (T, 3, 3)`` source-to-target pixel matrices, one per target frame.

    ``source_positions``: the joints of the source frame each target frame shows (T, J, 2);
    ``target_positions``: the target's (T, J, 2), on the same topology; ``pieces``: a label
    per target frame that changes at every cut (:func:`pieces_of`)."""
    whole = np.zeros(len(target_positions), np.int64)
    t_root = smoothed(root_path(target_positions, topology), whole, window)
    t_size = np.exp(smoothed(np.log(body_size(target_positions, topology))[:, None], whole, window))[:, 0]
    s_root = smoothed(root_path(source_positions, topology), pieces, window)
    s_size = np.exp(smoothed(np.log(body_size(source_positions, topology))[:, None], pieces, window))[:, 0]
    scale = t_size / s_size
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    out = np.zeros((len(scale), 3, 3))
    out[:, 0, 0] = out[:, 1, 1] = scale
    out[:, :2, 2] = np.where(np.isfinite(t_root - s_root), t_root - scale[:, None] * s_root, 0.0)
    out[:, 2, 2] = 1.0
    return out
