"""What a remap does frame to frame: holds, advances, jumps; freezes and stutters."""

from __future__ import annotations

import numpy as np

HOLD, ADVANCE, JUMP = 0, 1, 2


def classify_moves(index: np.ndarray, frames: np.ndarray, max_skip: int) -> np.ndarray:
    """``int8 (T-1,)``: HOLD, ADVANCE (k <= max_skip frames forward within a clip) or JUMP."""
    index = np.asarray(index)
    di = np.diff(index)
    df = np.diff(frames[index])
    out = np.full(len(di), JUMP, dtype=np.int8)
    out[di == 0] = HOLD
    out[(di >= 1) & (di <= max_skip) & (df == di)] = ADVANCE
    return out


def remap_stats(index: np.ndarray, frames: np.ndarray, max_skip: int, stutter_window: int) -> dict:
    """Counts a supervisor asks about.

    - ``jumps``: moves that are neither a hold nor an advance;
    - ``longest_freeze``: most repeats of one source frame in a row (0 = never shown twice);
    - ``stutters``: jumps back by at most ``stutter_window`` source frames (going back and
      forth between nearby frames).
    """
    moves = classify_moves(index, frames, max_skip)
    # the longest run of holds: between consecutive non-holds (and the ends)
    edges = np.flatnonzero(np.concatenate([[True], moves != HOLD, [True]]))
    longest = int(np.diff(edges).max()) - 1 if len(moves) else 0
    back = -np.diff(frames[np.asarray(index)])
    stutters = int(((moves == JUMP) & (back > 0) & (back <= stutter_window)).sum())
    return {"jumps": int((moves == JUMP).sum()), "longest_freeze": int(longest),
            "stutters": stutters}
