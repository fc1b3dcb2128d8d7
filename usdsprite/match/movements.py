"""Distinct movements: segmenting the source, and keeping one target movement in one of them.

After the articulated video sprites method: the atomic movements of the
source are delimited by the local maxima of its sequential matching cost
``q(s) = D(s, s+1)`` (the pose cost of simply playing on), at least
``movement_min_length`` frames apart; clip ends and unusable frames delimit
them too. The global pass's picks are then grouped into runs that stay in one
movement; runs shorter than ``min_run`` are merged into a neighbour, each run
is matched again restricted to its movement with a penalty on jumps that are
large for that movement, and the picks inside each run are averaged over a
small window.
"""

from __future__ import annotations

import numpy as np

from usdsprite.match.graph import SourceGraph
from usdsprite.match.stats import ADVANCE, classify_moves


def sequential_cost(graph: SourceGraph) -> np.ndarray:
    """``float64 (S,)``: D(s, nxt(s)), NaN where ``s`` ends a clip or is unusable."""
    n = graph.n_frames
    q = np.full(n, np.nan)
    step = (graph.nxt != np.arange(n)) & graph.valid
    idx = np.flatnonzero(step)
    if len(idx):
        left = graph.left[idx].astype(np.float64)
        right = graph.right[graph.nxt[idx]].astype(np.float64)
        q[idx] = np.maximum((left * right).sum(axis=1) + graph.constant, 0)
    return q


def movement_segments(graph: SourceGraph, settings) -> np.ndarray:
    """``int64 (M, 2)``: inclusive source index ranges of the movements, in order."""
    q = sequential_cost(graph)
    n = graph.n_frames
    min_len = max(1, settings.movement_min_length)
    segments = []
    s = 0
    while s < n:
        if not graph.valid[s]:
            s += 1
            continue
        e = s
        while e + 1 < n and graph.nxt[e] == e + 1:
            e += 1
        segments.extend(_split_piece(q, s, e, min_len))
        s = e + 1
    return np.array(segments, dtype=np.int64).reshape(-1, 2)


def _split_piece(q, a, b, min_len):
    """Split the contiguous piece a..b at local maxima of q, at least min_len apart."""
    if b - a + 1 < 2 * min_len:
        return [(a, b)]
    seg = q[a:b]  # q[s] is the cost of the move s -> s+1
    smooth = seg.copy()
    if len(seg) >= 3:
        smooth[1:-1] = (seg[:-2] + seg[1:-1] + seg[2:]) / 3
    inner = smooth[1:-1]
    peaks = np.flatnonzero((inner > smooth[:-2]) & (inner >= smooth[2:])) + 1
    peaks = peaks[np.lexsort((peaks, -smooth[peaks]))]  # highest first
    blocked = np.zeros(b - a + 2, dtype=bool)  # cut positions, relative to a
    blocked[:min_len] = True
    blocked[max(0, b + 2 - a - min_len):] = True
    cuts: list[int] = []
    for i in peaks:
        rel = i + 1  # a new movement starts after the costly move a + i -> a + i + 1
        if blocked[rel]:
            continue
        cuts.append(a + rel)
        blocked[max(0, rel - min_len + 1):rel + min_len] = True
    bounds = [a] + sorted(cuts) + [b + 1]
    return [(bounds[i], bounds[i + 1] - 1) for i in range(len(bounds) - 1)]


def segment_ids(segments: np.ndarray, n: int) -> np.ndarray:
    """``int64 (S,)``: movement id of every source frame, -1 outside any."""
    ids = np.full(n, -1, dtype=np.int64)
    for k, (a, b) in enumerate(segments):
        ids[a:b + 1] = k
    return ids


def runs_of(path: np.ndarray, ids: np.ndarray, min_run: int, advance_ok=None,
            max_skip: int = 0, fit=None) -> list[list[int]]:
    """Target runs ``[first, last, movement]`` that stay in one source movement.

    A run shorter than ``min_run`` that is entered and left by jumps (a brief visit
    to another movement) is merged into a neighbour: the one whose movement fits its
    target frames better when ``fit(first, last, movement)`` prices that (lower is better;
    a tie, or no ``fit``, goes to the longer neighbour). Merged into the run before it, a
    target's cut could only follow it late: a brief visit just after a target's cut (a
    detector's noisy first frame) belongs to the shot that follows. Runs reached by
    playing on are natural and stay.
    """
    m = np.asarray(ids)[np.asarray(path)]
    starts = np.flatnonzero(np.r_[True, m[1:] != m[:-1]]) if len(m) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:] - 1, len(m) - 1] if len(m) else starts
    runs = [[a, b, c] for a, b, c in zip(starts.tolist(), ends.tolist(), m[starts].tolist())]
    if advance_ok is None or min_run <= 1:
        return runs

    def played_on(t):  # path[t-1] -> path[t] is a hold or an advance
        k = int(path[t] - path[t - 1])
        return k == 0 or (1 <= k <= max_skip and bool(advance_ok[path[t], k - 1]))

    i = 0
    while i < len(runs) and len(runs) > 1:
        a, b, _ = runs[i]
        isolated = (a == 0 or not played_on(a)) and (b == len(path) - 1 or not played_on(b + 1))
        if b - a + 1 >= min_run or not isolated:
            i += 1
            continue
        neighbours = [r for r in (runs[i - 1] if i > 0 else None,
                                  runs[i + 1] if i + 1 < len(runs) else None) if r is not None]
        into = min(neighbours, key=lambda r: ((fit(a, b, r[2]) if fit else 0.0), -(r[1] - r[0])))
        into[0], into[1] = min(into[0], a), max(into[1], b)
        del runs[i]
        j = max(i - 1, 0)
        if j + 1 < len(runs) and runs[j][2] == runs[j + 1][2]:
            runs[j][1] = runs[j + 1][1]
            del runs[j + 1]
        i = max(i - 1, 0)
    return runs


def smoothed(path: np.ndarray, frames: np.ndarray, runs, window: int, max_skip: int,
             fixed: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Average the picks over ``window`` frames inside each run, between its jumps.

    A piece without jumps only holds and advances, so its average is again
    non-decreasing; pinned frames (``fixed``) keep their picks, and a piece
    whose average would need a jump or an unusable frame is left as it was.
    Every piece at once (``runs`` cover the target, as :func:`runs_of` gives them);
    :func:`smoothed_reference` is the same piece by piece.
    """
    path = np.asarray(path, dtype=np.int64)
    out = path.copy()
    n = len(path)
    if window <= 1 or n == 0:
        return out
    half = window // 2
    every = classify_moves(path, frames, max_skip)  # moves[i]: path[i] -> path[i + 1]
    starts = np.zeros(n, dtype=bool)
    starts[[a for a, _, _ in runs]] = True
    starts[0] = True
    starts[1:] |= every > ADVANCE
    piece = np.cumsum(starts) - 1
    first = np.flatnonzero(starts)
    length = np.diff(np.append(first, n))
    t = np.arange(n)
    pos = t - first[piece]
    reach = np.minimum(np.minimum(pos, length[piece] - 1 - pos), half)  # symmetric at the ends
    csum = np.concatenate([[0.0], np.cumsum(path.astype(np.float64))])  # exact: integer sums
    lo, hi = t - reach, t + reach + 1
    avg = np.rint((csum[hi] - csum[lo]) / (hi - lo)).astype(np.int64)
    step = int(path.max()) + 2  # each piece's running maximum alone: offset the pieces apart
    avg = np.maximum.accumulate(avg + piece * step) - piece * step
    avg = np.clip(avg, np.minimum.reduceat(path, first)[piece], np.maximum.reduceat(path, first)[piece])
    new = np.where(fixed, path, avg)
    jumps = (classify_moves(new, frames, max_skip) > ADVANCE) & (piece[1:] == piece[:-1])
    spoiled = (np.bincount(piece[~valid[new]], minlength=len(first)) > 0) | (
        np.bincount(piece[:-1][jumps], minlength=len(first)) > 0)
    keep = (length >= 3) & ~spoiled
    return np.where(keep[piece], new, path)


def smoothed_reference(path: np.ndarray, frames: np.ndarray, runs, window: int, max_skip: int,
                       fixed: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """:func:`smoothed` piece by piece (the definition; slow on long targets)."""
    out = path.copy()
    if window <= 1:
        return out
    half = window // 2
    every = classify_moves(path, frames, max_skip)  # moves[i]: path[i] -> path[i + 1]
    for a, b, _ in runs:
        jumps = np.flatnonzero(every[a:b] > ADVANCE)
        cuts = [a, *(a + jumps + 1).tolist(), b + 1]
        for p0, p1 in zip(cuts[:-1], cuts[1:]):
            piece = path[p0:p1].astype(np.float64)
            if len(piece) < 3:
                continue
            csum = np.concatenate([[0.0], np.cumsum(piece)])
            i = np.arange(len(piece))
            reach = np.minimum(np.minimum(i, len(piece) - 1 - i), half)  # symmetric at the ends
            lo, hi = i - reach, i + reach + 1
            avg = np.rint((csum[hi] - csum[lo]) / (hi - lo)).astype(np.int64)
            avg = np.clip(np.maximum.accumulate(avg), piece.min(), piece.max())
            new = np.where(fixed[p0:p1], path[p0:p1], avg).astype(np.int64)
            if valid[new].all() and not (classify_moves(new, frames, max_skip) > ADVANCE).any():
                out[p0:p1] = new
    return out
