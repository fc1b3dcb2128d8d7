"""``match``: two skeleton sequences and one settings object in, a frame remap out.

The pipeline (pure numpy and numba; no pxr):

1. pose features of both sequences (:mod:`.features`);
2. the source's transition graph (:mod:`.graph`);
3. the global pass: an exact Viterbi search over the whole target (:mod:`.dp`),
   with the pose costs computed a block of target frames at a time;
4. refinement by movements, then averaging inside each movement (:mod:`.movements`);
5. per-frame costs and the counts a supervisor asks about (:mod:`.stats`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import usdsprite
from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.errors import MatchError
from usdsprite.match import movements
from usdsprite.match.dp import _pin_states, viterbi
from usdsprite.match.features import PoseFeatures, cost_block, embed, pose_features
from usdsprite.match.graph import SourceGraph, build_graph
from usdsprite.match.settings import MatchSettings
from usdsprite.match.stats import remap_stats

BLOCK_ROWS = 256


@dataclass(frozen=True)
class RemapResult:
    """For every target frame, the source frame to show.

    Attributes
    ----------
    target_frames, source_frames : int64 (T,)
        Frame numbers, each in its own sequence's time codes.
    source_index : int64 (T,)
        Positions of the chosen frames in the source sequence.
    cost : float32 (T,)
        Pose cost of each chosen frame.
    segments : int64 (M, 2)
        The source movements used, as inclusive source frame ranges, in target order.
    runs : int64 (M, 2)
        The target frame range built from each of those movements.
    settings : MatchSettings
    stats : dict
        ``jumps``, ``longest_freeze``, ``stutters``, ``fallback_frames`` (target frames
        with too few usable joints, bridged by the time model) and ``passes`` (what the
        global pass, the refinement and the averaging each gave and changed).
    fps : float
        The target's frame rate.
    """

    target_frames: np.ndarray
    source_frames: np.ndarray
    source_index: np.ndarray
    cost: np.ndarray
    segments: np.ndarray
    runs: np.ndarray
    settings: MatchSettings
    stats: dict
    fps: float

    def as_json(self) -> dict:
        """The JSON remap for pipelines that do not speak USD."""
        return {
            "target_frames": self.target_frames.tolist(),
            "source_frames": self.source_frames.tolist(),
            "cost": [round(float(c), 6) for c in self.cost],
            "segments": self.segments.tolist(),
            "target_runs": self.runs.tolist(),
            "settings": self.settings.as_dict(),
            "stats": self.stats,
            "fps": self.fps,
            "version": usdsprite.__version__,
        }


def _check_inputs(source: SkeletonSequence, target: SkeletonSequence) -> None:
    if source.topology != target.topology:
        raise MatchError(
            f"source and target skeletons differ: source joints {', '.join(source.topology.names[:6])}"
            f"{', ...' if source.n_joints > 6 else ''} ({source.n_joints}), target "
            f"{', '.join(target.topology.names[:6])}{', ...' if target.n_joints > 6 else ''} "
            f"({target.n_joints}); import both onto the same skeleton")


class _Costs:
    """Pose costs of target frames against source frames, computed on demand in blocks."""

    def __init__(self, tfeat: PoseFeatures, graph: SourceGraph, settings: MatchSettings):
        self.left = embed(tfeat, settings, "left")
        self.flat = ~tfeat.usable
        self.graph = graph
        self.weights = tfeat.weights
        self.settings = settings

    def block(self, t0: int, t1: int, s0: int = 0, s1: int | None = None) -> np.ndarray:
        out = cost_block(self.left[t0:t1], self.graph.right[s0:s1], self.weights, self.settings)
        out[self.flat[t0:t1]] = 0.0  # no usable joints: let the time model decide
        return out

    def rows(self, n: int):
        for t0 in range(0, n, BLOCK_ROWS):
            yield t0, self.block(t0, min(n, t0 + BLOCK_ROWS))

    def at(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        total = float(self.weights.sum())
        dots = (self.left[t].astype(np.float64) * self.graph.right[s].astype(np.float64)).sum(axis=1)
        out = np.maximum((dots + self.settings.missing_cost * total) / total, 0.0)
        out[self.flat[t]] = 0.0
        return out.astype(np.float32)


def _pin_jump(graph: SourceGraph, pins: np.ndarray, weights, settings):
    """The forced jump into the pin at target index t: from the best previous state."""

    def jump(t, vmin):
        target = pins[t]
        d = cost_block(graph.left[graph.nxt], graph.right[target:target + 1], weights, settings)[:, 0]
        value = vmin + settings.jump_penalty + settings.jump_distance_weight * d
        value[target] = np.inf  # staying is a hold, not a jump
        sp = int(np.argmin(value))
        if not np.isfinite(value[sp]):
            return -1, np.inf
        return sp, float(settings.jump_penalty + settings.jump_distance_weight * d[sp])

    return jump


def _subgraph(graph: SourceGraph, a: int, b: int, settings: MatchSettings) -> SourceGraph:
    """The graph restricted to source frames a..b, with the large-jump penalty on its jumps."""
    n = b - a + 1
    adv = graph.advance_ok[a:b + 1].copy()
    for k in range(1, adv.shape[1] + 1):
        adv[:k, k - 1] = False  # no advance from before the movement
    src, dst, cost = [], [], []
    for s in range(a, b + 1):
        for e in range(graph.in_ptr[s], graph.in_ptr[s + 1]):
            sp = int(graph.in_src[e])
            if a <= sp <= b:
                extra = settings.large_jump_penalty * abs(s - int(graph.nxt[sp])) / n
                src.append(sp - a)
                dst.append(s - a)
                cost.append(float(graph.in_cost[e]) + extra)
    dst = np.array(dst, dtype=np.int64)
    ptr = np.searchsorted(dst, np.arange(n + 1)).astype(np.int64)
    return SourceGraph(graph.valid[a:b + 1].copy(), adv, np.clip(graph.nxt[a:b + 1] - a, 0, n - 1),
                       ptr, np.array(src, dtype=np.int64), np.array(cost, dtype=np.float64),
                       graph.left[a:b + 1], graph.right[a:b + 1])


def _entry_costs(graph: SourceGraph, prev: int, a: int, b: int, weights, settings) -> np.ndarray:
    """Cost of arriving at each of source frames a..b right after showing ``prev``."""
    s = np.arange(a, b + 1)
    d = cost_block(graph.left[graph.nxt[prev]:graph.nxt[prev] + 1], graph.right[a:b + 1],
                   weights, settings)[0].astype(np.float64)
    out = settings.jump_penalty + settings.jump_distance_weight * d
    k = s - prev
    for step in range(1, settings.max_skip + 1):
        ok = (k == step) & graph.advance_ok[s, step - 1]
        out[ok] = settings.skip_penalty * (step - 1)
    out[s == prev] = settings.hold_penalty
    return out


def _refine(path, costs: _Costs, graph: SourceGraph, pins, weights, settings):
    segments = movements.movement_segments(graph, weights, settings)
    ids = movements.segment_ids(segments, graph.n_frames)
    runs = movements.runs_of(path, ids, settings.min_run)
    out = path.copy()
    for r, (t0, t1, m) in enumerate(runs):
        a, b = (int(v) for v in segments[m])
        run_pins = pins[t0:t1 + 1]
        if ((run_pins >= 0) & ((run_pins < a) | (run_pins > b))).any():
            continue  # a pin outside this movement: keep the global pass here
        sub = _subgraph(graph, a, b, settings)
        block = costs.block(t0, t1 + 1, a, b + 1).astype(np.float32)
        if t0 > 0:
            block[0] += _entry_costs(graph, int(out[t0 - 1]), a, b, weights, settings).astype(np.float32)
        local_pins = np.where(run_pins >= 0, run_pins - a, -1)
        try:
            local, _ = viterbi([(0, block)], t1 - t0 + 1, sub, settings, local_pins,
                               _pin_jump(sub, local_pins, weights, settings))
        except MatchError:
            continue  # the movement cannot carry the run (too short for the freeze limit)
        out[t0:t1 + 1] = local + a
    return out, segments, ids


def _run_table(path, ids, segments, frames_src, frames_tgt):
    runs = movements.runs_of(path, ids, 1)
    seg = np.array([[frames_src[segments[m][0]], frames_src[segments[m][1]]] for _, _, m in runs],
                   dtype=np.int64).reshape(-1, 2)
    tr = np.array([[frames_tgt[a], frames_tgt[b]] for a, b, _ in runs], dtype=np.int64).reshape(-1, 2)
    return seg, tr


def match(source: SkeletonSequence, target: SkeletonSequence,
          settings: MatchSettings = MatchSettings()) -> RemapResult:
    """Pick a source frame for every target frame (articulated video sprites).

    Parameters
    ----------
    source, target : SkeletonSequence
        On the same topology; positions in pixels of their own images.
    settings : MatchSettings

    Returns
    -------
    RemapResult
    """
    _check_inputs(source, target)
    sfeat = pose_features(source, settings)
    tfeat = pose_features(target, settings)
    graph = build_graph(source.frames, sfeat, settings)
    n_valid = int(graph.valid.sum())
    if n_valid == 0:
        raise MatchError("no source frame is usable (too few visible joints, or all excluded)")
    if target.n_frames > settings.max_reuse * n_valid:
        raise MatchError(f"the target ({target.n_frames} frames) is more than {settings.max_reuse:g} "
                         f"times the usable source ({n_valid} frames); give more source footage "
                         "or raise max_reuse")
    pins = _pin_states(settings, target.frames, source.frames, graph.valid)
    costs = _Costs(tfeat, graph, settings)
    weights = sfeat.weights
    path0, total0 = viterbi(costs.rows(target.n_frames), target.n_frames, graph, settings, pins,
                            _pin_jump(graph, pins, weights, settings))

    passes = {"global": {"cost": float(costs.at(np.arange(target.n_frames), path0).sum()),
                         **remap_stats(path0, source.frames, settings.max_skip, settings.stutter_window)}}
    path = path0
    segments = movements.movement_segments(graph, weights, settings)
    ids = movements.segment_ids(segments, graph.n_frames)
    if settings.refine:
        path, segments, ids = _refine(path0, costs, graph, pins, weights, settings)
        passes["refine"] = _pass_summary(path, path0, costs, source.frames, settings)
        runs = movements.runs_of(path, ids, settings.min_run)
        fixed = pins >= 0
        smooth = movements.smoothed(path, source.frames, runs, settings.smoothing_window,
                                    settings.max_skip, fixed, graph.valid)
        passes["smooth"] = _pass_summary(smooth, path, costs, source.frames, settings)
        path = smooth
    seg, runs_t = _run_table(path, ids, segments, source.frames, target.frames)
    cost = costs.at(np.arange(target.n_frames), path)
    stats = remap_stats(path, source.frames, settings.max_skip, settings.stutter_window)
    stats["fallback_frames"] = target.frames[~tfeat.usable].tolist()
    stats["total_cost"] = float(cost.sum())
    stats["passes"] = passes
    return RemapResult(target.frames.copy(), source.frames[path], path, cost, seg, runs_t,
                       settings, stats, target.fps)


def _pass_summary(path, before, costs: _Costs, frames, settings) -> dict:
    t = np.arange(len(path))
    return {"changed_frames": int((path != before).sum()),
            "cost": float(costs.at(t, path).sum()),
            **remap_stats(path, frames, settings.max_skip, settings.stutter_window)}
