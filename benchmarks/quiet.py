"""The load average, and waiting for a quiet machine, for the speed benchmarks.

Times on these shared machines move with what else runs: each speed benchmark waits
(``--wait`` seconds) for the 1-minute load average to fall to ``--max-load`` (0.5) and, if it
does not, marks its run LOADED: its figures are not comparable with a quiet machine's.
"""

from __future__ import annotations

import os
import time


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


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
    return f"load average before: {load()}" + (
        "" if quiet else f"  LOADED: above {args.max_load} before the run, figures not "
        "comparable with a quiet machine's")
