"""The load average, and waiting for a quiet machine, for the speed benchmarks.

Times on these shared machines move with what else runs: each speed benchmark waits
(``--wait`` seconds) for the 1-minute load average to fall to ``--max-load`` (0.5) and, if it
does not, marks its run LOADED: its figures are not comparable with a quiet machine's.
The line after a run also says how much of the CPU time the host took for other guests
while it ran (``steal`` in ``/proc/stat``): a run of two threads slows down when the host
takes one of the two cores, where a one-thread peer (DTW) hardly does.
"""

from __future__ import annotations

import os
import time


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


_START = []


def _cpu_ticks() -> tuple[int, int] | None:
    """(steal, all) CPU ticks since boot, or None where /proc/stat says nothing."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7], sum(fields[:8])) if len(fields) >= 8 else None


def after() -> str:
    """The line to print after the runs: the load average, and the host's steal since
    :func:`before`."""
    line = f"machine load (1, 5, 15 min) after: {load()}"
    now = _cpu_ticks()
    if _START and _START[0] and now and now[1] > _START[0][1]:
        share = (now[0] - _START[0][0]) / (now[1] - _START[0][1])
        line += f"; CPU time taken by the host during the runs (steal): {100 * share:.1f} %"
    return line


def add_arguments(parser) -> None:
    parser.add_argument("--max-load", type=float, default=0.5,
                        help="1-minute load average a quiet machine has (default 0.5)")
    parser.add_argument("--wait", type=float, default=300,
                        help="seconds to wait for the load to fall to --max-load (default 300)")


def wait_for_quiet(max_load: float, wait: float) -> bool:
    deadline = time.monotonic() + wait
    while os.getloadavg()[0] > max_load and time.monotonic() < deadline:
        time.sleep(10)
    return os.getloadavg()[0] <= max_load


def before(args) -> str:
    """Wait for a quiet machine; the line to print: the load average, marked if still loaded."""
    quiet = wait_for_quiet(args.max_load, args.wait)
    _START[:] = [_cpu_ticks()]
    return f"machine load (1, 5, 15 min) before: {load()}" + (
        "" if quiet else f"  LOADED: above {args.max_load} before the run, figures not "
        "comparable with a quiet machine's")
