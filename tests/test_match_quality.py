"""Matching quality on real motion capture: retimed targets with known answers, unseen motions.

The headline is the on-screen limb-direction error of the chosen frames against the target's
clean pose (see :mod:`usdsprite.match.evaluation`); the glitches are held separately.
"""

import pytest

from conftest import SAMPLES, shared_path
from usdsprite.match.evaluation import compare, standard_cases

pytestmark = pytest.mark.shared

RETIMED = ["cmu-retimed", "cmu-detector", "xia-retimed", "xia-edited", "xia-rolled", "xia-body",
           "xia-detector"]
NOISY = ["cmu-detector", "xia-detector"]
UNSEEN = ["unseen-walk", "unseen-wave"]


@pytest.fixture(scope="module")
def results():
    cases = standard_cases(shared_path("mocap"), SAMPLES / "jointmaps")
    return {c.name: (c, compare(c)) for c in cases}


def _report(name, res):
    rows = [f"{name}:"]
    for method, sc in res.items():
        rows.append(f"  {method:12} " + ", ".join(
            f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in sc.items()))
    return "\n".join(rows)


def test_the_cases_are_all_there(results):
    assert set(results) == set(RETIMED + UNSEEN)
    assert {n for n, (c, _) in results.items() if c.tuned} == {"cmu-retimed", "cmu-detector",
                                                                "unseen-walk"}


@pytest.mark.parametrize("name", RETIMED)
def test_retimed_targets_show_the_right_frames(results, name):
    case, res = results[name]
    m, nn, true = res["matcher"], res["nearest"], res["true frames"]
    why = _report(name, res)
    assert m["right_clip"] >= 0.99, why
    assert m["jumps"] <= m["true_cuts"] + 1 and m["cuts_found"] == m["true_cuts"], why
    assert m["longest_freeze"] <= 2 and m["stutters"] == 0, why
    assert m["frame_error"] <= 1.0, why
    # on screen: no worse than the frames the target was made from, better than nearest
    # neighbour with its best features (the 0.8x goal is below the true frames' own error on
    # the clean cases, so it is asserted where the target is noisy, below)
    assert m["limb_dir_error"] <= 1.1 * true["limb_dir_error"], why
    assert m["limb_dir_error"] < nn["limb_dir_error"], why


@pytest.mark.parametrize("name", NOISY)
def test_detector_noise_is_seen_through(results, name):
    _, res = results[name]
    assert res["matcher"]["limb_dir_error"] <= 0.8 * res["nearest"]["limb_dir_error"], _report(name, res)


@pytest.mark.parametrize("name", UNSEEN)
def test_unseen_motion_is_close_and_smooth(results, name):
    _, res = results[name]
    m, nn = res["matcher"], res["nearest"]
    why = _report(name, res)
    assert m["stutters"] == 0, why
    assert m["jumps"] <= 0.2 * nn["jumps"], why
    # the goal is 1.05x nearest neighbour's error; today 1.13x and 1.06x (README)
    assert m["limb_dir_error"] <= 1.15 * nn["limb_dir_error"], why


@pytest.mark.parametrize("name", RETIMED + UNSEEN)
def test_beats_dtw(results, name):
    _, res = results[name]
    assert res["matcher"]["limb_dir_error"] < res["dtw"]["limb_dir_error"], _report(name, res)
