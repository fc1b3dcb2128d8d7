"""What a user would try first, for comparison: per-frame nearest neighbour and DTW.

Both use the matcher's own pose cost, so only the time model differs:

- nearest neighbour: each target frame takes its cheapest source frame, no time model;
- DTW: the best monotone alignment of the whole target to any stretch of the source
  (subsequence DTW: open begin and end, steps (1,1), (1,0), (0,1)); each target frame
  takes the last source frame aligned to it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.match.features import cost_matrix, estimate_roll, pose_features
from usdsprite.match.settings import MatchSettings


def pose_costs(source: SkeletonSequence, target: SkeletonSequence,
               settings: MatchSettings = MatchSettings()) -> np.ndarray:
    """``float32 (T, S)``: the matcher's pose cost (its roll estimate included), unusable
    source frames at +inf."""
    roll = estimate_roll(source, target, settings)
    sf, tf = pose_features(source, settings), pose_features(target, settings, roll)
    c = cost_matrix(tf, sf)
    c[:, ~sf.usable] = np.inf
    return c


def nearest_neighbour(costs: np.ndarray) -> np.ndarray:
    """``int64 (T,)``: the cheapest source index per target frame."""
    return np.argmin(costs, axis=1)


@njit(cache=True)
def _subsequence_dtw(c):
    n_t, n_s = c.shape
    acc = np.empty((n_t, n_s))
    step = np.zeros((n_t, n_s), dtype=np.int8)  # 0 diagonal, 1 from (t-1, s), 2 from (t, s-1)
    for s in range(n_s):
        acc[0, s] = c[0, s]
    for t in range(1, n_t):
        for s in range(n_s):
            best = acc[t - 1, s]
            arg = 1
            if s > 0:
                if acc[t - 1, s - 1] <= best:
                    best = acc[t - 1, s - 1]
                    arg = 0
                if acc[t, s - 1] < best:
                    best = acc[t, s - 1]
                    arg = 2
            acc[t, s] = c[t, s] + best
            step[t, s] = arg
    s = np.argmin(acc[n_t - 1])
    out = np.empty(n_t, dtype=np.int64)
    t = n_t - 1
    out[t] = s
    while t > 0:
        a = step[t, s]
        if a == 0:
            t -= 1
            s -= 1
            out[t] = s
        elif a == 1:
            t -= 1
            out[t] = s
        else:
            s -= 1
    return out


def dtw_alignment(costs: np.ndarray) -> np.ndarray:
    """``int64 (T,)``: source index per target frame from subsequence DTW."""
    c = np.where(np.isfinite(costs), costs, 1e6).astype(np.float64)
    return _subsequence_dtw(c)
