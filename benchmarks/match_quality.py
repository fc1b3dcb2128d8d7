"""Matching quality on real motion capture: the matcher against nearest neighbour and DTW.

Runs the cases of :func:`harness.evaluation.standard_cases` (built from
``../shared/data/mocap``) and prints, per case and method, the headline first: the mean
on-screen limb-direction error (degrees, chosen frame against the target's clean pose)
and its 90th percentile; then, for retimed cases, the share of frames from the right
source clip and the frame error; the jumps (and the true cuts), the longest freeze and the
stutters. Nearest neighbour is shown with whichever feature set does best on the case.
Cases marked * are the ones the defaults were tuned on. The last column lists the goals
the matcher misses (see ``evaluation.goals_missed``).

    .venv/bin/python benchmarks/match_quality.py
    .venv/bin/python benchmarks/match_quality.py --tune    # the grid that chose the defaults
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import markdown
import numpy as np

from usdsprite.match import MatchSettings
from harness.evaluation import (UNSEEN_JUMP_RATIO, compare, edited_cases, goals_missed, score,
                                        seeded_cases, standard_cases)

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
COLUMNS = (("limb_dir_error", "dir_err"), ("p90_error", "p90"), ("right_clip", "right_clip"),
           ("frame_error", "frame_err"), ("jumps", "jumps"), ("true_cuts", "cuts"),
           ("longest_freeze", "freeze"), ("stutters", "stutters"))


def table(cases, settings: MatchSettings, page=None) -> None:
    print(f"{'case':15} {'method':17} " + " ".join(f"{h:>10}" for _, h in COLUMNS) + "  goals")
    for case in cases:
        res = compare(case, settings)
        missed = goals_missed(case, res)
        for method, sc in res.items():
            label = method + (f" ({sc['features']})" if "features" in sc else "")
            cells = []
            for key, _ in COLUMNS:
                v = sc.get(key, "")
                cells.append(f"{v:10.3f}" if isinstance(v, float) else f"{v!s:>10}")
            note = ("missed: " + "; ".join(missed) if missed else "met") if method == "matcher" else ""
            name = case.name + ("*" if case.tuned else "")
            print(f"{name:15} {label:17} " + " ".join(cells) + f"  {note}", flush=True)
        if page is not None:
            m, nn = res["matcher"], res["nearest"]
            page.goal(f"{case.name}{'*' if case.tuned else ''}: limb-direction error, degrees "
                      f"(nearest {nn['limb_dir_error']:.3f}); jumps, stutters",
                      f"{m['limb_dir_error']:.3f}; {m['jumps']}, {m['stutters']}",
                      _goal_text(case, nn), not missed)


def _goal_text(case, nn: dict) -> str:
    from harness.evaluation import RETIMED_ERROR_RATIO, UNSEEN_ERROR_RATIO
    if case.retimed:
        return (f"<= {RETIMED_ERROR_RATIO} x nearest ({RETIMED_ERROR_RATIO * nn['limb_dir_error']:.3f}), "
                "right clip >= 99 %, jumps <= cuts + 1, freeze <= 2, no stutter")
    return (f"<= {UNSEEN_ERROR_RATIO} x nearest ({UNSEEN_ERROR_RATIO * nn['limb_dir_error']:.3f}), "
            f"jumps <= {int(UNSEEN_JUMP_RATIO * nn['jumps'])}, no stutter")


GRID = {"angle_weight": (0.0, 1.0), "direction_weight": (0.0, 1.0, 2.0, 4.0), "ratio_weight": (0.0, 0.5),
        "jump_penalty": (0.25, 0.4, 0.5, 1.0), "jump_distance_weight": (0.3, 1.0)}


def tune(cases) -> None:
    """The grid over the pose-cost weights, on the tuned cases only; the chosen row is the
    one of lowest mean error among those that keep every tuned case's glitch goals (no
    stutter; a retimed case with at most one jump more than its cuts and freezes of at most
    2 frames, an unseen case within its jump budget)."""
    tuned = [c for c in cases if c.tuned]
    print("tuning on: " + ", ".join(c.name for c in tuned))
    names = list(GRID)
    print(" ".join(f"{n:>16}" for n in names) + " " + " ".join(f"{c.name[:14]:>14}" for c in tuned)
          + "      glitches")
    from usdsprite.match import match
    # an unseen case's jump budget: the goal's share of nearest neighbour's jumps (as the table)
    budget = {c.name: UNSEEN_JUMP_RATIO * compare(c, MatchSettings())["nearest"]["jumps"]
              for c in tuned if not c.retimed}
    best = None
    for values in itertools.product(*GRID.values()):
        weights = dict(zip(names, values))
        if not any(weights[w] for w in ("angle_weight", "direction_weight", "ratio_weight")):
            continue  # no pose term left: nothing to match
        s = MatchSettings(**weights)
        errs, glitches, keeps = [], 0, True
        for c in tuned:
            sc = score(c, match(c.source, c.target, s).source_index)
            errs.append(sc["limb_dir_error"])
            glitches += sc.get("stray_jumps", sc["jumps"]) + sc["stutters"]
            keeps &= sc["stutters"] == 0 and (sc["jumps"] <= sc["true_cuts"] + 1 and sc["longest_freeze"] <= 2
                                              if c.retimed else sc["jumps"] <= budget[c.name])
        print(" ".join(f"{v:16g}" for v in values) + " " + " ".join(f"{e:14.3f}" for e in errs)
              + f" {glitches:13d}   mean {np.mean(errs):.3f}" + ("" if keeps else "   (a glitch goal missed)"),
              flush=True)
        if keeps and (best is None or np.mean(errs) < best[0]):
            best = (float(np.mean(errs)), values)
    if best is not None:
        print("chosen: " + ", ".join(f"{n} {v:g}" for n, v in zip(names, best[1]))
              + f" (mean {best[0]:.3f})")


def edits(seeds, settings: MatchSettings) -> None:
    """Per kind of edit: targets, how many have under 99 % of their frames from the right
    clip (a shot's person lost shows as a fifth or more from the wrong clip), the mean and
    worst limb-direction error."""
    from usdsprite.match.matcher import match
    rows: dict = {}
    for case in edited_cases(MOCAP, seeds):
        sc = score(case, match(case.source, case.target, settings).source_index)
        kind = case.name.split("-")[0] + (" detector" if case.name.endswith("detector") else " clean")
        rows.setdefault(kind, []).append((sc["right_clip"], sc["limb_dir_error"]))
    print(f"edited targets, seeds {seeds.start}-{seeds.stop - 1}")
    print(f"{'kind':15} {'targets':>8} {'right<99%':>10} {'mean_err':>9} {'worst_err':>9}")
    for kind, vals in rows.items():
        right, err = np.array(vals).T
        print(f"{kind:15} {len(vals):8d} {int((right < 0.99).sum()):10d} {err.mean():9.3f} {err.max():9.2f}")


def variants(seeds, settings: MatchSettings) -> None:
    """Per retimed variant: targets, and how many miss each goal the tests hold the table's
    cases to (right clip >= 99 %, jumps <= true cuts + 1, no stutter, freeze <= 2, error <=
    1.1 x the true frames'), with the mean error and the true frames' mean."""
    from usdsprite.match.matcher import match
    rows: dict = {}
    for case in seeded_cases(MOCAP, seeds):
        sc = score(case, match(case.source, case.target, settings).source_index)
        true = score(case, np.searchsorted(case.source.frames, case.true_frames))
        rows.setdefault(case.name, []).append((
            sc["right_clip"] < 0.99, sc["jumps"] > sc["true_cuts"] + 1, sc["stutters"] > 0,
            sc["longest_freeze"] > 2, sc["limb_dir_error"] > 1.1 * true["limb_dir_error"],
            sc["limb_dir_error"], true["limb_dir_error"]))
    print(f"retimed variants, seeds {seeds.start}-{seeds.stop - 1}: targets missing each goal")
    print(f"{'variant':13} {'targets':>7} {'right':>6} {'jumps':>6} {'stutter':>8} {'freeze':>7} "
          f"{'error':>6} {'mean_err':>9} {'true_err':>9}")
    for name, vals in rows.items():
        v = np.array(vals, dtype=float)
        print(f"{name:13} {len(vals):7d} " + " ".join(f"{int(v[:, i].sum()):{w}d}" for i, w in
                                                       zip(range(5), (6, 6, 8, 7, 6)))
              + f" {v[:, 5].mean():9.3f} {v[:, 6].mean():9.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tune", action="store_true", help="print the tuning grid instead")
    ap.add_argument("--edits", metavar="A-B", help="the matcher on edited targets of seeds A to B "
                    "(CMU and Xia, with and without detector noise) instead: how often an edit's "
                    "person is lost")
    ap.add_argument("--variants", metavar="A-B", help="the retimed variants (CMU and Xia) of seeds A "
                    "to B instead: how many miss each of the retimed cases' goals")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a matcher setting other than its default (e.g. --set cost_cap=0.3); "
                         "not with --tune")
    markdown.add_argument(ap, "match_quality")
    args = ap.parse_args()
    if not MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {MOCAP}")
    changes = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    settings = MatchSettings().replace(**changes)
    if changes:
        print("settings: " + ", ".join(f"{k} {v:g}" for k, v in changes.items()))
    if args.edits or args.variants:
        a, b = (int(v) for v in (args.edits or args.variants).split("-"))
        kind = "edits" if args.edits else "variants"
        if args.markdown == str(markdown.DOCS / "match_quality.md"):
            args.markdown = str(markdown.DOCS / f"match_quality_{kind}.md")
        with markdown.recording(args.markdown, f"Matching quality: {'edited targets' if args.edits else 'retimed variants'}, "
                                f"seeds {a}-{b}", __doc__):
            (edits if args.edits else variants)(range(a, b + 1), settings)
        return
    cases = standard_cases(MOCAP, ROOT / "samples" / "jointmaps")
    if args.tune:
        tune(cases)
        return
    with markdown.recording(args.markdown, "Matching quality", __doc__) as page:
        table(cases, settings, page)


if __name__ == "__main__":
    main()
