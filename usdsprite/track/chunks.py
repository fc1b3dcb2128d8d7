"""Tracking a long source on the farm: overlapping chunks tracked apart, then stitched (pure
numpy).

A chunk is a span of frame numbers tracked as footage of its own: it starts from the
landmark model (the person detector on its first frame) or from the user's clicks when they
fall in it, and honours the user's keys and occlusions that fall in it. Consecutive chunks
share ``overlap`` frames. :func:`stitch` crossfades each overlap from the earlier chunk's
track to the later one's (weights rising linearly across it), so a seam has no jump; each
joint's confidence and visibility come from the chunk that weighs more at that frame.
"""

from __future__ import annotations

import numpy as np

from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.errors import InputError

#: Frames a chunk tracks, and frames two consecutive chunks share.
CHUNK_FRAMES = 1500
OVERLAP = 48


def spans(first: int, last: int, size: int = CHUNK_FRAMES, overlap: int = OVERLAP) -> list[tuple[int, int]]:
    """Inclusive frame-number spans covering ``first``..``last``, each ``size`` frames (the
    last one up to half as many again, rather than a sliver), consecutive ones sharing
    ``overlap`` frames; one span when the footage is no longer than that."""
    if size <= 2 * overlap:
        raise InputError(f"a tracking chunk of {size} frames must be longer than twice the overlap "
                         f"({overlap})")
    out = []
    a = first
    while True:
        b = a + size - 1
        if b + size // 2 >= last:
            out.append((a, last))
            return out
        out.append((a, b))
        a = b - overlap + 1


def stitch(parts: list[SkeletonSequence]) -> SkeletonSequence:
    """One sequence from chunk tracks in frame order, each overlap crossfaded."""
    parts = sorted(parts, key=lambda p: int(p.frames[0]))
    first = parts[0]
    for a, b in zip(parts, parts[1:]):
        if b.topology != first.topology or b.image_size != first.image_size or b.fps != first.fps:
            raise InputError("the chunks to stitch are not of one footage (their skeletons, image "
                             "sizes or rates differ)")
        if not (b.frames[0] <= a.frames[-1] < b.frames[-1]):
            raise InputError(f"chunks {a.frames[0]}-{a.frames[-1]} and {b.frames[0]}-{b.frames[-1]} "
                             "do not overlap: every chunk must share frames with the next")
    frames = np.unique(np.concatenate([p.frames for p in parts]))
    n, j = len(frames), first.n_joints
    pos = np.zeros((n, j, 2))
    conf = np.zeros((n, j), np.float32)
    vis = np.zeros((n, j), bool)
    weight = np.zeros(n)  # what has been laid down at each frame so far counts this much
    for k, p in enumerate(parts):
        rows = np.searchsorted(frames, p.frames)
        w = np.ones(len(rows))
        if k:  # the overlap with the chunk before: this one's weight rises across it
            shared = np.flatnonzero(weight[rows] > 0)
            m = len(shared)
            w[shared] = (np.arange(m) + 1) / (m + 1)
        x = p.positions.astype(np.float64)
        mine = np.isfinite(x).all(axis=2)
        before = np.isfinite(pos[rows]).all(axis=2) & (weight[rows] > 0)[:, None]
        wj = np.where(before & mine, w[:, None], np.where(mine, 1.0, 0.0))
        pos[rows] = (1 - wj)[..., None] * np.nan_to_num(pos[rows]) + wj[..., None] * np.nan_to_num(x)
        pos[rows] = np.where((mine | before)[..., None], pos[rows], np.nan)
        take = wj >= 0.5
        conf[rows] = np.where(take, p.confidence, conf[rows])
        vis[rows] = np.where(take, p.visible, vis[rows])
        weight[rows] = 1
    return SkeletonSequence(first.topology, frames, pos, conf, vis, first.fps, first.image_size,
                            first.origin)
