"""``match``: two skeleton sequences and one settings object in, a frame remap out.

The pipeline (pure numpy and numba; no pxr):

1. pose features of both sequences, the camera roll between them and the target's own
   direction noise, which raises the price of a jump (:mod:`.features`);
2. the source's transition graph (:mod:`.graph`);
3. the global pass: an exact Viterbi search over the whole target (:mod:`.dp`),
   with the pose costs computed a block of target frames at a time;
4. refinement by movements, then averaging inside each movement (:mod:`.movements`);
5. per-frame costs and the counts a supervisor asks about (:mod:`.stats`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from threadpoolctl import ThreadpoolController

import usdsprite
from usdsprite.core import budget
from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.errors import MatchError
from usdsprite.match import movements
from usdsprite.match.dp import Movements, capped, pin_bounds, viterbi
from usdsprite.match.features import PoseFeatures, direction_noise, embed, estimate_roll, pose_features
from usdsprite.match.graph import SourceGraph, build_graph
from usdsprite.match.settings import MatchSettings
from usdsprite.match.stats import remap_stats

BLOCK_BYTES = 128 << 20  # cost rows made at a time: large enough for BLAS, small for memory


def block_rows(n_source: int) -> int:
    """How many target rows of pose costs make one block."""
    return int(np.clip(BLOCK_BYTES // (4 * max(n_source, 1)), 16, 1024))

BLAS_THREADS = os.cpu_count() or 1
#: The relative cost cap is never below this: a target made from the source's own frames
#: costs so little (0.0009 a frame) that a cap near it would flatten the differences
#: between neighbouring frames; the real clean targets of the quality table get 0.06-0.08.
COST_CAP_FLOOR = 0.05
_POOLS: list = []  # one controller: each new one reads the process's maps (2 ms a block)


def _blas_threads(n: int):
    if not _POOLS:
        _POOLS.append(ThreadpoolController())
    return _POOLS[0].limit(limits=n)

#: Blocks of target rows are at most a twentieth of the target (so progress moves), and at
#: least this many rows.
PROGRESS_ROWS = 256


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
    source_takes : int64 (T,)
        The take (an index into ``take_names``) each chosen frame comes from; its number in
        ``source_frames`` is that take's own.
    segment_takes : int64 (M,)
        The take of each of ``segments``.
    take_names : tuple of str
        The source's takes (one, ``("source",)``, for a match against one sequence).
    placement : float64 (T, 3, 3)
        For every target frame, the source-to-target pixel matrix that lands the chosen
        frame's root and body size on the target's (:mod:`usdsprite.core.placement`).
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
    source_takes: np.ndarray | None = None
    segment_takes: np.ndarray | None = None
    take_names: tuple = ("source",)
    placement: np.ndarray | None = None

    def __post_init__(self):
        if self.source_takes is None:
            object.__setattr__(self, "source_takes", np.zeros(len(self.source_frames), np.int64))
        if self.segment_takes is None:
            object.__setattr__(self, "segment_takes", np.zeros(len(self.segments), np.int64))

    def as_json(self) -> dict:
        """The JSON remap for pipelines that do not speak USD."""
        return {
            "target_frames": self.target_frames.tolist(),
            "source_frames": self.source_frames.tolist(),
            "cost": [round(float(c), 6) for c in self.cost],
            "segments": self.segments.tolist(),
            "takes": list(self.take_names),
            "source_takes": self.source_takes.tolist(),
            "segment_takes": self.segment_takes.tolist(),
            "target_runs": self.runs.tolist(),
            "settings": self.settings.as_dict(),
            "stats": self.stats,
            "fps": self.fps,
            **({"placement": np.round(self.placement, 6).tolist()} if self.placement is not None else {}),
            "version": usdsprite.__version__,
        }


def _check_inputs(source: SkeletonSequence, target: SkeletonSequence) -> None:
    if source.topology != target.topology:
        raise MatchError(
            f"source and target skeletons differ: source joints {', '.join(source.topology.names[:6])}"
            f"{', ...' if source.n_joints > 6 else ''} ({source.n_joints}), target "
            f"{', '.join(target.topology.names[:6])}{', ...' if target.n_joints > 6 else ''} "
            f"({target.n_joints}); import both onto the same skeleton")


@njit(parallel=True, cache=True)
def _range_costs(left, right, offset, scale, lo, hi, flat, t0, t1, out):
    for r in prange(t1 - t0):
        t = t0 + r
        for s in range(lo[t], hi[t] + 1):
            if flat[t]:
                out[r, s] = 0.0
                continue
            v = offset
            for e in range(left.shape[1]):
                v += left[t, e] * right[s, e]
            out[r, s] = max(v * scale, 0.0)


class _Costs:
    """Pose costs of target frames against source frames, computed on demand in blocks."""

    def __init__(self, tfeat: PoseFeatures, sfeat: PoseFeatures):
        compact = bool(tfeat.mask.all() and sfeat.mask.all())
        self.left = embed(tfeat, "left", compact)
        self.right = embed(sfeat, "right", compact)
        self.flat = ~tfeat.usable
        self.constant = tfeat.constant
        # the constant folded in, so one product gives the cost
        self.left_one = np.ascontiguousarray(np.concatenate(
            [self.left, np.full((len(self.left), 1), self.constant)], axis=1), dtype=np.float32)
        self.right_one = np.ascontiguousarray(np.concatenate(
            [self.right, np.ones((len(self.right), 1), np.float32)], axis=1))
        self.right_one_t = np.ascontiguousarray(self.right_one.T)  # the layout BLAS is fastest with

    def block(self, t0: int, t1: int, out: np.ndarray | None = None, s0: int = 0,
              s1: int | None = None) -> np.ndarray:
        """``float32 (t1 - t0, s1 - s0)`` pose costs of target frames t0..t1-1 against source
        frames s0..s1-1 (all by default; may dip a rounding error below 0), into ``out`` when
        given (its first ``t1 - t0`` rows)."""
        right = self.right_one_t[:, s0:s1]
        out = np.empty((t1 - t0, right.shape[1]), np.float32) if out is None else out[:t1 - t0]
        with _blas_threads(BLAS_THREADS):  # only for the product itself (see match)
            np.matmul(self.left_one[t0:t1], right, out=out)
        flat = self.flat[t0:t1]
        if flat.any():
            out[flat] = 0.0  # no usable joints: let the time model decide
        return out

    def typical(self, valid: np.ndarray, most: int = 256) -> float:
        """The median over target frames (at most ``most``, evenly spaced; frames with no
        usable joints left out) of the lowest cost each has among the ``valid`` source
        frames: what a fair match costs on this target."""
        t = np.flatnonzero(~self.flat)
        if not len(t) or not valid.any():
            return 0.0
        t = t[np.linspace(0, len(t) - 1, min(most, len(t))).astype(np.int64)]
        with _blas_threads(BLAS_THREADS):
            block = self.left_one[t] @ self.right_one_t
        if not valid.all():
            block[:, ~valid] = np.inf
        return float(np.median(block.min(axis=1)))

    def rows(self, n: int):
        """Blocks of rows, in one buffer reused from block to block (each block is consumed
        before the next is made): no fresh pages to fault in for every block."""
        rows = min(block_rows(len(self.right_one)), max(PROGRESS_ROWS, -(-n // 20)))
        buf = np.empty((min(n, rows), len(self.right_one)), np.float32)
        for t0 in range(0, n, rows):
            yield t0, self.block(t0, min(n, t0 + rows), buf)

    def range_rows(self, lo: np.ndarray, hi: np.ndarray):
        """Like :meth:`rows`, but each row holds only the costs a bounded pass reads: its
        own range and the next row's (for the cut's distance term); the rest is garbage."""
        n = len(lo)
        rows = min(block_rows(self.right.shape[0]), max(PROGRESS_ROWS, -(-n // 20)))
        buf = np.empty((min(n, rows), self.right.shape[0]), dtype=np.float32)
        a = np.minimum(lo, np.append(lo[1:], lo[-1]))
        b = np.maximum(hi, np.append(hi[1:], hi[-1]))
        for t0 in range(0, n, rows):
            t1 = min(n, t0 + rows)
            _range_costs(self.left, self.right, self.constant, 1.0, a, b, self.flat, t0, t1, buf)
            yield t0, buf[:t1 - t0]

    def at(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        dots = (self.left[t].astype(np.float64) * self.right[s].astype(np.float64)).sum(axis=1)
        out = np.maximum(dots + self.constant, 0.0)
        out[self.flat[t]] = 0.0
        return out.astype(np.float32)


def _refine(path, costs: _Costs, graph: SourceGraph, pinned, settings, lo0, hi0,
            segments, ids, progress=None):
    """Match again with each target run held inside its source movement.

    One Viterbi pass over the whole target: target frame t may only show frames of the
    movement its run was given (pins stay as they are), and a jump or cut that stays
    inside one movement costs ``large_jump_penalty`` times its length over the
    movement's length on top.
    """
    def fit(a, b, m):  # the cheapest frames of movement m for target frames a..b, as searched
        lo, hi = segments[m]
        block = capped(costs.block(a, b + 1, s0=lo, s1=hi + 1), settings)
        block[:, ~graph.valid[lo:hi + 1]] = np.inf
        return float(block.min(axis=1).sum())

    runs = movements.runs_of(path, ids, settings.min_run, graph.advance_ok, settings.max_skip, fit)
    lo, hi = lo0.copy(), hi0.copy()
    for t0, t1, m in runs:
        keep = ~pinned[t0:t1 + 1]
        lo[t0:t1 + 1][keep], hi[t0:t1 + 1][keep] = segments[m]
    seg_len = np.ones(graph.n_frames)
    inside = ids >= 0
    seg_len[inside] = segments[ids[inside], 1] - segments[ids[inside], 0] + 1
    moves = Movements(ids, seg_len, settings.large_jump_penalty)
    refined, _ = viterbi(_reported(costs.range_rows(lo, hi), progress, len(path)), len(path), graph,
                         settings, lo, hi, moves)
    return refined


def _run_table(path, ids, segments, frames_src, frames_tgt):
    runs = movements.runs_of(path, ids, 1)
    seg = np.array([[frames_src[segments[m][0]], frames_src[segments[m][1]]] for _, _, m in runs],
                   dtype=np.int64).reshape(-1, 2)
    tr = np.array([[frames_tgt[a], frames_tgt[b]] for a, b, _ in runs], dtype=np.int64).reshape(-1, 2)
    return seg, tr


def memory_estimate(n_target: int, n_source: int) -> int:
    """Bytes a match allocates, at most: one byte of backpointer per target x source frame
    (half a byte with the default moves), two blocks of pose costs, and the features and
    sequences (about 2 kB a frame)."""
    return n_target * n_source + 2 * BLOCK_BYTES + 2000 * (n_target + n_source)


def match(source: SkeletonSequence, target: SkeletonSequence,
          settings: MatchSettings = MatchSettings(), max_memory: str | None = None,
          progress=None) -> RemapResult:
    """Pick a source frame for every target frame (articulated video sprites).

    Parameters
    ----------
    source, target : SkeletonSequence
        On the same topology; positions in pixels of their own images.
    settings : MatchSettings
    max_memory : str, optional
        A budget such as ``"8G"`` (default: what the system has available); a match that
        would need more is refused before anything is allocated.
    progress : callable, optional
        Called with the number of target rows searched so far, out of ``T`` for the global
        pass and ``2 T`` with the refinement, after every block of rows.

    Returns
    -------
    RemapResult
    """
    _check_inputs(source, target)
    if any(len(p) == 3 for p in settings.pins + settings.exclude):
        raise MatchError("a pin or exclude names a take: match against the takes "
                         "(usdsprite.match.takes.match_takes)")
    budget.require(memory_estimate(target.n_frames, source.n_frames),
                   f"matching {target.n_frames:,} target frames against {source.n_frames:,} source "
                   "frames", "match the target in parts, or give more memory (--max-memory)",
                   max_memory)
    # The pose costs come from BLAS and the search from numba's threads: BLAS threads left
    # spinning after a product would take the cores from the search, so BLAS gets its
    # threads only while it multiplies.
    with _blas_threads(1):
        return _match(source, target, settings, progress)


def warm_up() -> None:
    """Load the compiled kernels from numba's cache (0.4 s) with a match of a few frames, so
    a caller can do it in a thread while it reads its stages (USD and numba's loading both
    let go of the GIL for most of it). The kernels' types do not depend on the settings, so
    the defaults load what any match uses; a failure here is left to the real match."""
    from usdsprite.core.skeleton import HUMAN15
    rng = np.random.default_rng(0)
    n = 24
    pos = 20 + 10 * np.sin(np.arange(n)[:, None, None] / 3 + rng.uniform(0, 6, (1, 15, 2)))
    seq = SkeletonSequence(HUMAN15, np.arange(n), pos, np.ones((n, 15)), np.ones((n, 15), bool),
                           24.0, (64, 48))
    try:
        match(seq, seq.take(np.r_[0:8, 16:24]))
    except Exception:  # noqa: BLE001 - only a warm-up: the match that counts reports its own
        pass


def _reported(blocks, progress, base: int):
    """``blocks`` as they are, telling ``progress`` the rows done after each is searched."""
    for t0, block in blocks:
        yield t0, block
        if progress is not None:
            progress(base + t0 + len(block))


def _match(source: SkeletonSequence, target: SkeletonSequence, settings: MatchSettings,
           progress=None) -> RemapResult:
    roll = estimate_roll(source, target, settings)
    given = settings
    noise = direction_noise(target, settings)
    if settings.jump_noise_frames > 0:  # the noise's cost: dw (2 - 2 cos) ~ dw sigma^2 a frame
        settings = settings.replace(jump_penalty=settings.jump_penalty + settings.jump_noise_frames
                                    * settings.direction_weight * noise ** 2)
    sfeat = pose_features(source, settings)
    tfeat = pose_features(target, settings, roll)
    graph = build_graph(source.frames, sfeat, settings)
    n_valid = int(graph.valid.sum())
    if n_valid == 0:
        raise MatchError("no source frame is usable (too few visible joints, or all excluded)")
    if target.n_frames > settings.max_reuse * n_valid:
        raise MatchError(f"the target ({target.n_frames} frames) is more than {settings.max_reuse:g} "
                         f"times the usable source ({n_valid} frames); give more source footage "
                         "or raise max_reuse")
    n_t, n_s = target.n_frames, graph.n_frames
    lo, hi = np.zeros(n_t, np.int64), np.full(n_t, n_s - 1, np.int64)
    pinned = pin_bounds(settings, target.frames, source.frames, graph.valid, lo, hi)
    costs = _Costs(tfeat, sfeat)
    cap = settings.cost_cap
    if not cap and settings.cost_cap_scale > 0:
        cap = max(settings.cost_cap_scale * costs.typical(graph.valid), COST_CAP_FLOOR)
    settings = settings.replace(cost_cap=float(cap))  # the search's own
    path0, _ = viterbi(_reported(costs.rows(n_t), progress, 0), n_t, graph, settings, lo, hi)

    passes = {"global": {"cost": float(costs.at(np.arange(target.n_frames), path0).sum()),
                         **remap_stats(path0, source.frames, settings.max_skip, settings.stutter_window)}}
    path = path0
    segments = movements.movement_segments(graph, settings)
    ids = movements.segment_ids(segments, graph.n_frames)
    if settings.refine:
        path = _refine(path0, costs, graph, pinned, settings, lo, hi, segments, ids, progress)
        passes["refine"] = _pass_summary(path, path0, costs, source.frames, settings)
        runs = movements.runs_of(path, ids, 1)
        fixed = pinned
        smooth = movements.smoothed(path, source.frames, runs, settings.smoothing_window,
                                    settings.max_skip, fixed, graph.valid)
        passes["smooth"] = _pass_summary(smooth, path, costs, source.frames, settings)
        path = smooth
    seg, runs_t = _run_table(path, ids, segments, source.frames, target.frames)
    cost = costs.at(np.arange(target.n_frames), path)
    stats = remap_stats(path, source.frames, settings.max_skip, settings.stutter_window)
    stats["fallback_frames"] = target.frames[~tfeat.usable].tolist()
    stats["total_cost"] = float(cost.sum())
    stats["roll_degrees"] = round(float(np.degrees(roll)), 3)
    stats["cost_cap"] = round(float(cap), 6)
    stats["target_noise_degrees"] = round(float(np.degrees(noise)), 3)
    stats["jump_price"] = round(float(settings.jump_penalty), 6)
    stats["passes"] = passes
    from usdsprite.core import placement
    places = placement.placements(source.positions, source.frames, path, target.positions,
                                  source.topology)
    return RemapResult(target.frames.copy(), source.frames[path], path, cost, seg, runs_t,
                       given, stats, target.fps, placement=places)


def _pass_summary(path, before, costs: _Costs, frames, settings) -> dict:
    t = np.arange(len(path))
    return {"changed_frames": int((path != before).sum()),
            "cost": float(costs.at(t, path).sum()),
            **remap_stats(path, frames, settings.max_skip, settings.stutter_window)}
