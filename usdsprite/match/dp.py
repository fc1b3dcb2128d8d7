"""The dynamic program: the cheapest sequence of source frames for the whole target.

A Viterbi search over states ``(s, h)``: source frame ``s`` shown for the
``h``-th time in a row (``h = 0``: just arrived). With ``C[t, s]`` the pose cost,

    V[t, s, 0] = C[t, s] + min( min_k  Vmin[t-1, s-k] + skip(k),            advances
                                min_e  Vmin[t-1, src(e)] + cost(e),         graph jumps
                                min_{s' != s} Vmin[t-1, s'] + cut(t, s) )   cuts
    V[t, s, h] = C[t, s] + V[t-1, s, h-1] + F(h),  1 <= h <= max_freeze
    F(h) = hold_penalty + freeze_penalty * (h - 1)

where ``Vmin[t, s] = min_h V[t, s, h]``.

Graph jumps (:mod:`usdsprite.match.graph`) are the smooth transitions between
similar poses, priced by the pose distance between the landing frame and the
frame that would have followed. A *cut* may go from any frame to any other
and is priced by the distance between the pose on screen before it (which the
previous target frame describes) and the landing frame:
``cut(t, s) = jump_penalty + jump_distance_weight * C[t-1, s]``, plus
``stutter_penalty`` when it goes back by 1 to ``stutter_window`` frames (going back and
forth, a glitch the viewer sees: a detector's noisy frame made cuts back by one frame
cheaper than a hold). As the price depends on the departure only through that window,
the best departure is the best state ``b`` of the previous frame for every ``s`` but the
few (at most ``stutter_window + 1``) for which leaving ``b`` would be a stutter or a hold;
for those the departures near ``b`` are priced one by one beside the best state outside
``b``'s window, which each row finds from its chunks' lowest values. So cuts cost O(S)
per target frame and the search stays exact: every path of the model is considered. In
the refinement pass a jump or cut that stays inside one movement costs
``large_jump_penalty * |landing - nxt(departure)| / length`` more.

:func:`reference_path` is the same recurrence written plainly, and
:func:`path_cost` prices any path, for tests against brute force.

Memory: half a byte of backpointer per (target frame, source frame) when the moves and
repeats fit in 16 codes (the defaults: 3 advances and the cut, 3 repeat counts), else one
byte; the values are kept for one target frame at a time. On virtual machines (farm nodes)
fresh memory costs more to fault in than the search costs to run: the 216,000 x 9,000 match
spent 15 s of system time on 2 GB of byte codes, 7 s on the 1 GB of half bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from usdsprite.core import tables
from usdsprite.errors import MatchError
from usdsprite.match.graph import CUT_CODE, SourceGraph
from usdsprite.match.settings import MatchSettings

INF = np.inf


F32_INF = np.float32(np.inf)
CHUNK = 2048  # states per chunk of a row: each pass over a chunk stays in the core's cache


# The row kernel is made of small passes, each over zero-based slices of a few arrays: in
# that form LLVM vectorises them (a loop indexing ``a[s - k]`` carries numba's negative-index
# check, and a loop over a dozen arrays exceeds LLVM's alias checks; both stay scalar). Each
# pass that keeps the better of two values writes it to another buffer than the one it read
# (the buffers alternate), every value loaded before the choice: an update in place
# (``x[i] = v if v < x[i] else x[i]``) becomes a masked store, or stays scalar, and masked
# stores are microcoded on AMD's cores (twice as slow a state there).
_KERNEL = dict(cache=True, fastmath={"nsz", "contract"}, error_model="numpy")


@njit(**_KERNEL)
def _pass_cut(arrive, move, cp, cut_penalty, cut_weight, code):
    for i in range(len(arrive)):
        arrive[i] = cut_penalty + cut_weight * cp[i]
        move[i] = code


@njit(**_KERNEL)
def _pass_advance(arrive, move, arrive_out, move_out, vo, ho, run, pen, base, km1):
    """Advances by k (``km1`` = k - 1) at price ``pen``, from ``arrive``/``move`` into
    ``arrive_out``/``move_out``: ``vo``/``ho`` are the previous row shifted by k; ``run``
    says how many frames before each state are consecutive (an advance must not cross a
    clip's start)."""
    for i in range(len(arrive)):
        v = (vo[i] - base) + pen
        a, m, h = arrive[i], move[i], ho[i] + km1
        take = (v < a) & (run[i] > km1)
        arrive_out[i] = v if take else a
        move_out[i] = h if take else m


@njit(**_KERNEL)
def _pass_arrive(V0, vn, hn, arrive, cr):
    for i in range(len(V0)):
        v = arrive[i] + cr[i]
        V0[i] = v
        vn[i] = v
        hn[i] = 0


@njit(**_KERNEL)
def _pass_hold(Vh, vn, hn, vn_out, hn_out, Vprev, cr, base, f, h32):
    """The h-th repeat (``h32`` = hmul * h): into ``Vh``, and the better of it and the best
    so far (``vn``/``hn``) into ``vn_out``/``hn_out``."""
    for i in range(len(Vh)):
        v = (Vprev[i] - base) + f + cr[i]
        Vh[i] = v
        o, p = vn[i], hn[i]
        take = v < o
        vn_out[i] = v if take else o
        hn_out[i] = h32 if take else p


@njit(**_KERNEL)
def _lowest(x, k0, k1):
    """The lowest value of ``x`` outside the indices ``k0..k1`` (none when ``k1 < k0``;
    eight running minima, which LLVM packs into one vector register)."""
    n = len(x)
    n8 = n - n % 8
    m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = F32_INF
    for i in range(0, n8, 8):
        v0, v1, v2, v3 = x[i], x[i + 1], x[i + 2], x[i + 3]
        v4, v5, v6, v7 = x[i + 4], x[i + 5], x[i + 6], x[i + 7]
        m0 = v0 if v0 < m0 else m0
        m1 = v1 if v1 < m1 else m1
        m2 = v2 if v2 < m2 else m2
        m3 = v3 if v3 < m3 else m3
        m4 = v4 if v4 < m4 else m4
        m5 = v5 if v5 < m5 else m5
        m6 = v6 if v6 < m6 else m6
        m7 = v7 if v7 < m7 else m7
    m = min(min(min(m0, m1), min(m2, m3)), min(min(m4, m5), min(m6, m7)))
    for i in range(n8, n):
        m = min(m, x[i])
    k0, k1 = max(k0, 0), min(k1, n - 1)
    if k0 <= k1:
        w = F32_INF
        for i in range(k0, k1 + 1):
            w = min(w, x[i])
        if w == m:  # the lowest may be in k0..k1: look again without them
            m = F32_INF
            for i in range(k0):
                m = min(m, x[i])
            for i in range(k1 + 1, n):
                m = min(m, x[i])
    return m


@njit(cache=True)
def _cap(x, cap, slope, out):
    """:func:`capped` of one chunk of a cost row into ``out`` (no fast-math: the same float32
    operations as numpy's, so the same bits)."""
    for i in range(len(x)):
        v = x[i]
        low = min(v, cap)
        out[i] = low + slope * (v - low)


@njit(cache=True)
def _find(v, c0, c1, value, k0, k1):
    """The first index in c0..c1-1 outside k0..k1 where ``v`` equals a finite ``value``."""
    if not value < F32_INF:
        return -1
    for s in range(c0, c1):
        if v[s] == value and (s < k0 or s > k1):
            return s
    return -1


@njit(cache=True)
def _edge(a, span, chunks, ch):
    """First state of chunk ``ch`` of a row's ``span`` states from ``a`` (an even offset from
    ``a``, so that two states sharing a byte of packed codes are in one chunk)."""
    return a + (span if ch >= chunks else (ch * span // chunks) & ~1)


@njit(**_KERNEL)
def _store(move, out, packed):
    """A chunk's codes (one byte a state) into the backpointer table: as they are, or two a
    byte (each code < 16 then)."""
    if not packed:
        for i in range(len(move)):
            out[i] = move[i]
        return
    n = len(move)
    for i in range(n // 2):
        out[i] = move[2 * i] | (move[2 * i + 1] << np.uint8(4))
    if n % 2:
        out[n // 2] = move[n - 1]


@njit(cache=True)
def _departures(vn, a, span, chunks, low, w_start, w_end, best2):
    """Into ``best2``: the state ``b`` of the lowest value of ``vn[a:a + span]`` (the first,
    on a tie) and the lowest state outside ``b``'s window ``w_start[b]..w_end[b]`` (``b``
    itself at least), given each chunk's lowest value in ``low``: the chunks the window
    touches searched again without it, the others by their lowest (-1: none finite)."""
    k1 = 0
    for ch in range(1, chunks):
        if low[ch] < low[k1]:
            k1 = ch
    s1 = _find(vn, _edge(a, span, chunks, k1), _edge(a, span, chunks, k1 + 1), low[k1], 0, -1)
    w0, w1 = (w_start[s1], w_end[s1]) if s1 >= 0 else (0, -1)
    k2, v2 = -1, F32_INF
    for ch in range(chunks):
        c0, c1 = _edge(a, span, chunks, ch), _edge(a, span, chunks, ch + 1)
        v = low[ch] if c1 <= w0 or c0 > w1 else _lowest(vn[c0:c1], w0 - c0, w1 - c0)
        if v < v2:
            k2, v2 = ch, v
    best2[0] = s1
    best2[1] = -1 if k2 < 0 else _find(vn, _edge(a, span, chunks, k2),
                                       _edge(a, span, chunks, k2 + 1), v2, w0, w1)


@njit(cache=True)
def _row(c0, c1, cr, cp, vo, ho, base, b1, c, stutter, w_start, w_end, cdep, cut_penalty,
         cut_weight, adv_pen, run, in_ptr, in_src, in_cost, seg_id, seg_len, large_jump, nxt,
         Vo, Vn, vn, hn, vt, ht, freeze_cost, arrive2, move2, plain, hmul, cut_code, cap, slope,
         capped, here, before):
    """States c0..c1-1 of a row: arrivals at h = 0 (a cut, the advances, then the graph's
    jumps, compared in that order, strictly, so ties keep the earlier move), then the holds.
    A cut leaves ``b1``, the row before's best state, except into the states of ``b1``'s
    window that it would reach by a hold or a stutter: each of those takes the cheapest of
    ``c`` (the best state outside the window) and the window's own states (a stutter's with
    ``stutter`` added), its departure kept in ``cdep`` (indexed from ``w_start[b1]``).
    The best arrival and its move are built in ``arrive2`` / ``move2``, the k-th advance
    reading buffer ``(k - 1) % 2`` and writing the other: the codes end in ``move2[K % 2]``
    for K advances. The holds alternate between ``vn``/``hn`` and ``vt``/``ht`` so that the
    last writes ``vn``/``hn``. With a ``cap`` over 0 the row's costs and the row before's are
    read capped (:func:`capped`): the row's made here into ``capped[here]`` while the chunk is
    in the cache, the row before's taken from ``capped[before]`` (made into ``capped[2]``
    first when ``before`` is 2: that row did not cover this one's states)."""
    if cap > 0:
        _cap(cr[c0:c1], cap, slope, capped[here, c0:c1])
        if before == 2:
            _cap(cp[c0:c1], cap, slope, capped[2, c0:c1])
        cr, cp = capped[here], capped[before]
    n_h = Vn.shape[0]
    n_adv = adv_pen.shape[0]
    arrive, move = arrive2[0], move2[0]
    h1 = ho[b1] if b1 >= 0 else np.uint8(0)
    # a cut's code keeps the h of the state it leaves, as an advance's does
    _pass_cut(arrive[c0:c1], move[c0:c1], cp[c0:c1], cut_penalty, cut_weight, cut_code + h1)
    w0, w1 = (w_start[b1], w_end[b1]) if b1 >= 0 else (0, -1)
    for s in range(max(c0, w0), min(c1, b1 + 1)):  # from b1 a hold or a stutter
        best, dep = (vo[c], c) if c >= 0 else (F32_INF, -1)
        for q in range(w0, w1 + 1):
            if q == s:
                continue
            v = vo[q] + stutter if s < q <= w_end[s] else vo[q]
            if v < best:
                best, dep = v, q
        cdep[s - w0] = dep
        arrive[s] = (((best - base) + cut_penalty) + cut_weight * cp[s]) if dep >= 0 else F32_INF
        move[s] = cut_code + (ho[dep] if dep >= 0 else np.uint8(0))
    if large_jump > 0:
        for s in range(c0, c1):
            sp = cdep[s - w0] if w0 <= s <= b1 else b1
            if sp >= 0 and seg_id[sp] == seg_id[s] and seg_id[s] >= 0:
                arrive[s] += large_jump * abs(s - nxt[sp]) / seg_len[s]
    for k in range(1, n_adv + 1):
        src, dst = (k - 1) % 2, k % 2
        a = min(max(c0, k), c1)
        for s in range(c0, a):  # no frame k before: nothing to advance from
            arrive2[dst, s] = arrive2[src, s]
            move2[dst, s] = move2[src, s]
        if a < c1:
            _pass_advance(arrive2[src, a:c1], move2[src, a:c1], arrive2[dst, a:c1],
                          move2[dst, a:c1], vo[a - k:c1 - k], ho[a - k:c1 - k], run[a:c1],
                          adv_pen[k - 1], base, np.uint8(k - 1))
    arrive, move = arrive2[n_adv % 2], move2[n_adv % 2]
    if not plain:
        for s in range(c0, c1):
            e0 = in_ptr[s]
            for e in range(e0, in_ptr[s + 1]):
                sp = in_src[e]
                v = (vo[sp] - base) + in_cost[e]
                if large_jump > 0 and seg_id[sp] == seg_id[s] and seg_id[s] >= 0:
                    v += large_jump * abs(s - nxt[sp]) / seg_len[s]
                if v < arrive[s]:
                    arrive[s] = v
                    move[s] = np.uint8(ho[sp] + n_adv + e - e0)
    # hold h reads the buffer hold h - 1 wrote: the arrivals go where the last hold lands
    # after n_h - 1 alternations
    first = (n_h - 1) % 2 == 0
    _pass_arrive(Vn[0, c0:c1], (vn if first else vt)[c0:c1], (hn if first else ht)[c0:c1],
                 arrive[c0:c1], cr[c0:c1])
    for h in range(1, n_h):
        into = (n_h - 1 - h) % 2 == 0  # this hold writes vn / hn
        rv, rh = (vt, ht) if into else (vn, hn)
        wv, wh = (vn, hn) if into else (vt, ht)
        _pass_hold(Vn[h, c0:c1], rv[c0:c1], rh[c0:c1], wv[c0:c1], wh[c0:c1],
                   Vo[h - 1, c0:c1], cr[c0:c1], base, freeze_cost[h], np.uint8(hmul * h))


@njit(parallel=True, cache=True)
def _dp_rows(costs, prev_row, t0, lo, hi, offsets, adv_pen, run, in_ptr, in_src, in_cost,
             freeze_cost, cut_penalty, cut_weight, seg_id, seg_len, large_jump, nxt,
             V, vmin, hmin, best2, par, codes, arrive2, move2, vt, ht, packed, hmul,
             cut_code, cut_src, cut_dep, stutter, w_start, w_end, shift, n_chunks, chunk, cap,
             slope, capped):
    """Rows t0 .. t0 + len(costs) - 1. ``V[par]`` holds row t0 - 1; returns the new parity.

    Values are float32 and kept small: each row is stored minus the best value of the
    row before (``shift[t]`` records it; the true value is the running sum). ``best2``
    holds the best state of the row before and the best outside its stutter window (the
    departures of cuts, see :func:`_row`): ``cut_src[t]`` keeps the first, ``cut_dep[t]``
    the departures chosen in the window.
    Backpointer codes are ``hmul * h' + move`` (the cut: ``move = cut_code``), and the ``h``
    of each state is kept pre-multiplied by ``hmul`` in ``hmin``; each chunk stores its codes
    in the table (two a byte when ``packed``, see :func:`_store`). Each buffer of ``V`` /
    ``vmin`` is +inf outside the range of the row last written into it, so only the states
    lo[t]..hi[t] of each row are visited. A row is split in chunks of about ``chunk`` states
    for the threads (one chunk when the row is short, where starting threads would cost more
    than the row); each reports its lowest value, and the row's departures are then looked
    up in at most three chunks.
    """
    n_h = V.shape[1]
    plain = large_jump == 0 and in_ptr[len(in_ptr) - 1] == 0
    low = np.empty(n_chunks, dtype=np.float32)
    codes_row = move2[adv_pen.shape[0] % 2]  # where the row kernel leaves the codes
    for r in range(costs.shape[0]):
        t = t0 + r
        old, new = par, 1 - par
        vo, ho = vmin[old], hmin[old]
        Vo, Vn, vn, hn = V[old], V[new], vmin[new], hmin[new]
        b1, c = best2[0], best2[1]
        cut_src[t] = b1
        cdep = cut_dep[t]
        base = vo[b1] if b1 >= 0 else np.float32(0.0)
        cut = cut_penalty if b1 >= 0 else F32_INF  # no finite state to cut from
        shift[t] = base
        # buffer `new` last held row t - 2: clear what that row had outside row t's range
        if t >= 2 and (lo[t - 2] < lo[t] or hi[t - 2] > hi[t]):
            for s in range(lo[t - 2], hi[t - 2] + 1):
                if s < lo[t] or s > hi[t]:
                    vn[s] = F32_INF
                    for h in range(n_h):
                        Vn[h, s] = F32_INF
        a, b = lo[t], hi[t]
        span = b - a + 1
        chunks = min(n_chunks, span // chunk) if span >= 2 * chunk else 1
        cr = costs[r]
        cp = prev_row if r == 0 else costs[r - 1]
        # capped costs: row t's go to buffer t % 2; the row before's are there already when
        # the kernel made them (row 0 is set by the caller) over at least this row's states
        here = t % 2
        before = (t - 1) % 2 if t >= 2 and lo[t - 1] <= lo[t] and hi[t] <= hi[t - 1] else 2
        if chunks == 1:
            _row(a, b + 1, cr, cp, vo, ho, base, b1, c, stutter, w_start, w_end, cdep, cut,
                 cut_weight, adv_pen, run, in_ptr, in_src, in_cost, seg_id, seg_len, large_jump,
                 nxt, Vo, Vn, vn, hn, vt, ht, freeze_cost, arrive2, move2, plain, hmul, cut_code,
                 cap, slope, capped, here, before)
            _store(codes_row[a:b + 1], codes[offsets[t]:offsets[t + 1]], packed)
            low[0] = _lowest(vn[a:b + 1], 0, -1)
        else:
            for ch in prange(chunks):
                c0, c1 = _edge(a, span, chunks, ch), _edge(a, span, chunks, ch + 1)
                _row(c0, c1, cr, cp, vo, ho, base, b1, c, stutter, w_start, w_end, cdep, cut,
                     cut_weight, adv_pen, run, in_ptr, in_src, in_cost, seg_id, seg_len,
                     large_jump, nxt, Vo, Vn, vn, hn, vt, ht, freeze_cost, arrive2, move2, plain,
                     hmul, cut_code, cap, slope, capped, here, before)
                o = offsets[t] + ((c0 - a) // 2 if packed else c0 - a)
                _store(codes_row[c0:c1], codes[o:offsets[t + 1]], packed)
                low[ch] = _lowest(vn[c0:c1], 0, -1)
        _departures(vn, a, span, chunks, low, w_start, w_end, best2)
        par = new
    return par


@njit(cache=True)
def _backtrack(codes, offsets, lo, hi, V_last, in_ptr, in_src, n_adv, cut_src, cut_dep,
               w_start, packed, hmul, cut_code):
    n_t = len(lo)
    n_h = V_last.shape[0]
    best = np.inf
    s, h = -1, 0
    for i in range(lo[n_t - 1], hi[n_t - 1] + 1):
        for j in range(n_h):
            if V_last[j, i] < best:
                best = V_last[j, i]
                s, h = i, j
    path = np.empty(n_t, dtype=np.int64)
    if s < 0:
        return path, best
    for t in range(n_t - 1, -1, -1):
        path[t] = s
        if t == 0:
            break
        if h > 0:
            h -= 1
            continue
        i = s - lo[t]
        if packed:
            byte = np.int64(codes[offsets[t] + i // 2])
            code = (byte >> 4) if i & 1 else (byte & 15)
        else:
            code = np.int64(codes[offsets[t] + i])
        trans, hp = code % hmul, code // hmul
        if trans < n_adv:
            s = s - (trans + 1)
        elif trans == cut_code:
            b1 = cut_src[t]
            s = cut_dep[t, s - w_start[b1]] if w_start[b1] <= s <= b1 else b1
        else:
            s = in_src[in_ptr[s] + trans - n_adv]
        h = hp
    return path, best


def freeze_costs(settings: MatchSettings) -> np.ndarray:
    """``F(h)`` for h = 0..max_freeze: the cost of the h-th repeat in a row (F(0) unused)."""
    h = np.arange(settings.max_freeze + 1, dtype=np.float64)
    out = settings.hold_penalty + settings.freeze_penalty * np.maximum(h - 1, 0)
    out[0] = 0.0
    return out


def pin_bounds(settings: MatchSettings, target_frames, source_frames, valid, lo, hi) -> np.ndarray:
    """Hold each pinned target frame to its source frame (``lo = hi = pin``); return the pinned rows."""
    pinned = np.zeros(len(target_frames), dtype=bool)
    if not settings.pins:
        return pinned
    t_index = {int(f): i for i, f in enumerate(target_frames)}
    s_index = {int(f): i for i, f in enumerate(source_frames)}
    for t, s in settings.pins:
        if t not in t_index:
            raise MatchError(f"pin {t}={s}: target frame {t} is not in the target "
                             f"({int(target_frames[0])}-{int(target_frames[-1])})")
        if s not in s_index:
            raise MatchError(f"pin {t}={s}: source frame {s} is not in the source "
                             f"({int(source_frames[0])}-{int(source_frames[-1])})")
        if not valid[s_index[s]]:
            raise MatchError(f"pin {t}={s}: source frame {s} is excluded or has too few "
                             "usable joints")
        i = t_index[t]
        lo[i] = hi[i] = s_index[s]
        pinned[i] = True
    return pinned


@dataclass(frozen=True)
class Movements:
    """What the refinement pass needs: movement id and length per source frame."""

    seg_id: np.ndarray
    seg_len: np.ndarray
    large_jump: float


def capped(costs: np.ndarray, settings: MatchSettings) -> np.ndarray:
    """The pose costs as the search prices them: with ``cost_cap`` set, what exceeds the cap
    counts ``cost_cap_slope`` of itself (+inf stays +inf); unchanged without. (The search
    does it a chunk of a row at a time, with :func:`_cap`.)"""
    cap = settings.cost_cap
    if cap <= 0:
        return costs
    with np.errstate(invalid="ignore"):  # a bounded pass's rows hold garbage outside its ranges
        low = np.minimum(costs, np.float32(cap))
        return low + np.float32(settings.cost_cap_slope) * (costs - low)


def viterbi(cost_rows, n_target: int, graph: SourceGraph, settings: MatchSettings,
            lo: np.ndarray | None = None, hi: np.ndarray | None = None,
            moves: Movements | None = None) -> tuple[np.ndarray, float]:
    """The optimal path (source index per target frame) and its cost.

    Parameters
    ----------
    cost_rows : iterable of (t0, float32 (B, S))
        Pose costs, blocks of target frames in order, +inf at source frames not to use.
    lo, hi : int64 (T,), optional
        Target frame t may show only source frames lo[t]..hi[t] (a pin: lo = hi); only
        those states are visited, so a pass restricted to movements costs little.
    moves : Movements, optional
        Prices jumps inside one movement (the refinement pass).
    """
    n_src = graph.n_frames
    lo = np.zeros(n_target, np.int64) if lo is None else np.asarray(lo, np.int64)
    hi = np.full(n_target, n_src - 1, np.int64) if hi is None else np.asarray(hi, np.int64)
    if moves is None:
        moves = Movements(np.full(n_src, -1, np.int64), np.ones(n_src), 0.0)
    n_h = settings.max_freeze + 1
    V = np.full((2, n_h, n_src), np.inf, dtype=np.float32)
    vmin = np.full((2, n_src), np.inf, dtype=np.float32)
    # the codes: hmul * h' (the repeat count of the state left) + the move: the advances,
    # then the graph's jumps into a state, then the cut; two a byte when they fit in 16
    adv_pen = graph.skip_costs(settings).astype(np.float32)
    n_moves = len(adv_pen) + int(np.diff(graph.in_ptr).max(initial=0)) + 1
    packed = n_h * n_moves <= 16
    hmul = np.uint8(n_moves if packed else 32)
    cut_code = np.uint8(n_moves - 1 if packed else CUT_CODE)
    hmin = np.zeros((2, n_src), dtype=np.uint8)  # hmul * h, as in the codes
    span = hi - lo + 1
    offsets = np.concatenate([[0], np.cumsum((span + 1) // 2 if packed else span)]).astype(np.int64)
    codes = tables.table(int(offsets[-1]), np.uint8)  # every visited state writes its code
    arrive2 = np.empty((2, n_src), dtype=np.float32)  # the row kernel's own buffers
    move2 = np.empty((2, n_src), dtype=np.uint8)
    vt = np.empty(n_src, dtype=np.float32)
    ht = np.empty(n_src, dtype=np.uint8)
    cut_src = np.full(n_target, -1, dtype=np.int64)
    w_start, w_end = graph.stutter_start, graph.stutter_end
    cut_dep = np.full((n_target, int((np.arange(n_src) - w_start).max(initial=0)) + 1), -1,
                      dtype=np.int32)
    shift = np.zeros(n_target, dtype=np.float64)
    freeze = freeze_costs(settings).astype(np.float32)
    # one price per k (adv_pen), and where an advance is open as one byte a state (graph.run):
    # the search is bound by memory traffic, and this reads a byte a state, not a float per k
    chunks = max(2 * numba.get_num_threads(), min(64, n_src // CHUNK))
    best2 = np.full(2, -1, dtype=np.int64)
    stutter = np.float32(settings.stutter_penalty)
    par = 0
    prev_row = None
    masked = not graph.valid.all()
    cap, slope = np.float32(max(settings.cost_cap, 0.0)), np.float32(settings.cost_cap_slope)
    capped_rows = np.empty((3, n_src) if cap > 0 else (3, 0), dtype=np.float32)
    for t0, block in cost_rows:
        if masked:  # frames not to use cost +inf
            block = np.where(graph.valid[None, :], block, np.float32(np.inf))
        r = 0
        if t0 == 0:
            first = capped(block[0, lo[0]:hi[0] + 1], settings)
            V[0, 0, lo[0]:hi[0] + 1] = vmin[0, lo[0]:hi[0] + 1] = first
            low = np.array([_lowest(first, 0, -1)], dtype=np.float32)
            _departures(vmin[0], lo[0], hi[0] - lo[0] + 1, 1, low, w_start, w_end, best2)
            r = 1
        if r < len(block):
            par = _dp_rows(block[r:], block[r - 1] if r else prev_row, t0 + r, lo, hi, offsets,
                           adv_pen, graph.run, graph.in_ptr, graph.in_src,
                           graph.in_cost, freeze, np.float32(settings.jump_penalty),
                           np.float32(settings.jump_distance_weight), moves.seg_id,
                           moves.seg_len.astype(np.float32), np.float32(moves.large_jump),
                           graph.nxt, V, vmin, hmin, best2, par, codes, arrive2, move2,
                           vt, ht, packed, hmul, cut_code, cut_src, cut_dep, stutter, w_start,
                           w_end, shift, chunks, CHUNK, cap, slope, capped_rows)
        prev_row = block[-1].copy()  # not a view: the block's memory can go
    path, last = _backtrack(codes, offsets, lo, hi, V[par], graph.in_ptr, graph.in_src,
                            len(adv_pen), cut_src, cut_dep, w_start, packed, hmul, cut_code)
    total = float(last) + float(shift.sum())
    if not np.isfinite(total):
        raise MatchError("no path through the source satisfies the constraints (pins or "
                         "exclusions leave no way to play, or max_freeze is too small)")
    return path, float(total)


# --- the plain definitions, for tests ------------------------------------------------------

def transition_cost(prev: int, cur: int, run: int, prev_costs: np.ndarray, graph: SourceGraph,
                    settings: MatchSettings) -> float:
    """Cost of moving from ``prev`` to ``cur``, ``prev`` having been repeated ``run`` times;
    ``prev_costs`` is the pose-cost row of the previous target frame (for cuts)."""
    if cur == prev:
        h = run + 1
        return settings.hold_penalty + settings.freeze_penalty * (h - 1) if h <= settings.max_freeze else INF
    best = settings.jump_penalty + settings.jump_distance_weight * float(prev_costs[cur])  # a cut
    if cur < prev <= graph.stutter_end[cur]:
        best += settings.stutter_penalty  # back by 1..stutter_window frames
    k = cur - prev
    if 1 <= k <= settings.max_skip and graph.advance_ok[cur, k - 1]:
        best = min(best, settings.skip_penalty * (k - 1))
    for e in range(graph.in_ptr[cur], graph.in_ptr[cur + 1]):
        if graph.in_src[e] == prev:
            best = min(best, float(graph.in_cost[e]))
    return best


def path_cost(path, costs: np.ndarray, graph: SourceGraph, settings: MatchSettings) -> float:
    """Total cost of any path under the model (inf when a move is not allowed)."""
    costs = capped(costs, settings)
    total = 0.0
    run = 0
    for t, s in enumerate(path):
        if not graph.valid[s]:
            return INF
        if t > 0:
            step = transition_cost(int(path[t - 1]), int(s), run, costs[t - 1], graph, settings)
            if not np.isfinite(step):
                return INF
            total += step
            run = run + 1 if s == path[t - 1] else 0
        total += float(costs[t, s])
    return total


def reference_path(costs: np.ndarray, graph: SourceGraph, settings: MatchSettings) -> tuple[list[int], float]:
    """The same optimum as :func:`viterbi`, written plainly over a full cost matrix (small inputs)."""
    costs = capped(costs, settings)
    n_t, n_s = costs.shape
    n_h = settings.max_freeze + 1
    V = [[INF] * n_h for _ in range(n_s)]
    back = []
    for s in range(n_s):
        if graph.valid[s]:
            V[s][0] = float(costs[0, s])
    for t in range(1, n_t):
        new = [[INF] * n_h for _ in range(n_s)]
        ptr = [[None] * n_h for _ in range(n_s)]
        for s in range(n_s):
            if not graph.valid[s]:
                continue
            for h in range(1, n_h):
                v = V[s][h - 1] + settings.hold_penalty + settings.freeze_penalty * (h - 1)
                new[s][h], ptr[s][h] = v + float(costs[t, s]), (s, h - 1)
            for sp in range(n_s):
                hp = min(range(n_h), key=lambda j: V[sp][j])
                if sp == s or not np.isfinite(V[sp][hp]):
                    continue
                v = V[sp][hp] + transition_cost(sp, s, -1, costs[t - 1], graph, settings)
                if v + float(costs[t, s]) < new[s][0]:
                    new[s][0], ptr[s][0] = v + float(costs[t, s]), (sp, hp)
        V = new
        back.append(ptr)
    s, h = min(((s, h) for s in range(n_s) for h in range(n_h)), key=lambda x: V[x[0]][x[1]])
    total = V[s][h]
    path = [s]
    for ptr in reversed(back):
        s, h = ptr[s][h]
        path.append(s)
    return path[::-1], total
