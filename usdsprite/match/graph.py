"""The source's transition graph: which moves the time model offers, and what they cost.

From source frame ``s'`` the next pick can be

- a **hold** (``s'`` again; priced by the freeze penalty in :mod:`usdsprite.match.dp`),
- an **advance** to ``s' + k``, ``1 <= k <= max_skip``, within one clip (frame numbers
  consecutive); ``k = 1`` is free, each further frame costs ``skip_penalty``,
- a **jump** along one of the graph's edges: the ``jump_candidates`` frames whose
  poses are nearest to ``nxt(s')`` (the frame that would have followed), each the
  best frame of its own neighbourhood (a local minimum along the source, as video
  textures keep only local minima of their transition costs, Schodl et al. 2000).
  A jump costs ``jump_penalty + jump_distance_weight * D(nxt(s'), s)``, plus
  ``stutter_penalty`` when it goes back by at most ``stutter_window`` frames.

On long sources the landing places are searched on a stride-``g`` grid of
frames and each found place is refined to the best frame around it, which
keeps the search at ``(S / g)^2`` pose costs instead of ``S^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from usdsprite.match.features import PoseFeatures, cost_block, embed
from usdsprite.match.settings import MatchSettings

#: Backpointer codes keep the transition in 5 bits: advances, then graph jumps, 31 a cut.
CUT_CODE = 31
MAX_IN_DEGREE_CODES = 31


@dataclass(frozen=True)
class SourceGraph:
    """Moves the time model offers over a source of ``S`` frames.

    Attributes
    ----------
    valid : bool (S,)
        Frames that may be shown (usable pose, not excluded).
    advance_ok : bool (S, K)
        ``advance_ok[s, k-1]``: ``s - k -> s`` is an advance within one clip.
    run : uint8 (S,)
        How many frames before ``s`` are numbered consecutively up to it (at most K): an
        advance by ``k <= run[s]`` stays in one clip (the search's form of ``advance_ok``,
        whose other condition, both ends valid, it has as +inf values).
    nxt : int64 (S,)
        The frame that plays after ``s`` (``s`` itself at the end of a clip).
    in_ptr, in_src, in_cost : CSR arrays
        Jump edges into each frame: departures and costs.
    left, right : float32 (S, E)
        Embedded source features, for pose costs between source frames.
    constant : float
        Added to ``left[a] . right[b]`` gives the pose cost of ``a`` against ``b``.
    stutter_start, stutter_end : int64 (S,)
        A cut into ``s`` from ``s' in (s, stutter_end[s]]`` goes back by 1 to
        ``stutter_window`` frame numbers, a stutter (it costs ``stutter_penalty`` more);
        ``stutter_start[s']`` is the first ``s`` it is a stutter to cut into from ``s'``
        (``s'`` itself when there is none). Both are ``arange(S)`` without the penalty.
    """

    valid: np.ndarray
    advance_ok: np.ndarray
    run: np.ndarray
    nxt: np.ndarray
    in_ptr: np.ndarray
    in_src: np.ndarray
    in_cost: np.ndarray
    left: np.ndarray
    right: np.ndarray
    constant: float
    stutter_start: np.ndarray
    stutter_end: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.valid)

    def skip_costs(self, settings: MatchSettings) -> np.ndarray:
        return settings.skip_penalty * np.arange(settings.max_skip, dtype=np.float64)

    def edges(self) -> list[tuple[int, int, float]]:
        """All jump edges as (departure, landing, cost), for tests and reports."""
        out = []
        for s in range(self.n_frames):
            for e in range(self.in_ptr[s], self.in_ptr[s + 1]):
                out.append((int(self.in_src[e]), s, float(self.in_cost[e])))
        return out


def search_stride(n_frames: int, settings: MatchSettings) -> int:
    if settings.jump_search_stride:
        return settings.jump_search_stride
    return 1 if n_frames <= 6000 else math.ceil(n_frames / 6000)


@njit(cache=True)
def _local_minima_topk(block, rows, grid_frames, valid_grid, k, exclusion, radius, out):
    """For each row, the ``k`` lowest local minima (over +-radius grid cells), far from the row."""
    n = block.shape[1]
    for r in range(block.shape[0]):
        best_v = np.full(k, np.inf)
        best_i = np.full(k, -1, dtype=np.int64)
        origin = rows[r]
        for i in range(n):
            if not valid_grid[i]:
                continue
            if abs(grid_frames[i] - origin) <= exclusion:
                continue
            v = block[r, i]
            if v >= best_v[k - 1]:
                continue
            is_min = True
            for j in range(max(0, i - radius), min(n, i + radius + 1)):
                if j != i and valid_grid[j] and (block[r, j] < v or (block[r, j] == v and j < i)):
                    is_min = False
                    break
            if not is_min:
                continue
            pos = k - 1
            while pos > 0 and best_v[pos - 1] > v:
                best_v[pos] = best_v[pos - 1]
                best_i[pos] = best_i[pos - 1]
                pos -= 1
            best_v[pos] = v
            best_i[pos] = i
        for q in range(k):
            out[r, q] = best_i[q]


@njit(cache=True)
def _refined_edges(candidates, grid_frames, stride, nxt, valid, left, right, scale, offset,
                   max_skip, jump_penalty, distance_weight, stutter_penalty, stutter_window,
                   out_dep, out_land, out_cost):
    """Refine each departure's grid candidates to the best frame nearby; return the edge count."""
    n_src = len(valid)
    n_edges = 0
    half = stride // 2
    for dep in range(n_src):
        if not valid[dep]:
            continue
        d = nxt[dep]
        g = min(int((d + half) // stride), candidates.shape[0] - 1)
        for q in range(candidates.shape[1]):
            c = candidates[g, q]
            if c < 0:
                continue
            centre = grid_frames[c]
            best = -1
            best_v = np.inf
            for s in range(max(0, centre - half), min(n_src, centre - half + stride)):
                if not valid[s] or (s >= dep and s <= dep + max_skip):
                    continue
                v = offset
                for e in range(left.shape[1]):
                    v += left[d, e] * right[s, e]
                v = max(v * scale, 0.0)
                if v < best_v:
                    best_v = v
                    best = s
            if best < 0:
                continue
            dup = False
            for e in range(n_edges - q, n_edges):
                if e >= 0 and out_dep[e] == dep and out_land[e] == best:
                    dup = True
            if dup:
                continue
            cost = jump_penalty + distance_weight * best_v
            if best < dep and dep - best <= stutter_window:
                cost += stutter_penalty
            out_dep[n_edges] = dep
            out_land[n_edges] = best
            out_cost[n_edges] = cost
            n_edges += 1
    return n_edges


def build_graph(frames: np.ndarray, feat: PoseFeatures, settings: MatchSettings,
                block_rows: int = 512) -> SourceGraph:
    """The transition graph of a source with frame numbers ``frames`` and features ``feat``."""
    n = len(frames)
    valid = feat.usable.copy()
    for a, b in settings.exclude:
        valid &= ~((frames >= a) & (frames <= b))
    consecutive = np.diff(frames) == 1
    k_max = settings.max_skip
    adv = np.zeros((n, k_max), dtype=bool)
    run = np.zeros(n, dtype=np.uint8)
    for k in range(1, k_max + 1):
        if n > k:
            consecutive_k = frames[k:] - frames[:-k] == k
            adv[k:, k - 1] = valid[k:] & valid[:-k] & consecutive_k
            run[k:] += consecutive_k
    nxt = np.arange(n, dtype=np.int64)
    step = np.zeros(n, dtype=bool)
    step[:-1] = consecutive & valid[1:]
    nxt[step] += 1

    left, right = embed(feat, "left"), embed(feat, "right")
    k = settings.jump_candidates
    dep, land, cost = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    if k > 0 and valid.sum() > 1:
        stride = search_stride(n, settings)
        grid = np.arange(0, n, stride, dtype=np.int64)
        valid_grid = valid[grid]
        radius = max(1, math.ceil(max(2, k_max) / stride))
        exclusion = k_max + stride
        candidates = np.full((len(grid), k), -1, dtype=np.int64)
        right_grid = right[grid]
        for r0 in range(0, len(grid), block_rows):
            rows = grid[r0:r0 + block_rows]
            block = cost_block(left[rows], right_grid, feat.constant)
            _local_minima_topk(block, rows, grid, valid_grid, k, exclusion, radius,
                               candidates[r0:r0 + block_rows])
        cap = n * k
        dep, land, cost = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap)
        m = _refined_edges(candidates, grid, stride, nxt, valid, left, right, 1.0,
                           feat.constant, k_max, settings.jump_penalty,
                           settings.jump_distance_weight, settings.stutter_penalty,
                           settings.stutter_window, dep, land, cost)
        dep, land, cost = dep[:m], land[:m], cost[:m]
    in_ptr, in_src, in_cost = _incoming(n, dep, land, cost, MAX_IN_DEGREE_CODES - k_max)
    start, end = stutter_windows(frames, settings)
    return SourceGraph(valid, adv, run, nxt, in_ptr, in_src, in_cost, left, right, feat.constant,
                       start, end)


def stutter_windows(frames: np.ndarray, settings: MatchSettings) -> tuple[np.ndarray, np.ndarray]:
    """``stutter_start`` and ``stutter_end`` of :class:`SourceGraph` for increasing source
    frame numbers ``frames``: a jump back by 1 to ``stutter_window`` frame numbers is a
    stutter, as :func:`usdsprite.match.stats.remap_stats` counts them."""
    frames = np.asarray(frames, np.int64)
    if settings.stutter_penalty <= 0 or settings.stutter_window <= 0:
        return np.arange(len(frames), dtype=np.int64), np.arange(len(frames), dtype=np.int64)
    w = settings.stutter_window
    start = np.searchsorted(frames, frames - w, side="left").astype(np.int64)
    end = (np.searchsorted(frames, frames + w, side="right") - 1).astype(np.int64)
    return start, end


def _incoming(n, dep, land, cost, cap):
    """CSR of incoming edges per landing frame, cheapest ``cap`` kept, then by departure."""
    order = np.lexsort((dep, cost, land))
    dep, land, cost = dep[order], land[order], cost[order]
    rank = np.arange(len(land)) - np.searchsorted(land, land)  # place among its landing's edges
    keep = rank < cap
    dep, land, cost = dep[keep], land[keep], cost[keep]
    order = np.lexsort((dep, land))
    dep, land, cost = dep[order], land[order], cost[order]
    ptr = np.searchsorted(land, np.arange(n + 1)).astype(np.int32)
    return ptr, dep.astype(np.int32), cost.astype(np.float32)

