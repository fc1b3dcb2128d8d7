"""Where each chosen frame goes on the target's screen: ``render --place target``.

For target frame ``t`` showing source frame ``r(t)``, a 2D similarity (a scale ``s`` and a
shift ``d``, no rotation: the sprite is shown as filmed) lands the source skeleton's root
(the pelvis) and body size on the target's::

    s * root_source(r(t)) + d = root_target(t),   s = size_target(t) / size_source(r(t))

The roots are not taken as tracked: each path has its jitter taken off by a local quadratic
fit over a few frames of its own time (the source's along its frames, within each clip; the
target's along the shot), which keeps the motion itself (a hop's arc), and the sizes are
averaged likewise. So the placed root moves as the target's does, a steady target gives a
steady sprite, and at a cut the sprite stays where the target is instead of jumping to where
the new frame was filmed.

The matrices map source pixels to target pixels, ``[[s, 0, dx], [0, s, dy], [0, 0, 1]]``
(x right, y down): what the remap stage records per target frame, the EXR header per file,
and the Nuke export as a Transform's curves. Pure numpy.
"""

from __future__ import annotations

import warnings

import numpy as np

from usdsprite.core.skeleton import Topology

ROOT = "pelvis"
#: Frames a root path's local quadratic is fitted over (:func:`denoised`).
PATH_WINDOW = 7
#: Frames the size ratio is averaged over (sizes change slowly; a limb's length jitters).
WINDOW = 15


def body_size(positions: np.ndarray, topology: Topology) -> np.ndarray:
    """``(F,)`` pixels: the mean on-screen length of the limbs present in each frame (NaN
    where none is)."""
    limbs = topology.limbs
    d = positions[:, limbs[:, 1]] - positions[:, limbs[:, 0]]
    squared = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    present = ~np.isnan(squared)
    count = present.sum(axis=1)
    total = np.sqrt(np.where(present, squared, 0.0)).sum(axis=1)
    out = np.full(len(positions), np.nan)
    np.divide(total, count, out=out, where=count > 0)
    return out


def root_path(positions: np.ndarray, topology: Topology) -> np.ndarray:
    """``(F, 2)``: the root joint, or the mean of the joints present where it is missing."""
    names = list(topology.names)
    root = positions[:, names.index(ROOT)].astype(np.float64) if ROOT in names else \
        np.full(positions[:, 0].shape, np.nan)
    missing = np.isnan(root).any(axis=1)
    if missing.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no joint: NaN, as meant
            root[missing] = np.nanmean(positions[missing], axis=1)
    return root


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


def denoised(values: np.ndarray, pieces: np.ndarray, window: int = PATH_WINDOW) -> np.ndarray:
    """``values`` (F, D) with a local quadratic fitted over a centred ``window`` inside each
    run of one piece label (Savitzky and Golay's filter): it keeps motion to second order (a
    hop's arc, a step's start) and takes off what jitters from frame to frame. Where the
    window is cut short (a piece's ends) or holds NaNs, the fit is made over what it holds;
    with fewer than three values, their mean."""
    values = np.asarray(values, dtype=np.float64)
    flat = values.reshape(len(values), -1)
    out = flat.copy()
    h = max(int(window), 3) // 2
    j = np.arange(-h, h + 1)
    coef = (3 * (3 * h * h + 3 * h - 1) - 15 * j * j) / ((2 * h + 1) * (4 * h * h + 4 * h - 3))
    edges = np.flatnonzero(np.diff(pieces)) + 1
    for a, b in zip(np.r_[0, edges], np.r_[edges, len(values)]):
        v = flat[a:b]
        n = len(v)
        ok = np.isfinite(v).all(axis=1)
        if n > 2 * h:  # the interior, where the window is whole: one convolution
            inner = np.stack([np.convolve(v[:, d], coef[::-1], mode="valid") for d in range(v.shape[1])], 1)
            whole = np.convolve(ok.astype(float), np.ones(2 * h + 1), mode="valid") == 2 * h + 1
            out[a + h:b - h][whole] = inner[whole]
            rest = [i for i in range(n) if not (h <= i < n - h and whole[i - h])]
        else:
            rest = range(n)
        for i in rest:  # the ends, and windows with gaps: a fit to what is there
            lo, hi = max(i - h, 0), min(i + h + 1, n)
            k = np.arange(lo, hi)[ok[lo:hi]] - i
            if len(k) >= 3:
                basis = np.stack([np.ones(len(k)), k, k * k], axis=1)
                out[a + i] = np.linalg.lstsq(basis, v[k + i], rcond=None)[0][0]
            elif len(k):
                out[a + i] = v[k + i].mean(axis=0)
    return out.reshape(values.shape)


def clips_of(frames: np.ndarray) -> np.ndarray:
    """``(S,)`` a label per source frame that changes wherever the frame numbers do not run on
    by one (a gap, or the next take of a library)."""
    return np.r_[0, np.cumsum(np.diff(np.asarray(frames, dtype=np.int64)) != 1)]


def placements(source_positions: np.ndarray, source_frames: np.ndarray, picks: np.ndarray,
               target_positions: np.ndarray, topology: Topology, window: int = WINDOW,
               path_window: int = PATH_WINDOW) -> np.ndarray:
    """``float64 (T, 3, 3)`` source-to-target pixel matrices, one per target frame.

    ``source_positions`` (S, J, 2) and ``source_frames`` (S,): the whole source, whose root
    path and size are cleaned along its own frames (within each clip: a cut never smooths
    across); ``picks`` (T,): the source position each target frame shows;
    ``target_positions`` (T, J, 2): the target's, on the same topology, cleaned along the
    shot. ``window`` and ``path_window``: the frames sizes are averaged over and root paths
    fitted over (3 or less: the paths as they are)."""
    clips = clips_of(source_frames)
    whole = np.zeros(len(target_positions), np.int64)
    with np.errstate(divide="ignore"):
        s_size = np.log(body_size(source_positions, topology))
        t_size = np.log(body_size(target_positions, topology))
    s_size = smoothed(np.where(np.isfinite(s_size), s_size, np.nan)[:, None], clips, window)[:, 0]
    t_size = smoothed(np.where(np.isfinite(t_size), t_size, np.nan)[:, None], whole, window)[:, 0]
    scale = np.exp(t_size - s_size[picks])
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    s_root = denoised(root_path(source_positions, topology), clips, path_window)[picks]
    t_root = denoised(root_path(target_positions, topology), whole, path_window)
    shift = t_root - scale[:, None] * s_root
    out = np.zeros((len(scale), 3, 3))
    out[:, 0, 0] = out[:, 1, 1] = scale
    out[:, :2, 2] = np.where(np.isfinite(shift), shift, 0.0)
    out[:, 2, 2] = 1.0
    return out
