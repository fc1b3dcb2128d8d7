"""Matching quality on real motion capture: the matcher against nearest neighbour and DTW.

Runs the cases of :func:`usdsprite.match.evaluation.standard_cases` (built from
``../shared/data/mocap``) and prints, per case and method: mean limb-angle error
(degrees, between the chosen frame and the target), share of frames in the right
source clip and frame error (retimed cases), jumps, jumps at true cuts, longest
freeze, stutters, and the score used to rank methods (angle error plus one degree
per glitch per second: stray jumps, stutters, frozen frames beyond two repeats).

    .venv/bin/python benchmarks/match_quality.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from usdsprite.match.evaluation import compare, standard_cases

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
COLUMNS = ("limb_angle_error", "right_clip", "frame_error", "jumps", "jumps_at_cuts", "true_cuts",
           "longest_freeze", "stutters", "score")


def main() -> None:
    if not MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {MOCAP}")
    print(f"{'case':14} {'method':8} " + " ".join(f"{c[:12]:>12}" for c in COLUMNS))
    for case in standard_cases(MOCAP, ROOT / "samples" / "jointmaps"):
        for method, sc in compare(case).items():
            cells = []
            for c in COLUMNS:
                v = sc.get(c, "")
                cells.append(f"{v:12.3f}" if isinstance(v, float) else f"{v!s:>12}")
            print(f"{case.name:14} {method:8} " + " ".join(cells))


if __name__ == "__main__":
    main()
