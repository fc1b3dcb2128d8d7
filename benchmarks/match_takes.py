"""Matching across takes of real footage: the three treadmill clips, each tracked with no clicks, as takes.

The targets are clips' OpenPose detections (``../shared/data/video/treadmill``), imported as
``usdsprite import keypoints`` does; the headline is what the user sees: the mean on-screen
limb-angle error of the picks against the target (degrees), beside the jumps and stutters.

- **unseen**: take 27 against clip 32's detections (another person's walk: no frame of take
  27 is the target's pose). The peer is per-frame nearest neighbour by the matcher's pose
  cost on clip 27's own detections (a detector's clean skeletons, frame by frame, jumps
  free): the goal is at most 1.1x its error with at most 7 jumps and no stutter. Beside it,
  the floor: each target frame's least-error frame of the take, picked with the answer in
  hand.
- **unseen, library**: takes 27 and 95 against the same target: a library beside take 27 must
  not make it worse (the same goal met, the error no higher than take 27's alone; the jumps
  are printed beside it).
- **own take in a library**: all three takes against clip 32's detections: the picks come from
  take 32, the filmed frame (at the detector's offset of 4) within one frame, as often as
  with take 32 alone.

The matches are ``match_takes`` (what ``usdsprite match --source A --source B`` runs) with the
default settings; the tracking is ``track_footage`` with no clicks.

    .venv/bin/python benchmarks/match_takes.py [--markdown]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import markdown
import numpy as np
import quiet

ROOT = Path(__file__).resolve().parent.parent
TREADMILL = ROOT.parent / "shared" / "data" / "video" / "treadmill"
CLIPS = {"27": ("27_Tennage_Hooligan.mp4", 3), "32": ("32_SCUBA_Diver.mp4", 4),
         "95": ("95_Collapsing.mp4", 9)}


def detections(clip: str):
    from usdsprite.core.skeleton import HUMAN15
    from usdsprite.importers import import_openpose
    # the body the tracked takes have (OpenPose's feet are left out, as the match leaves them)
    return import_openpose(TREADMILL / f"openpose_json_{clip}", fps=23.976, image_size=(720, 720)).on(HUMAN15)


def score(lib, picks, target) -> dict:
    """Error (degrees), jumps and stutters of ``picks`` (positions in ``lib.sequence``)."""
    from usdsprite.match.features import mean_gap
    from usdsprite.match.features import limb_angles
    from usdsprite.match.stats import remap_stats
    seq = lib.sequence
    err = mean_gap(limb_angles(seq.positions[picks], seq.topology),
                    limb_angles(target.positions, target.topology))
    return {"error": float(np.mean(err)), **remap_stats(picks, lib.sequence.frames, 3, 10)}


def run(takes: dict, names: list[str], target) -> tuple[dict, object, np.ndarray]:
    from usdsprite.match import MatchSettings
    from usdsprite.match.takes import match_takes
    result, lib = match_takes([(n, takes[n]) for n in names], target, MatchSettings())
    return score(lib, result.source_index, target), lib, result


def _row(name: str, s: dict) -> str:
    return f"{name:34} error {s['error']:6.2f} deg  jumps {s['jumps']:3d}  stutters {s['stutters']:2d}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quiet.add_arguments(p)
    markdown.add_argument(p, "match_takes")
    args = p.parse_args()
    if not TREADMILL.exists():
        sys.exit(f"needs the shared treadmill clips at {TREADMILL}")
    with markdown.recording(args.markdown, "Matching across takes of real footage", __doc__) as page:
        _run(args, page)


def _run(args, page) -> None:
    from harness.baselines import nearest_neighbour, pose_costs
    from usdsprite.match.takes import library
    from usdsprite.track import track_footage
    print(f"machine: {markdown.cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          + quiet.before(args))
    takes = {c: track_footage(TREADMILL / video, None).sequence for c, (video, _) in CLIPS.items()}
    target = detections("32")

    # unseen: take 27 against clip 32's detections, and nearest neighbour on 27's detections
    alone, _, _ = run(takes, ["27"], target)
    det27 = library([("27", detections("27"))], 13)
    nn = score(det27, nearest_neighbour(pose_costs(det27.sequence, target)), target)
    from usdsprite.match.features import mean_gap
    from usdsprite.match.features import limb_angles
    gaps = mean_gap(limb_angles(takes["27"].positions, takes["27"].topology)[None],
                     limb_angles(target.positions, target.topology)[:, None])
    floor = score(library([("27", takes["27"])], 13), np.argmin(gaps, axis=1), target)
    print(_row("take 27 -> clip 32's detections", alone))
    print(_row("nearest neighbour, 27's detections", nn))
    print(_row("floor: least error, take 27", floor))
    ratio = alone["error"] / nn["error"]
    print(f"take 27 / nearest neighbour: error {ratio:.3f}x, jumps {alone['jumps']} against {nn['jumps']}")
    page.goal("take 27 -> clip 32's detections: error / nearest neighbour's (27's detections)",
              f"{ratio:.2f} ({alone['error']:.2f} / {nn['error']:.2f} deg)", "<= 1.1", ratio <= 1.1)
    page.goal("take 27 -> clip 32's detections: error / the floor's (least error per frame, jumps free)",
              f"{alone['error'] / floor['error']:.2f} ({floor['error']:.2f} deg, {floor['jumps']} jumps)",
              "(no goal)", None)
    page.goal("take 27 -> clip 32's detections: jumps, stutters", f"{alone['jumps']}, {alone['stutters']}",
              "<= 7, 0", alone["jumps"] <= 7 and alone["stutters"] == 0)

    # a library beside take 27
    both, lib, result = run(takes, ["27", "95"], target)
    used = {n: int((result.source_takes == k).sum()) for k, n in enumerate(lib.names)}
    print(_row("takes 27 + 95 -> clip 32's", both) + f"  (frames from {used})")
    page.goal("takes 27 + 95 -> clip 32's detections: error / nearest neighbour's, jumps, stutters "
              f"(take 27 alone: {alone['error']:.2f} deg, {alone['jumps']} jumps)",
              f"{both['error'] / nn['error']:.2f} ({both['error']:.2f} deg), {both['jumps']}, {both['stutters']}",
              f"<= 1.1, <= 7, 0; error <= {alone['error']:.2f}",
              both["error"] / nn["error"] <= 1.1 and both["jumps"] <= 7 and both["stutters"] == 0
              and both["error"] <= alone["error"] + 1e-9)

    # the target's own take among three
    lag = CLIPS["32"][1]
    for names in (["32"], ["27", "32", "95"]):
        s, lib, result = run(takes, names, target)
        own = result.source_takes == names.index("32")
        off = np.abs(result.source_frames - np.minimum(target.frames + lag, 89))
        close = float(np.mean(own & (off <= 1)))
        print(_row(f"takes {' + '.join(names)} -> clip 32's", s)
              + f"  from take 32: {int(own.sum())} of {len(own)}, within a frame of the filmed one: "
              f"{100 * close:.0f} %")
        if len(names) == 1:
            alone32 = close
        else:
            page.goal("takes 27 + 32 + 95 -> clip 32's detections: frames from take 32 within a frame "
                      "of the filmed one, against take 32 alone", f"{100 * close:.0f} % ({100 * alone32:.0f} %)",
                      "no fewer", close >= alone32)
    print(quiet.after())


if __name__ == "__main__":
    main()
