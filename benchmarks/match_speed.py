"""Matcher speed against dtaidistance's C DTW, on a 30-minute source and a 5-minute target.

Both sequences are built from the shared motion capture (``../shared/data/mocap``),
every clip repeated with variation (another body, speed and noise each time). In
the same run it times ``dtaidistance.dtw_ndim.distance_fast`` on the same two
sequences of features: the matcher's pose features as plain vectors, and (``dtw28``, a
peer that does not change with the matcher) the cos and sin of the 14 limbs' on-screen
directions. Each timing
runs in a fresh process, warm (numba compiled once before), and reports the peak
resident memory of that process. Prints medians and the ratio.

    .venv/bin/python benchmarks/match_speed.py [--repeat 3] [--small-only]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
SIZES = {"large": (54000, 9000), "small": (4200, 600)}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def clips():
    from usdsprite.core.rigs import load_joint_map
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.match.evaluation import FPS, joints15
    out = []
    for path in sorted(MOCAP.glob("*/*.bvh")):
        jmap = load_joint_map(ROOT / "samples/jointmaps/pymo_walk.json") if "pymo" in path.name else None
        out.append(joints15(read_bvh(path).resampled(FPS), jmap))
    return out


def build(n_frames: int, seed: int):
    """A sequence of ``n_frames`` made of the clips, repeated with variation."""
    from usdsprite.core.projection import OrbitCamera
    from usdsprite.match import evaluation as ev
    rng = np.random.default_rng(seed)
    parts, total, base = [], 0, clips()
    cam = OrbitCamera(image_size=(1920, 1080))
    while total < n_frames:
        pts = base[rng.integers(len(base))]
        speed = rng.uniform(0.7, 1.4)
        times = np.arange(0, (len(pts) - 1) / ev.FPS, speed / ev.FPS)
        moved = ev.other_body(ev.sample(pts, ev.FPS, times), 1 + rng.uniform(-0.1, 0.1, 15))
        px = ev.project(moved, cam, noise_px=1.0, rng=rng)
        parts.append(px)
        total += len(px)
    px = np.concatenate(parts)[:n_frames]
    return ev.sequence(px, np.arange(n_frames), (1920, 1080))


def run_one(which: str, size: str, seed: int = 0) -> dict:
    """In this process: build, warm up, time one method; report time and peak memory."""
    from usdsprite.match import MatchSettings, match
    from usdsprite.match.features import baseline_vectors, pose_features
    n_src, n_tgt = SIZES[size]
    source, target = build(n_src, seed), build(n_tgt, seed + 1)
    if which == "matcher":
        match(source.take(np.arange(300)), target.take(np.arange(50)))  # compile numba kernels
        t = time.perf_counter()
        result = match(source, target)
        elapsed = time.perf_counter() - t
        extra = {"jumps": result.stats["jumps"]}
    else:
        from dtaidistance import dtw_ndim
        if which == "dtw28":  # a fixed peer: cos and sin of the 14 limbs' on-screen directions
            s = MatchSettings(angle_weight=0.0, ratio_weight=0.0, direction_weight=1.0)
        else:  # the matcher's own features
            s = MatchSettings()
        a = np.ascontiguousarray(baseline_vectors(pose_features(target, s)))
        b = np.ascontiguousarray(baseline_vectors(pose_features(source, s)))
        dtw_ndim.distance_fast(a[:50], b[:300])
        t = time.perf_counter()
        dtw_ndim.distance_fast(a, b)
        elapsed = time.perf_counter() - t
        extra = {"dims": int(a.shape[1])}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 / 1024  # GiB (ru_maxrss in KiB)
    return {"method": which, "size": size, "seconds": elapsed, "peak_gib": peak, **extra}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--small-only", action="store_true")
    p.add_argument("--one", nargs=2, metavar=("METHOD", "SIZE"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(run_one(*args.one)))
        return
    if not MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {MOCAP}")
    sizes = ["small"] if args.small_only else ["small", "large"]
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    results = {}
    for size in sizes:
        for method in ("matcher", "dtw", "dtw28"):
            runs = []
            for _ in range(args.repeat):
                out = subprocess.run([sys.executable, __file__, "--one", method, size],
                                     capture_output=True, text=True, check=True)
                runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
            results[(size, method)] = runs
            secs = [r["seconds"] for r in runs]
            print(f"{size:5} {method:7} median {statistics.median(secs):7.3f} s  "
                  f"(runs {', '.join(f'{s:.3f}' for s in secs)})  peak {max(r['peak_gib'] for r in runs):.2f} GiB")
        m = statistics.median(r["seconds"] for r in results[(size, "matcher")])
        d = statistics.median(r["seconds"] for r in results[(size, "dtw")])
        d28 = statistics.median(r["seconds"] for r in results[(size, "dtw28")])
        n_src, n_tgt = SIZES[size]
        print(f"{size:5} {n_src} x {n_tgt}: matcher / DTW = {m / d:.2f} "
              f"(DTW on {results[(size, 'dtw')][0]['dims']} features); matcher / DTW28 = {m / d28:.2f}")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
