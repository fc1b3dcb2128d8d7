"""What any path could reach on the unseen-motion cases within the goal's jump budget.

An exact search over states (source frame, repeats so far <= 2, jumps used <= budget): a
path may play on by 1-3 frames within a clip (as the matcher's ``max_skip``), repeat a frame
at most twice running (``max_freeze``), or jump anywhere but back by 1-10 frames (a stutter,
which the goal forbids), using one jump of the budget (0.2 x nearest neighbour's jumps, the
goal's). Holds and skips cost nothing, so this is a floor for any matcher with those limits.
It minimises a per-frame price, then reports the path's on-screen limb-direction error
against the clean pose (the table's headline), its jumps and stutters:

- ``2-2cos, target``: the matcher's own kind of on-screen term (directions only), against
  the noisy target the matcher sees;
- ``angle, target``: the absolute angle the headline measures, against that target;
- ``angle, clean``: the absolute angle against the clean pose (what an oracle could do).

Then, for the matcher's kind of price, the floor with fewer jumps allowed: how many jumps a
path needs to meet the goal at all. Last, on the retimed cases, the least error any choice of
source frames has (each target frame's best frame against the clean pose, no limits) beside
the error goal (0.8 x nearest neighbour's): where the first is higher, no matcher can meet it.

    .venv/bin/python benchmarks/match_bound.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import markdown
import numpy as np
from numba import njit

from usdsprite.match import MatchSettings
from harness.evaluation import (RETIMED_ERROR_RATIO, UNSEEN_ERROR_RATIO, UNSEEN_JUMP_RATIO,
                                        compare, least_error, score, standard_cases)
from usdsprite.match.features import limb_angles

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT.parent / "shared" / "data" / "mocap"


@njit(cache=True)
def best_path(price, frames, max_skip, budget, max_freeze, window):
    """The path of least total ``price`` (T, S) with at most ``budget`` jumps, none of them
    back by 1..``window`` source frames."""
    n_t, n_s = price.shape
    n_h = max_freeze + 1
    big = 1e30
    v = np.full((budget + 1, n_h, n_s), big)
    v[0, 0] = price[0]
    back = np.zeros((n_t, budget + 1, n_h, n_s, 3), np.int32)  # (j, h, s) before
    vm = np.empty(n_s)
    hm = np.zeros(n_s, np.int64)
    for t in range(1, n_t):
        new = np.full((budget + 1, n_h, n_s), big)
        for j in range(budget + 1):
            order = np.zeros(0, np.int64)
            if j > 0:  # where a jump leaves: the states with one jump fewer, best first
                for s in range(n_s):
                    vm[s], hm[s] = big, 0
                    for h in range(n_h):
                        if v[j - 1, h, s] < vm[s]:
                            vm[s], hm[s] = v[j - 1, h, s], h
                order = np.argsort(vm)
            for s in range(n_s):
                best, bj, bh, bs = big, 0, 0, 0
                for sp in order:  # the best departure that is not s nor a stutter into s
                    if vm[sp] >= big:
                        break
                    d = frames[sp] - frames[s]
                    if sp != s and not 0 < d <= window:
                        best, bj, bh, bs = vm[sp], j - 1, hm[sp], sp
                        break
                for k in range(1, max_skip + 1):
                    if s - k >= 0 and frames[s] - frames[s - k] == k:
                        for h in range(n_h):
                            if v[j, h, s - k] < best:
                                best, bj, bh, bs = v[j, h, s - k], j, h, s - k
                new[j, 0, s] = best + price[t, s]
                back[t, j, 0, s, 0], back[t, j, 0, s, 1], back[t, j, 0, s, 2] = bj, bh, bs
                for h in range(1, n_h):
                    new[j, h, s] = v[j, h - 1, s] + price[t, s]
                    back[t, j, h, s, 0], back[t, j, h, s, 1], back[t, j, h, s, 2] = j, h - 1, s
        v = new
    m, cj, ch, cs = big, 0, 0, 0
    for j in range(budget + 1):
        for h in range(n_h):
            for s in range(n_s):
                if v[j, h, s] < m:
                    m, cj, ch, cs = v[j, h, s], j, h, s
    path = np.empty(n_t, np.int64)
    for t in range(n_t - 1, -1, -1):
        path[t] = cs
        if t > 0:
            cj, ch, cs = back[t, cj, ch, cs, 0], back[t, cj, ch, cs, 1], back[t, cj, ch, cs, 2]
    return path


def prices(source, seen, kind: str) -> np.ndarray:
    """``(T, S)``: the mean over limbs of the price between each seen frame and source frame."""
    da = limb_angles(source.positions, source.topology)
    db = limb_angles(seen.positions, seen.topology)
    d = np.abs((db[:, None, :] - da[None, :, :] + np.pi) % (2 * np.pi) - np.pi)
    ok = np.isfinite(d)
    term = d if kind == "angle" else 2 - 2 * np.cos(d)
    return np.where(ok, term, 0).sum(-1) / np.maximum(ok.sum(-1), 1)


def main() -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    markdown.add_argument(ap, "match_bound")
    args = ap.parse_args()
    if not MOCAP.is_dir():
        sys.exit(f"needs the shared motion capture in {MOCAP}")
    with markdown.recording(args.markdown, "What any matcher could reach", __doc__) as page:
        return _tables(page)


def _tables(page) -> int:
    settings = MatchSettings()
    cases = [c for c in standard_cases(MOCAP, ROOT / "samples" / "jointmaps") if not c.retimed]
    print(f"{'case':14} {'price':17} {'dir_err':>8} {'jumps':>6} {'stutters':>8}  goal")
    floors = {}  # per case: the matcher's kind of price, the source's frames, the jump budget
    for case in cases:
        frames = case.source.frames.astype(np.int64)
        res = compare(case, settings)
        nn, m = res["nearest"], res["matcher"]
        budget = int(UNSEEN_JUMP_RATIO * nn["jumps"])
        goal = f"<= {UNSEEN_ERROR_RATIO * nn['limb_dir_error']:.2f} with <= {budget} jumps, no stutter"
        print(f"{case.name:14} {'(matcher)':17} {m['limb_dir_error']:8.3f} {m['jumps']:6d} "
              f"{m['stutters']:8d}  {goal}")
        for kind, seen, name in (("2-2cos", case.target, "target"), ("angle", case.target, "target"),
                                 ("angle", case.truth, "clean")):
            price = prices(case.source, seen, kind)
            if kind == "2-2cos":
                floors[case.name] = price, frames, budget
            path = best_path(price, frames, settings.max_skip, budget, settings.max_freeze,
                             settings.stutter_window)
            sc = score(case, path)
            print(f"{case.name:14} {kind + ', ' + name:17} {sc['limb_dir_error']:8.3f} "
                  f"{sc['jumps']:6d} {sc['stutters']:8d}")
    print("\nfloor by jumps allowed (2-2cos, target):")
    for case in cases:
        price, frames, most = floors[case.name]
        row = []
        for budget in range(2, most + 1, 2):
            path = best_path(price, frames, settings.max_skip, budget, settings.max_freeze,
                             settings.stutter_window)
            row.append(f"{budget}: {score(case, path)['limb_dir_error']:.3f}")
        print(f"{case.name:14} " + ", ".join(row))
    print(f"\nretimed cases: the least error of any choice of frames (each target frame's best "
          f"against the clean pose)\n{'case':14} {'any frames':>10} {'nearest':>8} {'goal':>6} "
          f"{'matcher':>8} {'true':>6}")
    for case in standard_cases(MOCAP, ROOT / "samples" / "jointmaps"):
        if case.retimed:
            res = compare(case, settings)
            nn = res["nearest"]["limb_dir_error"]
            floor = least_error(case)
            print(f"{case.name:14} {floor:10.3f} {nn:8.3f} {RETIMED_ERROR_RATIO * nn:6.3f} "
                  f"{res['matcher']['limb_dir_error']:8.3f} {res['true frames']['limb_dir_error']:6.3f}")
            page.goal(f"{case.name}: least error of any choice of frames, degrees", f"{floor:.3f}",
                      f"error goal {RETIMED_ERROR_RATIO * nn:.3f} ({RETIMED_ERROR_RATIO} x nearest): "
                      + ("reachable" if floor <= RETIMED_ERROR_RATIO * nn else "below any path"), None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
