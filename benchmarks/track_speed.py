"""Tracking speed against plain decoding of the same 1080p H.264 video, in one run.

Decodes ``../shared/data/video/two_people/demo_skeleton.mp4`` (1920x1080 H.264)
with OpenCV and nothing else, then runs ``usdsprite.track.track_footage`` on it
(decode, grey, pyramidal Lucas-Kanade forward and back for 15 joints placed on
strong corners inside a person-sized box at the centre of the first frame). Each is repeated; medians and the ratio of
rates are printed. Goal: tracking at >= 50 % of the decode rate.

    .venv/bin/python benchmarks/track_speed.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parent.parent
VIDEO = ROOT.parent / "shared" / "data" / "video" / "two_people" / "demo_skeleton.mp4"


def decode_only(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n


def init_file(path: Path, folder: Path) -> Path:
    from usdsprite.core.skeleton import HUMAN15
    cap = cv2.VideoCapture(str(path))
    ok, img = cap.read()
    cap.release()
    # 15 "joints": strong corners inside a person-sized box (500 x 900) at the frame's centre
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    mask = grey * 0
    mask[90:990, 710:1210] = 255
    corners = cv2.goodFeaturesToTrack(grey, 15, 0.01, 40, mask=mask)
    pts = corners.reshape(-1, 2)
    out = folder / "init.json"
    out.write_text(json.dumps({"frame": 0, "joints": {n: [float(x), float(y)]
                                                    for n, (x, y) in zip(HUMAN15.names, pts)}}))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    if not VIDEO.exists():
        sys.exit(f"needs the shared video at {VIDEO}")
    from usdsprite.track import track_footage
    with tempfile.TemporaryDirectory() as tmp:
        init = init_file(VIDEO, Path(tmp))
        n = decode_only(VIDEO)
        track_footage(VIDEO, init)  # warm up
        dec, trk = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            decode_only(VIDEO)
            dec.append(n / (time.perf_counter() - t))
            t = time.perf_counter()
            track_footage(VIDEO, init)
            trk.append(n / (time.perf_counter() - t))
    d, k = statistics.median(dec), statistics.median(trk)
    print(f"video: {VIDEO.name}, {n} frames 1920x1080 H.264, 15 joints")
    print(f"decode only   median {d:6.1f} frames/s  (runs {', '.join(f'{x:.1f}' for x in dec)})")
    print(f"track         median {k:6.1f} frames/s  (runs {', '.join(f'{x:.1f}' for x in trk)})")
    print(f"track / decode = {k / d:.2f}")


if __name__ == "__main__":
    main()
