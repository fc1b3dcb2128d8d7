"""Memory a command will need, checked from the input sizes before it is spent.

A 1M-frame BVH or a 100,000 x 100,000 match would otherwise run the machine into swap or
the kernel's OOM killer, which on a farm takes other jobs down with it. Each estimate is
the large arrays the step allocates (not Python's small change), compared with what the
system says is available (``MemAvailable``), or with a limit the user gives
(``--max-memory``, or ``$USDSPRITE_MAX_MEMORY``: ``8G``, ``512M``, ``2.5G``).
"""

from __future__ import annotations

import os
import re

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
