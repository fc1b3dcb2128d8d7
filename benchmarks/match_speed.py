"""Matcher speed as a user meets it: ``usdsprite match`` from the shell, against dtaidistance's C DTW.

Sources and targets are built from the shared motion capture (``../shared/data/mocap``),
every clip repeated with variation (another body, speed and noise each time), and written
as skeleton stages (``.usda``, as ``usdsprite import`` writes them). The headline is the
command line as a fresh process, timed from the shell's side::

    usdsprite match --source source.usda --target target.usda -o remap.usda --json remap.json

start-up, reading both stages, matching and writing both remaps included, with the peak
resident memory of that process. Beside it: ``match()`` alone in a warm process (and how
long its refinement pass took against the global pass), and, as peers, dtaidistance's
``dtw_ndim.distance_fast`` on the same two sequences read from the same stages, once on
the cos and sin of the 14 limbs' on-screen directions (``dtw28``, a peer that does not
change with the matcher) and once on the matcher's own features (``dtw``), each timed warm
in a fresh process. Cases: small (4,200 x 600), large (54,000 x 9,000: a 30-minute source,
a 5-minute target), huge (216,000 x 9,000: a 2-hour source), a 240-frame source against
5,000 / 20,000 / 100,000 target frames (the search should grow linearly in target x source),
and library: the large source cut into ten take stages of 5,400 frames (each numbered from
0), given as ten ``--source`` options against the same target, timed alternately with the
large source as one stage, at least 7 pairs (the goal: ten takes cost no more than 1.05x one
source, the median of the pairs' ratios).

The machine's load average is printed before and after. A run waits (``--wait`` seconds)
for the 1-minute load to fall to ``--max-load`` (0.5) and, if it does not, is marked
LOADED: its figures are not comparable with a quiet machine's (``quiet.py``). Medians of ``--repeat`` (5).

    .venv/bin/python benchmarks/match_speed.py [--repeat 5] [--cases small,large,huge,scaling,library]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import markdown
import quiet
from usdsprite.process import tune_for_command

tune_for_command(keep_memory=False)  # before numpy, as the command line's process is tuned
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
CLI = [str(Path(sys.executable).parent / "usdsprite")]
SIZES = {"small": (4200, 600), "large": (54000, 9000), "huge": (216000, 9000),
         "t5k": (240, 5000), "t20k": (240, 20000), "t100k": (240, 100000), "library": (54000, 9000)}
CASES = {"small": ["small"], "large": ["large"], "huge": ["huge"], "scaling": ["t5k", "t20k", "t100k"],
         "library": ["library"]}
TAKES = 10  #: the library case's takes, each a tenth of the large source
PEERS = {"large": ("dtw28", "dtw"), "small": ("dtw28", "dtw")}  # DTW on the others: not a goal


def clips():
    from usdsprite.core.rigs import load_joint_map
    from usdsprite.formats.bvh import read_bvh
    from harness.evaluation import FPS
    from usdsprite.core.rigs import joints15
    out = []
    for path in sorted(MOCAP.glob("*/*.bvh")):
        jmap = load_joint_map(ROOT / "samples/jointmaps/pymo_walk.json") if "pymo" in path.name else None
        out.append(joints15(read_bvh(path).resampled(FPS), jmap))
    return out


def build(n_frames: int, seed: int):
    """A sequence of ``n_frames`` made of the clips, repeated with variation."""
    from usdsprite.core.projection import OrbitCamera
    from harness import evaluation as ev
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


def write_stages(size: str, folder: Path) -> tuple[Path, Path]:
    """The case's two skeleton stages (made once per size, in ``folder``)."""
    from usdsprite.formats.usdskel import write_skeleton_stage
    n_src, n_tgt = SIZES[size]
    if size == "library":  # the large case's stages, and its source cut into takes
        src, tgt = write_stages("large", folder)
        from usdsprite.formats.usdskel import read_skeleton_stage
        seq = None
        takes = [folder / f"library-take{k + 1:02d}.usda" for k in range(TAKES)]
        for k, path in enumerate(takes):
            if not path.exists():
                seq = seq or read_skeleton_stage(src)[0]
                n = n_src // TAKES
                part = seq.take(np.arange(k * n, (k + 1) * n))
                write_skeleton_stage(dataclasses.replace(part, frames=np.arange(n)), path)
        return takes, tgt
    src, tgt = folder / f"{size}-source.usda", folder / f"{size}-target.usda"
    seed = 0 if n_src > 1000 else 7  # the short source: one take of the clips
    for path, n, s in ((src, n_src, seed), (tgt, n_tgt, seed + 1)):
        if not path.exists():
            write_skeleton_stage(build(n, s), path)
    return src, tgt


def run_cli(size: str, src: Path, tgt: Path, folder: Path) -> dict:
    # a child's own peak: RUSAGE_CHILDREN is the largest child so far, so time each in a
    # throwaway parent that runs just that child
    code = ("import json, resource, subprocess, sys, time; t = time.perf_counter(); "
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "e = time.perf_counter() - t; "
            "print(json.dumps({'rc': p.returncode, 'err': p.stderr[-2000:], 'seconds': e, "
            "'peak_gib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1048576}))")
    sources = [a for s in (src if isinstance(src, list) else [src]) for a in ("--source", str(s))]
    cmd = [sys.executable, "-c", code, *CLI, "match", *sources, "--target", str(tgt),
           "-o", str(folder / f"{size}-remap.usda"), "--json", str(folder / f"{size}-remap.json"),
           "--max-reuse", "1000"]
    out = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    if out["rc"] != 0:
        sys.exit(f"usdsprite match failed on {size}: {out['err'].strip()}")
    return {"seconds": out["seconds"], "peak_gib": out["peak_gib"]}


def run_one(which: str, src: str, tgt: str) -> dict:
    """In this process: read the stages, warm up, time one method; time and peak memory."""
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.match import MatchSettings, dp, match
    from usdsprite.match.features import baseline_vectors, pose_features
    source, _ = read_skeleton_stage(src)
    target, _ = read_skeleton_stage(tgt)
    settings = MatchSettings(max_reuse=1000)
    if which == "matcher":
        match(source.take(np.arange(300)), target.take(np.arange(50)), settings)  # compile
        passes = []
        plain = dp.viterbi

        def timed(*a, **k):
            t0 = time.perf_counter()
            out = plain(*a, **k)
            passes.append(time.perf_counter() - t0)
            return out
        sys.modules["usdsprite.match.matcher"].viterbi = timed  # the name match() calls
        t = time.perf_counter()
        result = match(source, target, settings)
        elapsed = time.perf_counter() - t
        extra = {"jumps": result.stats["jumps"], "global_s": passes[0],
                 "refine_s": passes[1] if len(passes) > 1 else 0.0}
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
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 / 1024  # GiB (KiB)
    return {"seconds": elapsed, "peak_gib": peak, **extra}


def in_child(which: str, src: Path, tgt: Path) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", which, str(src), str(tgt)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def line(name: str, method: str, runs: list[dict]) -> str:
    secs = [r["seconds"] for r in runs]
    return (f"{name:6} {method:9} median {statistics.median(secs):7.3f} s  (runs "
            f"{', '.join(f'{s:.2f}' for s in secs)})  peak {max(r['peak_gib'] for r in runs):.2f} GiB")


def _library(args, page, folder: Path, takes: list, tgt: Path) -> None:
    """Ten takes against one source of their total length, alternated run by run: the goal's
    figure is the median of the pairs' ratios (a pair's two runs meet the same host)."""
    one, _ = write_stages("large", folder)
    runs = {"one": [], "takes": []}
    for _ in range(max(args.repeat, 7)):
        runs["one"].append(run_cli("library-one", one, tgt, folder))
        runs["takes"].append(run_cli("library-takes", takes, tgt, folder))
    print(line("large", "1 stage", runs["one"]), flush=True)
    print(line("library", f"{len(takes)} takes", runs["takes"]), flush=True)
    pairs = [b["seconds"] / a["seconds"] for a, b in zip(runs["one"], runs["takes"])]
    ratio = statistics.median(pairs)
    print(f"library: {len(takes)} takes of {SIZES['library'][0] // len(takes):,} frames / one source of "
          f"{SIZES['library'][0]:,} frames (CLI, 9,000 target frames), the median ratio of {len(pairs)} "
          f"pairs run back to back = {ratio:.3f} (pairs {', '.join(f'{r:.2f}' for r in pairs)})")
    page.goal(f"{len(takes)} takes of 5,400 x 9,000: time / one 54,000-frame source's", f"{ratio:.3f}",
              "<= 1.05", ratio <= 1.05)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--cases", default="small,large,huge,scaling,library",
                   help="comma-separated: small, large, huge, scaling, library (default: all)")
    quiet.add_arguments(p)
    markdown.add_argument(p, "match_speed")
    p.add_argument("--one", nargs=3, metavar=("METHOD", "SOURCE", "TARGET"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(run_one(*args.one)))
        return
    if not MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {MOCAP}")
    with markdown.recording(args.markdown, "Matching speed", __doc__) as page:
        _run(args, page)


def _run(args, page) -> None:
    sizes = [s for c in args.cases.split(",") for s in CASES[c.strip()]]
    peaks = {}
    with tempfile.TemporaryDirectory(prefix="match-speed-") as tmp:
        folder = Path(tmp)
        stages = {size: write_stages(size, folder) for size in sizes}
        print(f"machine: {markdown.cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
              + quiet.before(args))
        run_cli("small", *stages.get("small", next(iter(stages.values()))), folder)  # numba's cache
        medians = {}
        for size in sizes:
            src, tgt = stages[size]
            name = f"{size}"
            if size == "library":
                _library(args, page, folder, src, tgt)
                continue
            cli = [run_cli(size, src, tgt, folder) for _ in range(args.repeat)]
            print(line(name, "CLI", cli), flush=True)
            medians[(size, "cli")] = statistics.median(r["seconds"] for r in cli)
            peaks[size] = max(r["peak_gib"] for r in cli)
            if size in ("large", "small"):
                inproc = [in_child("matcher", src, tgt) for _ in range(args.repeat)]
                print(line(name, "match()", inproc) + f"  (global pass {statistics.median(r['global_s'] for r in inproc):.2f} s, "
                      f"refinement {statistics.median(r['refine_s'] for r in inproc):.2f} s)", flush=True)
                medians[(size, "inproc")] = statistics.median(r["seconds"] for r in inproc)
            for peer in PEERS.get(size, ()):
                runs = [in_child(peer, src, tgt) for _ in range(args.repeat)]
                print(line(name, peer, runs) + f"  ({runs[0]['dims']} features)", flush=True)
                medians[(size, peer)] = statistics.median(r["seconds"] for r in runs)
            n_src, n_tgt = SIZES[size]
            if (size, "dtw28") in medians:
                c, d28, d = medians[(size, "cli")], medians[(size, "dtw28")], medians[(size, "dtw")]
                i = medians[(size, "inproc")]
                print(f"{name:6} {n_src} x {n_tgt}: CLI / DTW28 = {c / d28:.2f}, CLI / DTW = {c / d:.2f}; "
                      f"match() / DTW28 = {i / d28:.2f}, match() / DTW = {i / d:.2f}", flush=True)
                if size == "large":
                    page.goal("54,000 x 9,000: the match command / dtaidistance DTW (28 features)",
                              f"{c / d28:.2f}", "<= 0.5", c / d28 <= 0.5)
            if size == "large":
                page.goal("54,000 x 9,000: peak memory, GiB", f"{peaks[size]:.2f}", "<= 1.5", peaks[size] <= 1.5)
            if size == "small":
                page.goal("4,200 x 600: the match command, s", f"{medians[(size, 'cli')]:.2f}", "< 2",
                          medians[(size, "cli")] < 2)
        if ("huge", "cli") in medians and ("large", "cli") in medians:
            ratio = medians[("huge", "cli")] / medians[("large", "cli")]
            print(f"huge / large (CLI, 4x the source) = {ratio:.2f}")
            page.goal("216,000 x 9,000: time / 54,000 x 9,000's", f"{ratio:.2f}", "<= 4.5", ratio <= 4.5)
            page.goal("216,000 x 9,000: peak memory, GiB", f"{peaks['huge']:.2f}", "<= 4", peaks["huge"] <= 4)
        if ("t5k", "cli") in medians:
            base = medians[("t5k", "cli")]
            print("240-frame source, CLI time per 5,000 target frames: " + ", ".join(
                f"{SIZES[s][1]:,}: {medians[(s, 'cli')] / (SIZES[s][1] / 5000):.2f} s"
                for s in ("t5k", "t20k", "t100k")) + f" (5,000: {base:.2f} s in all)")
            big = medians[("t100k", "cli")]
            page.goal("240 x 100,000: the match command, s", f"{big:.2f}", "< 10", big < 10)
    print(quiet.after())


if __name__ == "__main__":
    main()
