"""Matching quality on real motion capture: retimed targets with known answers, unseen motions."""

import pytest

from conftest import SAMPLES, shared_path
from usdsprite.match.evaluation import compare, standard_cases

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def results():
    cases = standard_cases(shared_path("mocap"), SAMPLES / "jointmaps")
    return {c.name: (c, compare(c)) for c in cases}


def _report(name, res):
    rows = [f"{name}:"]
    for method, sc in res.items():
        rows.append(f"  {method:8} " + ", ".join(
            f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in sc.items()))
    return "\n".join(rows)


@pytest.mark.parametrize("name", ["cmu-retimed", "xia-retimed"])
def test_retimed_targets(results, name):
    case, res = results[name]
    m = res["matcher"]
    print(_report(name, res))
    assert m["right_clip"] >= 0.99, _report(name, res)
    assert m["stutters"] == 0
    assert m["longest_freeze"] <= 1  # the slowest segment plays at 0.6x: one repeat at most
    assert m["cuts_found"] == m["true_cuts"] and m["stray_jumps"] == 0  # every jump at a true cut
    assert m["frame_error"] <= 1.5


@pytest.mark.parametrize("name", ["cmu-retimed", "xia-retimed", "unseen-walk", "unseen-wave"])
def test_beats_nearest_neighbour_and_dtw(results, name):
    _, res = results[name]
    print(_report(name, res))
    assert res["matcher"]["score"] < res["nearest"]["score"], _report(name, res)
    assert res["matcher"]["score"] < res["dtw"]["score"], _report(name, res)


@pytest.mark.parametrize("name", ["unseen-walk", "unseen-wave"])
def test_unseen_motion_is_close_and_smooth(results, name):
    case, res = results[name]
    m, nn = res["matcher"], res["nearest"]
    seconds = case.target.n_frames / 30
    assert m["limb_angle_error"] <= 1.25 * nn["limb_angle_error"]  # close to the best pose per frame
    assert (m["jumps"] + m["stutters"]) / seconds <= 1.5  # few discontinuities a second
    assert m["jumps"] + m["stutters"] < (nn["jumps"] + nn["stutters"]) / 5
