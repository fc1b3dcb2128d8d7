"""Large tables written once (the search's backpointers), in memory that declines
transparent huge pages."""

from __future__ import annotations

import mmap

import numpy as np


def table(shape, dtype) -> np.ndarray:
    """An uninitialised array for a large table written once (the search's backpointers),
    in its own anonymous mapping with transparent huge pages declined.

    numpy asks Linux for huge pages on every large array (``madvise(MADV_HUGEPAGE)``); a
    huge page is cleared whole at its first touch, which on a virtual machine (a farm node)
    is where the host backs the memory, and slow (``docs/design/process-tuning.md``).
    """
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    if count * dtype.itemsize < 1 << 22 or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.empty(shape, dtype)  # small, or not POSIX (Windows): numpy's own
    buf = mmap.mmap(-1, count * dtype.itemsize, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        buf.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buf, dtype, count).reshape(shape)
