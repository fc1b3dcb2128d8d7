"""Tracking speed as a user meets it: ``usdsprite track`` from the shell against plain decoding.

Builds a 1080p H.264 clip of about 600 frames (the count is printed) from
``../shared/data/video/two_people/demo_skeleton.mp4`` (its 72 frames played forward and back,
looped; encoded once with Debian's ``ffmpeg``, libx264), then times, each as a fresh process so start-up is included:

- ``decode``: Python with OpenCV merely decoding every frame (the peer);
- ``track (flow)``: ``usdsprite track VIDEO --init INIT -o OUT --model none`` (15 joints
  placed on strong corners inside a person-sized box at the centre of the first frame);
- ``track (model)``: ``usdsprite track VIDEO -o OUT`` with the default landmark model
  (BlazePose full) and no ``--init``: the person detector finds the person;
- ``track (feet)``: the same with ``--detail body+feet`` (the heels and big toes tracked
  too), its time beside the default's (no goal of its own);
- with ``--all-models``, ``track (lite)`` and ``track (heavy)`` too (``--model blazepose-lite``,
  ``--model blazepose-heavy``), and ``track (no mirror)`` (the full model with ``--no-mirror``:
  one look a frame, not two), to weigh their speed against their accuracy
  (``track_quality.py``).

Medians of ``--repeat`` runs and the load average before and after are printed, after
waiting for a quiet machine (see ``quiet.py``: a run that starts loaded is marked LOADED);
goals: the flow at >= 0.5 of the decode rate, the model at >= 25 frames/s.

With ``--memory``, the peak resident memory of ``usdsprite track`` (the process's own
``ru_maxrss``) as the footage grows: the clip looped to 1,000 and 20,000 frames of 1080p
(stream copies, no re-encode) tracked by the flow, 1,000 and 5,000 by the default model, and
1,000 frames scaled to 4K by both; goals: at most 1.5 GiB at 1080p, the longer clip within
10 % of the shorter, at most 3 GiB at 4K.

    .venv/bin/python benchmarks/track_speed.py [--repeat 5] [--memory]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import markdown
import quiet

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT.parent / "shared" / "data" / "video" / "two_people" / "demo_skeleton.mp4"
CLI = Path(sys.executable).with_name("usdsprite")
DECODE = ("import sys, cv2\n"
          "cap = cv2.VideoCapture(sys.argv[1])\n"
          "while cap.read()[0]:\n"
          "    pass\n")


def long_clip(folder: Path) -> Path:
    """About 600 frames of 1920x1080 H.264: the clip forward and back, looped."""
    if shutil.which("ffmpeg") is None:
        sys.exit("needs Debian's ffmpeg (apt-get install ffmpeg) to encode the long clip")
    from harness.clips import forward_and_back
    return forward_and_back(SOURCE, folder / "long.mp4", period=144, loops=3)


def frame_count(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def init_file(path: Path, folder: Path) -> Path:
    from usdsprite.core.skeleton import HUMAN15
    cap = cv2.VideoCapture(str(path))
    ok, img = cap.read()
    cap.release()
    # 15 "joints": strong corners inside a person-sized box (500 x 900 of 1080p) at the centre
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    mask = grey * 0
    k = grey.shape[0] / 1080
    mask[int(90 * k):int(990 * k), int(710 * k):int(1210 * k)] = 255
    corners = cv2.goodFeaturesToTrack(grey, 15, 0.01, 40, mask=mask)
    pts = corners.reshape(-1, 2)
    out = folder / f"init_{grey.shape[0]}.json"
    out.write_text(json.dumps({"frame": 0, "joints": {n: [float(x), float(y)]
                                                    for n, (x, y) in zip(HUMAN15.names, pts)}}))
    return out


def timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--all-models", action="store_true", help="time lite, heavy and no mirror too")
    p.add_argument("--memory", action="store_true", help="peak memory as the footage grows, and at 4K")
    p.add_argument("--against", metavar="CHECKOUT", help="another checkout of usdsprite (the code "
                   "before a change): its track against this one's, alternated, on the same clip")
    quiet.add_arguments(p)
    markdown.add_argument(p, "track_speed")
    args = p.parse_args()
    if not SOURCE.exists():
        sys.exit(f"needs the shared video at {SOURCE}")
    with markdown.recording(args.markdown, "Tracking speed", __doc__) as page:
        _run(args, page)


def _run(args, page) -> None:
    print(quiet.before(args))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = long_clip(tmp)
        n = frame_count(video)
        init = init_file(video, tmp)

        def track(out: str, *flags: str) -> list[str]:
            return [str(CLI), "-q", "track", str(video), "-o", str(tmp / out), *flags]

        runs = {
            "decode": [sys.executable, "-c", DECODE, str(video)],
            "track (flow)": track("flow.usda", "--init", str(init), "--model", "none"),
            "track (model)": track("model.usda"),
            "track (feet)": track("feet.usda", "--detail", "body+feet"),
        }
        if args.all_models:
            for name in ("lite", "heavy"):
                runs[f"track ({name})"] = track(f"{name}.usda", "--model", f"blazepose-{name}")
            runs["track (no mirror)"] = track("one.usda", "--no-mirror")
        for cmd in runs.values():  # warm: numba caches, file cache
            timed(cmd)
        rates = {name: [] for name in runs}
        for _ in range(args.repeat):
            for name, cmd in runs.items():
                rates[name].append(n / timed(cmd))
    print(f"video: {n} frames 1920x1080 H.264 (from {SOURCE.name}), each run a fresh process")
    med = {}
    for name, r in rates.items():
        med[name] = statistics.median(r)
        print(f"{name:17} median {med[name]:6.1f} frames/s  (runs {', '.join(f'{x:.1f}' for x in r)})")
    print(f"track (flow) / decode = {med['track (flow)'] / med['decode']:.2f}  (goal >= 0.5)")
    print(f"track (model) = {med['track (model)']:.1f} frames/s  (goal >= 25)")
    feet = med["track (model)"] / med["track (feet)"]
    print(f"track (feet): time / track (model)'s = {feet:.3f}")
    print(quiet.after())
    flow = med["track (flow)"] / med["decode"]
    page.goal("track, flow alone / plain decoding", f"{flow:.2f}", ">= 0.5", flow >= 0.5)
    page.goal("track, the default model, frames/s", f"{med['track (model)']:.1f}", ">= 25",
              med["track (model)"] >= 25)
    page.goal("track with the feet (--detail body+feet): time / the default's", f"{feet:.3f}", "", None)
    if args.memory:
        _memory(page)
    if args.against:
        _against(args, page)


def _against(args, page) -> None:
    """This checkout's ``track`` against another's, run alternately (each a fresh process,
    the other checkout's package first on the path): the median of each, and their ratio."""
    import os
    env = {**os.environ, "PYTHONPATH": str(Path(args.against).resolve())}
    rev = subprocess.run(["git", "-C", args.against, "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip() or Path(args.against).name
    entry = [sys.executable, "-c", "import sys; from usdsprite.cli import main; sys.exit(main(sys.argv[1:]))"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = long_clip(tmp)
        init = init_file(video, tmp)
        n = frame_count(video)
        for kind, flags in (("flow", ["--init", str(init), "--model", "none"]), ("model", [])):
            cmd = [*entry, "-q", "track", str(video), "-o", str(tmp / "o.usda"), *flags]
            times = {"this": [], "before": []}
            for _ in range(args.repeat):
                for who in ("before", "this"):
                    t = time.perf_counter()
                    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   env=env if who == "before" else None)
                    times[who].append(time.perf_counter() - t)
            a, b = statistics.median(times["this"]), statistics.median(times["before"])
            print(f"track ({kind}): this checkout {n / a:.1f} frames/s, {rev} {n / b:.1f} frames/s "
                  f"(medians of {args.repeat}, alternated): time ratio {a / b:.3f}")
            page.goal(f"track ({kind}), {n} frames: time / the code at {rev}'s", f"{a / b:.3f}",
                      "<= 1.1", a / b <= 1.1)


PEAK = ("import resource, subprocess, sys\n"
        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n")


def peak_gib(cmd: list[str]) -> float:
    """The peak resident memory of ``cmd`` (a process of its own), GiB."""
    out = subprocess.run([sys.executable, "-c", PEAK, *cmd], check=True, capture_output=True, text=True)
    return int(out.stdout.split()[-1]) / (1 << 20)  # ru_maxrss is KiB on Linux


def _looped(video: Path, frames: int, folder: Path) -> Path:
    out = folder / f"loop{frames}.mp4"
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-stream_loop", "-1", "-i", str(video), "-c", "copy",
                    "-frames:v", str(frames), str(out)], check=True)
    return out


def _memory(page) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = long_clip(tmp)
        k4 = tmp / "k4.mp4"
        subprocess.run(["ffmpeg", "-v", "error", "-y", "-stream_loop", "-1", "-i", str(video), "-vf",
                        "scale=3840:2160", "-c:v", "libx264", "-preset", "ultrafast", "-crf", "20",
                        "-frames:v", "1000", str(k4)], check=True)
        clips = {1000: _looped(video, 1000, tmp), 5000: _looped(video, 5000, tmp),
                 20000: _looped(video, 20000, tmp)}
        init = init_file(video, tmp)
        init4 = init_file(k4, tmp)
        peaks = {}
        for name, clip, flags in (
                ("1080p, 1,000 frames, flow", clips[1000], ["--init", str(init), "--model", "none"]),
                ("1080p, 20,000 frames, flow", clips[20000], ["--init", str(init), "--model", "none"]),
                ("1080p, 1,000 frames, model", clips[1000], []),
                ("1080p, 5,000 frames, model", clips[5000], []),
                ("4K, 1,000 frames, flow", k4, ["--init", str(init4), "--model", "none"]),
                ("4K, 1,000 frames, model", k4, [])):
            t = time.perf_counter()
            peaks[name] = peak_gib([str(CLI), "-q", "track", str(clip), "-o", str(tmp / "m.usda"), *flags])
            print(f"peak memory, {name:28} {peaks[name]:5.2f} GiB  ({time.perf_counter() - t:.0f} s)")
    print(quiet.after())
    hd = max(v for k, v in peaks.items() if k.startswith("1080p"))
    page.goal("track, 1080p: peak memory, GiB (the most of the four runs)", f"{hd:.2f}", "<= 1.5", hd <= 1.5)
    for kind, short, long in (("flow", 1000, 20000), ("model", 1000, 5000)):
        a, b = peaks[f"1080p, {short:,} frames, {kind}"], peaks[f"1080p, {long:,} frames, {kind}"]
        page.goal(f"track ({kind}), 1080p: peak memory at {long:,} frames / at {short:,}", f"{b / a:.3f}",
                  "<= 1.1", b / a <= 1.1)
    k = max(v for name, v in peaks.items() if name.startswith("4K"))
    page.goal("track, 4K: peak memory, GiB (flow and model)", f"{k:.2f}", "<= 3", k <= 3)


if __name__ == "__main__":
    main()
