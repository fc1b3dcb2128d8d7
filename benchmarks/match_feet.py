"""Matching with the feet: walks whose feet both skeletons have, against the body alone.

Sources and targets are the shared motion capture's walks seen with their feet (the BVH
rigs' toe joints; none of them has a heel, so the heels are missing on both sides and count
for nothing): the six Xia styled walks and CMU 131_01's walk, retimed (segments at 0.6-1.5x,
another body, a camera turned and rolled a little, 1 px noise) and edited (each shot placed
elsewhere with a bystander in every other one, through OpenPose BODY_25 files with their
foot keypoints and the importer). Each target is matched twice with the default settings:
with the feet (source and target at ``body+feet``), and on the body alone (both at
``body``). The headline is what a viewer sees against the clean target: the feet's
on-screen direction error (ankle to toe, degrees) and the body's limb-direction error
(the 14 body limbs), with each match's jumps and stutters. The goals: the feet's error at
most 0.8x the body-only match's, the body's at most 1.02x. Beside them, the same errors
of the source frames each target frame was made from (``truth``): the other body and the
turned camera leave the feet that much off even when the pick is the very frame, so a
match cannot be expected to go far below it; and each match's mean distance, in source
frames, from the frame each target frame was made from (``frames off``). No setting was tuned on these
cases (``foot_weight`` is 1, a limb's own weight); the page ends with the trade a higher
``foot_weight`` makes (the feet's error down, the body's up), for the record.

    .venv/bin/python benchmarks/match_feet.py [--markdown]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


import markdown
from harness import evaluation as ev

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
FOOT_RATIO, BODY_RATIO = 0.8, 1.02
WALK_SEGMENTS = [(0, 1.0, 90, 1.3), (0, 4.0, 80, 0.7), (0, 2.5, 70, 1.1), (0, 6.0, 60, 0.8)]


def cases():
    from usdsprite.core.skeleton import HUMAN_FEET
    xia = [ev._clip(MOCAP, n, topology=HUMAN_FEET) for n in ev.XIA_CLIPS]
    cmu = [ev._clip(MOCAP, "cmu_131/131_01.bvh", topology=HUMAN_FEET)]
    return [
        ev.retimed_case("xia-walks-retimed", xia, ev.XIA_SEGMENTS, seed=2),
        ev.retimed_case("xia-walks-edited", xia, ev.XIA_SEGMENTS, seed=6, edited=True),
        ev.retimed_case("cmu-walk-retimed", cmu, WALK_SEGMENTS, seed=1),
        ev.retimed_case("cmu-walk-edited", cmu, WALK_SEGMENTS, seed=11, edited=True),
    ]


def foot_and_body_error(case, index) -> tuple[float, float]:
    """Degrees: the picks' feet (ankle to toe) and body limbs against the clean target."""
    from usdsprite.core.skeleton import HUMAN15
    from usdsprite.match.features import limb_angles, mean_gap
    topo = case.source.topology
    feet = [k for k, (a, b) in enumerate(topo.limbs.tolist()) if topo.names[b] in ("l_toe", "r_toe")]
    a = limb_angles(case.source.positions[index], topo)[:, feet]
    b = limb_angles(case.truth.positions, topo)[:, feet]
    src, truth = case.source.on(HUMAN15), case.truth.on(HUMAN15)
    body = mean_gap(limb_angles(src.positions[index], HUMAN15), limb_angles(truth.positions, HUMAN15))
    return float(mean_gap(a, b).mean()), float(body.mean())  # body: as match_quality.py scores it


def run_case(case, foot_weight: float = 1.0) -> dict:
    import numpy as np
    from usdsprite.core.skeleton import HUMAN15, level_of
    from usdsprite.match import MatchSettings
    from usdsprite.match.stats import remap_stats
    from usdsprite.match.takes import match_takes
    assert level_of(case.source.topology) == level_of(case.target.topology) == "body+feet", case.name
    out = {}
    for how, (src, tgt) in {"feet": (case.source, case.target),
                            "body": (case.source.on(HUMAN15), case.target.on(HUMAN15))}.items():
        result, _ = match_takes([("source", src)], tgt, MatchSettings(foot_weight=foot_weight))
        assert result.stats["level"] == ("body+feet" if how == "feet" else "body")
        index = result.source_index
        foot, body = foot_and_body_error(case, index)
        st = remap_stats(index, case.source.frames, 3, 10)
        off = np.abs(case.source.frames[index] - case.true_frames).mean()  # from the frame it was made from
        out[how] = {"foot": foot, "body": body, "jumps": st["jumps"], "stutters": st["stutters"],
                    "off": float(off)}
    return out


def truth_errors(case) -> tuple[float, float]:
    """The feet's and the body's errors of the source frames the target was made from."""
    import numpy as np
    return foot_and_body_error(case, np.searchsorted(case.source.frames, case.true_frames))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    markdown.add_argument(p, "match_feet")
    args = p.parse_args()
    if not MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {MOCAP}")
    with markdown.recording(args.markdown, "Matching with the feet", __doc__) as page:
        print(f"{'case':20} {'match':6} {'feet, deg':>10} {'body, deg':>10} {'jumps':>6} {'stutters':>9} "
              f"{'frames off':>11}")
        made = cases()
        for case in made:
            res = run_case(case)
            for how in ("feet", "body"):
                r = res[how]
                print(f"{case.name:20} {how:6} {r['foot']:10.2f} {r['body']:10.3f} {r['jumps']:6d} "
                      f"{r['stutters']:9d} {r['off']:11.3f}")
            t_foot, t_body = truth_errors(case)
            print(f"{case.name:20} {'truth':6} {t_foot:10.2f} {t_body:10.3f}")
            f, b = res["feet"], res["body"]
            foot_ratio, body_ratio = f["foot"] / b["foot"], f["body"] / b["body"]
            print(f"{case.name:20} feet / body-only: the feet's error {foot_ratio:.3f}, the body's "
                  f"{body_ratio:.3f}", flush=True)
            page.goal(f"{case.name}: the feet's error, with the feet / body alone (deg)",
                      f"{foot_ratio:.3f} ({f['foot']:.2f} / {b['foot']:.2f})", f"<= {FOOT_RATIO}",
                      foot_ratio <= FOOT_RATIO)
            page.goal(f"{case.name}: the feet's error of the true frames; with the feet / truth",
                      f"{t_foot:.2f} deg; {f['foot'] / t_foot:.3f}", "", None)
            page.goal(f"{case.name}: the body's error, with the feet / body alone (deg); jumps",
                      f"{body_ratio:.3f} ({f['body']:.3f} / {b['body']:.3f}); {f['jumps']} / {b['jumps']}",
                      f"<= {BODY_RATIO}", body_ratio <= BODY_RATIO)
        print("\nfoot_weight against the body alone (the feet's error ratio / the body's):")
        for weight in (1.5, 2.0, 3.0):
            parts = []
            for case in made:
                res = run_case(case, weight)
                parts.append(f"{case.name} {res['feet']['foot'] / res['body']['foot']:.3f} / "
                             f"{res['feet']['body'] / res['body']['body']:.3f}")
            print(f"  {weight:g}: " + "; ".join(parts), flush=True)


if __name__ == "__main__":
    main()
