"""Tracking accuracy on the three real treadmill clips against their OpenPose detections.

For each clip (``../shared/data/video/treadmill``): the detector's frame offset is found
(the lag at which a tracking started with no clicks agrees best), then the median and 90th
percentile of the joint distance to OpenPose are printed for

- ``flow alone``: Lucas-Kanade from the first detection's joints (``--model none``);
- ``model alone``: BlazePose full on its own crops (landmarks 33/34), from the same joints;
- ``fused``: ``usdsprite track`` defaults from the same joints, no key;
- ``fused + 1 key``: with the detection of the middle frame as a correction;
- ``no clicks``: no ``--init`` at all (the person detector starts it).

Then the feet (``--detail body+feet``) against OpenPose's heels and big toes, and the
body's figures tracked with them. Then fast motion: each clip at a half and a third of its frame rate (every 2nd or 3rd frame
from the detector's first, written as PNGs, so the detections stay the ground truth), model
alone, fused from the first frame's joints, and with no clicks.

Then the three landmark models (``--model blazepose-lite|full|heavy``), and full with one look
a frame (``--no-mirror``: the crop only, not its mirror image too): fused with no key, with
the middle key, and with no clicks, beside each one's time per crop on two threads (on the
clip's first frame, median of 20), which is what chose the default.

Clips 27 and 32 were used to choose the fusion's settings, the feet's too; clip 95 (a
person collapsing) was not looked at while choosing them.

    .venv/bin/python benchmarks/track_quality.py
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import cv2
import markdown
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "video" / "treadmill"
CLIPS = {"27": "27_Tennage_Hooligan.mp4", "32": "32_SCUBA_Diver.mp4", "95": "95_Collapsing.mp4"}


def errors(pos, det, lag, skip=()):
    e = np.concatenate([np.linalg.norm(pos[i + lag] - det.positions[i], axis=1)
                        for i in range(det.n_frames) if i + lag < len(pos) and i not in skip])
    return e[np.isfinite(e)]


def joints_file(path: Path, frame: int, pos, topology=None) -> Path:
    """A joints file of ``pos`` (the 15 joints, or ``topology``'s; a joint not detected is
    left out)."""
    from usdsprite.core.skeleton import HUMAN15
    names = (topology or HUMAN15).names
    path.write_text(json.dumps({"frame": frame, "joints": {
        n: [float(x), float(y)] for n, (x, y) in zip(names, pos) if np.isfinite(x)}}))
    return path


def model_alone(video: Path, start: int, joints, level: str = "body") -> np.ndarray:
    from usdsprite.track.landmarks import LandmarkModel, crop_from_joints
    model = LandmarkModel("full", 2, level=level)
    cap = cv2.VideoCapture(str(video))
    images = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        images.append(img)
    out = np.full((len(images), len(joints), 2), np.nan)
    out[start] = joints
    for order in (range(start + 1, len(images)), range(start - 1, -1, -1)):
        crop = crop_from_joints(joints[:15])
        for i in order:
            r = model(images[i], crop)
            out[i], crop = r.joints, r.crop
    return out


def every_nth(video: Path, lag: int, step: int, folder: Path) -> str:
    """Decoded frames ``lag``, ``lag + step``, ... as ``folder/f.####.png`` (the pattern)."""
    folder.mkdir(parents=True, exist_ok=True)
    cap = cv2.VideoCapture(str(video))
    i = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        if i >= lag and (i - lag) % step == 0:
            cv2.imwrite(str(folder / f"f.{(i - lag) // step:04d}.png"), img)
        i += 1
    return str(folder / "f.####.png")


def detections(clip: str):
    from usdsprite.core.skeleton import HUMAN15
    from usdsprite.importers import import_openpose
    # the body's 15 joints, which the tracker tracks (OpenPose's feet are left out)
    return import_openpose(DATA / f"openpose_json_{clip}", fps=23.976, image_size=(720, 720)).on(HUMAN15)


def fast_motion(tmp: Path, lags: dict) -> None:
    from usdsprite.track import track_footage
    print(f"\n{'clip':5} {'fps':>5}  " + "  ".join(f"{m:>16}" for m in ("model alone", "fused", "no clicks")))
    for clip, name in CLIPS.items():
        det = detections(clip)
        for step in (2, 3):
            pattern = every_nth(DATA / name, lags[clip], step, tmp / f"{clip}-{step}")
            truth = det.positions[::step]
            n = min(len(truth), len(list((tmp / f"{clip}-{step}").glob("*.png"))))
            init = joints_file(tmp / "init.json", 0, truth[0])
            alone = model_alone(Path(pattern.replace("####", "%04d")), 0, truth[0])  # OpenCV's spelling

            def err(pos):
                e = np.linalg.norm(pos[1:n] - truth[1:n], axis=2)
                return e[np.isfinite(e)]
            runs = [err(alone), err(track_footage(pattern, init, fps=23.976 / step).sequence.positions),
                    err(track_footage(pattern, None, fps=23.976 / step).sequence.positions)]
            print(f"{clip:5} {23.976 / step:5.1f}  " + "  ".join(
                f"{np.median(e):7.1f} / {np.percentile(e, 90):5.1f}" for e in runs), flush=True)


def feet(tmp: Path, lags: dict, page) -> None:
    """The feet: ``--detail body+feet`` from the first detection's joints, its heels and big
    toes where OpenPose found them (no key), against OpenPose's heels and big toes; the
    model alone at that level beside it; and the body's joints of that run against the
    body-only run's."""
    from usdsprite.core.skeleton import HUMAN15, human_topology
    from usdsprite.importers import import_openpose
    from usdsprite.track import TrackSettings, track_footage
    level = human_topology("body+feet")
    parts = {"heels": ("r_heel", "l_heel"), "big toes": ("r_toe", "l_toe")}
    print("\nfeet (--detail body+feet, no key): heels and big toes, pooled and per joint, "
          "median / p90 px; the body's figures at both levels")
    print(f"{'clip':5} {'':11}  {'model alone':>16}  {'fused':>16}  " + "  ".join(
        f"{n:>16}" for n in ("r_heel", "l_heel", "r_toe", "l_toe")))
    for clip, name in CLIPS.items():
        video, lag = DATA / name, lags[clip]
        det = import_openpose(DATA / f"openpose_json_{clip}", fps=23.976,
                              image_size=(720, 720)).on(level)
        init = joints_file(tmp / "init.json", lag, det.positions[0], level)
        fused = track_footage(video, init, settings=TrackSettings(detail="body+feet")).sequence.positions
        alone = model_alone(video, lag, det.positions[0], "body+feet")

        def err(pos, names):
            j = [level.index(n) for n in names]
            e = np.concatenate([np.linalg.norm(pos[i + lag, j] - det.positions[i, j], axis=1)
                                for i in range(1, det.n_frames) if i + lag < len(pos)])
            return e[np.isfinite(e)]
        fmt = lambda e: f"{np.median(e):7.1f} / {np.percentile(e, 90):5.1f}"  # noqa: E731
        for part, names in parts.items():
            print(f"{clip:5} {part:11}  {fmt(err(alone, names)):>16}  {fmt(err(fused, names)):>16}  "
                  + "  ".join(f"{fmt(err(fused, (n,))):>16}" if n in names else f"{'':16}"
                              for n in ("r_heel", "l_heel", "r_toe", "l_toe")), flush=True)
            e = err(fused, names)
            page.goal(f"clip {clip}, {part} (body+feet, no key): median / p90, px",
                      f"{np.median(e):.1f} / {np.percentile(e, 90):.1f}", "median <= 8, p90 <= 20",
                      bool(np.median(e) <= 8 and np.percentile(e, 90) <= 20))
        body = det.on(HUMAN15)
        alone_body = errors(track_footage(video, init).sequence.positions, body, lag, {0})
        with_feet = errors(fused[:, :15], body, lag, {0})
        moved = max(abs(np.median(alone_body) - np.median(with_feet)),
                    abs(np.percentile(alone_body, 90) - np.percentile(with_feet, 90)))
        print(f"{clip:5} {'body':11}  {'':16}  {fmt(with_feet):>16}  (tracked alone: {fmt(alone_body)})")
        page.goal(f"clip {clip}, body joints tracked with the feet: change of median / p90, px",
                  f"{moved:.2f}", "<= 0.1", bool(moved <= 0.1))


def start_and_key(tmp: Path, det, lag: int) -> tuple[Path, int, Path]:
    """The first detection's joints as INIT, and the middle key: the first frame from 45 on
    with every joint detected (its index among the detections, and its joints file)."""
    init = joints_file(tmp / "init.json", lag, det.positions[0])
    mid = next(i for i in range(45 - lag, det.n_frames) if not det.missing[i].any())
    return init, mid, joints_file(tmp / "key.json", mid + lag, det.positions[mid])


def crop_time(name: str, mirror: bool, video: Path, joints: np.ndarray) -> float:
    """Milliseconds per crop (and its mirror image, with ``mirror``) of landmark model ``name``
    on two threads, on the first frame of ``video`` around ``joints`` (median of 20)."""
    import time

    from usdsprite.track.landmarks import LandmarkModel, crop_from_joints
    _, image = cv2.VideoCapture(str(video)).read()
    crop = crop_from_joints(joints)
    model = LandmarkModel(name, threads=2, mirror=mirror)
    model(image, crop)
    times = []
    for _ in range(20):
        t = time.perf_counter()
        model(image, crop)
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


def models(tmp: Path, lags: dict) -> None:
    from usdsprite.track import TrackSettings, track_footage
    print(f"\n{'model':6} {'looks':5} {'clip':4}  " + "  ".join(
        f"{m:>16}" for m in ("fused", "fused + 1 key", "no clicks")) + "  ms/crop")
    for name, mirror in (("lite", True), ("full", True), ("heavy", True), ("full", False)):
        settings = TrackSettings(model=f"blazepose-{name}", mirror=mirror)
        for clip, video in CLIPS.items():
            det = detections(clip)
            ms = crop_time(name, mirror, DATA / video, det.positions[0])
            lag = lags[clip]
            init, mid, key = start_and_key(tmp, det, lag)
            runs = [
                errors(track_footage(DATA / video, init, settings=settings).sequence.positions,
                       det, lag, {0}),
                errors(track_footage(DATA / video, init, keys=[(None, key)], settings=settings)
                       .sequence.positions, det, lag, {0, mid}),
                errors(track_footage(DATA / video, None, settings=settings).sequence.positions, det, lag),
            ]
            print(f"{name:6} {2 if mirror else 1:5d} {clip:4}  " + "  ".join(
                f"{np.median(e):7.1f} / {np.percentile(e, 90):5.1f}" for e in runs) + f"  {ms:7.1f}",
                flush=True)


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    markdown.add_argument(ap, "track_quality")
    args = ap.parse_args()
    if not DATA.exists():
        sys.exit(f"needs the shared treadmill clips at {DATA}")
    with markdown.recording(args.markdown, "Tracking accuracy", __doc__) as page:
        _run(page)


def _run(page) -> None:
    from usdsprite.track import TrackSettings, track_footage
    print(f"{'clip':5} {'lag':>3}  " + "  ".join(f"{m:>16}" for m in
          ("flow alone", "model alone", "fused", "fused + 1 key", "no clicks")))
    print(f"{'':10}" + "  ".join(f"{'median / p90':>16}" for _ in range(5)))
    lags = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for clip, name in CLIPS.items():
            video = DATA / name
            det = detections(clip)
            auto = track_footage(video, None).sequence.positions
            lag = lags[clip] = min(range(16), key=lambda k: np.median(errors(auto, det, k)))
            init, mid, key = start_and_key(tmp, det, lag)
            runs = [
                errors(track_footage(video, init, settings=TrackSettings(model="none"))
                       .sequence.positions, det, lag, {0}),
                errors(model_alone(video, lag, det.positions[0]), det, lag, {0}),
                errors(track_footage(video, init).sequence.positions, det, lag, {0}),
                errors(track_footage(video, init, keys=[(None, key)]).sequence.positions, det, lag,
                       {0, mid}),
                errors(auto, det, lag),
            ]
            print(f"{clip:5} {lag:3d}  " + "  ".join(
                f"{np.median(e):7.1f} / {np.percentile(e, 90):5.1f}" for e in runs), flush=True)
            for label, e, med_goal in (("fused, no key", runs[2], 8), ("fused + 1 key", runs[3], 6),
                                       ("no clicks", runs[4], 8)):
                p90 = None if med_goal == 6 else 20
                page.goal(f"clip {clip}, {label}: median / p90, px",
                          f"{np.median(e):.1f} / {np.percentile(e, 90):.1f}",
                          f"median <= {med_goal}" + (f", p90 <= {p90}" if p90 else ""),
                          bool(np.median(e) <= med_goal and (p90 is None or np.percentile(e, 90) <= p90)))
        feet(tmp, lags, page)
        fast_motion(tmp, lags)
        models(tmp, lags)


if __name__ == "__main__":
    main()
