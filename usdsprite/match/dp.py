"""The dynamic program: the cheapest sequence of source frames for the whole target.

A Viterbi search over states ``(s, h)``: source frame ``s`` shown for the
``h``-th time in a row (``h = 0``: just arrived). With ``C[t, s]`` the pose cost,

    V[t, s, 0] = C[t, s] + min( min_k  Vmin[t-1, s-k] + skip(k),        advances
                                min_e  Vmin[t-1, src(e)] + cost(e) )    jumps into s
    V[t, s, h] = C[t, s] + V[t-1, s, h-1] + F(h),  1 <= h <= max_freeze
    F(h) = hold_penalty + freeze_penalty * (h - 1)

where ``Vmin[t, s] = min_h V[t, s, h]``. The search is exhaustive over the
transition graph (:mod:`usdsprite.match.graph`), so the path is optimal for
the cost model; :func:`reference_path` is the same recurrence written plainly,
and :func:`path_cost` prices any path, for tests against brute force.

Pins force the state at a target frame; if no move of the graph reaches the
pinned frame, a jump from the best state of the previous frame is offered
(the pin's forced jump, priced like any jump).

Memory: one byte of backpointer per (target frame, source frame); the
values are kept for one target frame at a time.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from usdsprite.errors import MatchError
from usdsprite.match.graph import PIN_CODE, SourceGraph
from usdsprite.match.settings import MatchSettings

INF = np.inf


@njit(parallel=True, cache=True)
def _dp_rows(costs, t0, pins, valid, adv_ok, skip_cost, in_ptr, in_src, in_cost, freeze_cost,
             V, Vn, vmin, hmin, codes, pin_extra_cost, pin_extra_src):
    n_src, n_h = V.shape
    n_adv = adv_ok.shape[1]
    for r in range(costs.shape[0]):
        t = t0 + r
        for s in prange(n_src):
            best = V[s, 0]
            bh = 0
            for h in range(1, n_h):
                if V[s, h] < best:
                    best = V[s, h]
                    bh = h
            vmin[s] = best
            hmin[s] = bh
        pin = pins[t]
        for s in prange(n_src):
            if not valid[s] or (pin >= 0 and s != pin):
                for h in range(n_h):
                    Vn[s, h] = INF
                codes[t, s] = 255
                continue
            c = costs[r, s]
            best = INF
            code = 255
            for k in range(1, n_adv + 1):
                if adv_ok[s, k - 1]:
                    v = vmin[s - k] + skip_cost[k - 1]
                    if v < best:
                        best = v
                        code = (hmin[s - k] << 5) | (k - 1)
            base = in_ptr[s]
            for e in range(base, in_ptr[s + 1]):
                sp = in_src[e]
                v = vmin[sp] + in_cost[e]
                if v < best:
                    best = v
                    code = (hmin[sp] << 5) | (n_adv + e - base)
            if pin >= 0 and pin_extra_src[t] >= 0:
                sp = pin_extra_src[t]
                v = vmin[sp] + pin_extra_cost[t]
                if v < best:
                    best = v
                    code = (hmin[sp] << 5) | 31
            Vn[s, 0] = best + c
            codes[t, s] = code
            for h in range(1, n_h):
                Vn[s, h] = V[s, h - 1] + freeze_cost[h] + c
        for s in prange(n_src):
            for h in range(n_h):
                V[s, h] = Vn[s, h]


@njit(cache=True)
def _backtrack(codes, V_last, in_ptr, in_src, n_adv, pin_extra_src):
    n_t = codes.shape[0]
    n_src, n_h = V_last.shape
    best = np.inf
    s, h = -1, 0
    for i in range(n_src):
        for j in range(n_h):
            if V_last[i, j] < best:
                best = V_last[i, j]
                s, h = i, j
    path = np.empty(n_t, dtype=np.int64)
    for t in range(n_t - 1, -1, -1):
        path[t] = s
        if t == 0:
            break
        if h > 0:
            h -= 1
            continue
        code = codes[t, s]
        trans = code & 31
        hp = code >> 5
        if trans < n_adv:
            s = s - (trans + 1)
        elif trans == 31:
            s = pin_extra_src[t]
        else:
            s = in_src[in_ptr[s] + trans - n_adv]
        h = hp
    return path, best


def _pin_states(settings: MatchSettings, target_frames, source_frames, valid) -> np.ndarray:
    pins = np.full(len(target_frames), -1, dtype=np.int64)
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
        pins[t_index[t]] = s_index[s]
    return pins


def viterbi(cost_rows, n_target: int, graph: SourceGraph, settings: MatchSettings,
            pins: np.ndarray, pin_jump) -> tuple[np.ndarray, float]:
    """Optimal path. ``cost_rows`` yields ``(t0, float32 block)`` in order; ``pin_jump(t, vmin)``
    returns the forced jump (departure, cost) into the pin at ``t``."""
    n_src = graph.n_frames
    n_h = settings.max_freeze + 1
    V = np.full((n_src, n_h), INF)
    Vn = np.empty_like(V)
    vmin = np.empty(n_src)
    hmin = np.empty(n_src, dtype=np.int64)
    codes = np.full((n_target, n_src), 255, dtype=np.uint8)
    freeze = freeze_costs(settings)
    skip = graph.skip_costs(settings)
    extra_src = np.full(n_target, -1, dtype=np.int64)
    extra_cost = np.full(n_target, INF)
    for t0, block in cost_rows:
        r = 0
        while r < len(block):
            t = t0 + r
            if t == 0:
                row = block[0].astype(np.float64)
                allowed = graph.valid & ((pins[0] < 0) | (np.arange(n_src) == pins[0]))
                V[:] = INF
                V[allowed, 0] = row[allowed]
                r += 1
                continue
            # rows up to the next pin go in one call; a pinned row gets its forced jump first
            end = r + 1
            if pins[t] < 0:
                while end < len(block) and pins[t0 + end] < 0:
                    end += 1
            else:
                vm = V.min(axis=1)
                extra_src[t], extra_cost[t] = pin_jump(t, vm)
            _dp_rows(block[r:end], t, pins, graph.valid, graph.advance_ok, skip, graph.in_ptr,
                     graph.in_src, graph.in_cost, freeze, V, Vn, vmin, hmin, codes,
                     extra_cost, extra_src)
            if pins[t] >= 0 and not np.isfinite(V[pins[t]]).any():
                raise MatchError(f"the pin at target index {t} cannot be reached")
            r = end
    path, total = _backtrack(codes, V, graph.in_ptr, graph.in_src, graph.advance_ok.shape[1],
                             extra_src)
    if not np.isfinite(total):
        raise MatchError("no path through the source satisfies the constraints")
    return path, float(total)


def freeze_costs(settings: MatchSettings) -> np.ndarray:
    """``F(h)`` for h = 0..max_freeze: the cost of the h-th repeat in a row (F(0) unused)."""
    h = np.arange(settings.max_freeze + 1, dtype=np.float64)
    out = settings.hold_penalty + settings.freeze_penalty * np.maximum(h - 1, 0)
    out[0] = 0.0
    return out


# --- the plain definitions, for tests ------------------------------------------------------

def transition_cost(prev: int, cur: int, run: int, graph: SourceGraph, settings: MatchSettings,
                    pin_jump: tuple[int, float] | None = None) -> float:
    """Cost of moving from ``prev`` to ``cur`` when ``prev`` had been shown ``run`` extra times."""
    if cur == prev:
        h = run + 1
        return settings.hold_penalty + settings.freeze_penalty * (h - 1) if h <= settings.max_freeze else INF
    best = INF
    k = cur - prev
    if 1 <= k <= settings.max_skip and graph.advance_ok[cur, k - 1]:
        best = settings.skip_penalty * (k - 1)
    for e in range(graph.in_ptr[cur], graph.in_ptr[cur + 1]):
        if graph.in_src[e] == prev:
            best = min(best, float(graph.in_cost[e]))
    if pin_jump is not None and pin_jump[0] == prev:
        best = min(best, pin_jump[1])
    return best


def path_cost(path, costs: np.ndarray, graph: SourceGraph, settings: MatchSettings,
              pins: np.ndarray | None = None) -> float:
    """Total cost of any path under the model (inf when a move is not allowed)."""
    total = 0.0
    run = 0
    for t, s in enumerate(path):
        if not graph.valid[s] or (pins is not None and pins[t] >= 0 and pins[t] != s):
            return INF
        if t > 0:
            step = transition_cost(int(path[t - 1]), int(s), run, graph, settings)
            if not np.isfinite(step):
                return INF
            total += step
            run = run + 1 if s == path[t - 1] else 0
        total += float(costs[t, s])
    return total


def reference_path(costs: np.ndarray, graph: SourceGraph, settings: MatchSettings,
                   pins: np.ndarray | None = None) -> tuple[list[int], float]:
    """The same optimum as :func:`viterbi`, written plainly over a full cost matrix (small inputs)."""
    n_t, n_s = costs.shape
    n_h = settings.max_freeze + 1
    pins = np.full(n_t, -1) if pins is None else pins
    V = [[INF] * n_h for _ in range(n_s)]
    back = []
    for s in range(n_s):
        if graph.valid[s] and pins[0] in (-1, s):
            V[s][0] = float(costs[0, s])
    for t in range(1, n_t):
        new = [[INF] * n_h for _ in range(n_s)]
        ptr = [[None] * n_h for _ in range(n_s)]
        for s in range(n_s):
            if not graph.valid[s] or pins[t] not in (-1, s):
                continue
            for h in range(1, n_h):
                v = V[s][h - 1] + settings.hold_penalty + settings.freeze_penalty * (h - 1)
                new[s][h], ptr[s][h] = v + float(costs[t, s]), (s, h - 1)
            for sp in range(n_s):
                hp = min(range(n_h), key=lambda j: V[sp][j])
                if sp == s or not np.isfinite(V[sp][hp]):
                    continue
                step = transition_cost(sp, s, -1, graph, settings)
                v = V[sp][hp] + step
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
