"""Memory a command will need, checked from the input sizes before it is spent.

A 1M-frame BVH or a 100,000 x 100,000 match would otherwise run the machine into swap or
the kernel's OOM killer, which on a farm takes other jobs down with it. Each estimate is
the large arrays the step allocates (not Python's small change), compared with what the
system says is available (``MemAvailable``), or with a limit the user gives
(``--max-memory``, or ``$USDSPRITE_MAX_MEMORY``: ``8G``, ``512M``, ``2.5G``).
"""

from __future__ import annotations

import ctypes
import mmap
import os
import re

import numpy as np

from usdsprite.errors import InputError, UsageError

GIB = 1 << 30


def parse_size(text: str) -> int:
    """``"8G"``, ``"512M"``, ``"2.5GiB"``, ``"1000000"`` -> bytes."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(?:i?B)?\s*", str(text), re.IGNORECASE)
    if not m or float(m.group(1)) <= 0:
        raise UsageError(f"--max-memory {text!r}: expected a size such as 8G or 512M")
    return int(float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " "))


def available() -> int:
    """Bytes the system can give without swapping (``MemAvailable``)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def limit(max_memory: str | None = None) -> tuple[int, str]:
    """The budget and where it comes from."""
    given = max_memory or os.environ.get("USDSPRITE_MAX_MEMORY")
    if given:
        return parse_size(given), "--max-memory"
    return available(), "available"


def size_text(n: float) -> str:
    """``"9.3 GiB"``, ``"200 MiB"``."""
    return f"{n / GIB:.1f} GiB" if n >= GIB else f"{n / (1 << 20):.0f} MiB"


def require(need: int, what: str, advice: str, max_memory: str | None = None, path=None) -> None:
    """Refuse with one line when ``need`` bytes exceed the budget."""
    budget, source = limit(max_memory)
    if need > budget:
        raise InputError(f"{what} needs about {size_text(need)}, more than the "
                         f"{size_text(budget)} {source}: {advice}", path=path)


def table(shape, dtype) -> np.ndarray:
    """An uninitialised array for a large table written once (the search's backpointers),
    in its own anonymous mapping with transparent huge pages declined.

    numpy asks Linux for huge pages on every large array (``madvise(MADV_HUGEPAGE)``). A
    huge page must be found whole and cleared at its first touch, and on virtual machines
    (render-farm nodes, this one) that first touch is where the host backs the memory: the
    54,000 x 9,000 match spent 6.9 s of system time faulting in its 486 MB of backpointers
    that way, against under 0.3 s in ordinary pages.
    """
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    if count * dtype.itemsize < 1 << 22 or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.empty(shape, dtype)  # small, or not POSIX (Windows): numpy's own
    buf = mmap.mmap(-1, count * dtype.itemsize, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        buf.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buf, dtype, count).reshape(shape)


def keep_freed_memory(largest: int = GIB) -> bool:
    """Have glibc's malloc serve blocks of up to ``largest`` bytes from its heap and keep
    what is freed there (``mallopt``: ``M_MMAP_THRESHOLD``, ``M_TRIM_THRESHOLD``), for a
    process that ends after one command. By default a block over 128 kB (up to 32 MB, as
    its threshold grows) is a fresh ``mmap`` and freed memory goes back to the system, so
    each of a match's temporaries (a block of features, of pose costs) is faulted in anew,
    and on a virtual machine (farm nodes, this project's machine) a fault is slow: the
    54,000 x 9,000 match command took 220,000 minor faults and 0.7-0.8 s of system time,
    with this 150,000 and 0.5-0.6 s (7 alternated pairs: 4.08 s against 3.85 s, medians);
    its peak memory is the same. Returns whether it was set (False away from glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(mallopt(m_mmap_threshold, largest)) and bool(mallopt(m_trim_threshold, largest))
