"""The matcher's parts on constructed ground truth: features, cost, graph, the DP against brute force."""

import itertools
import sys

import numpy as np
import pytest

from usdsprite.core.skeleton import HUMAN15, SkeletonSequence, Topology
from usdsprite.errors import MatchError
from usdsprite.match import MatchSettings, match
from usdsprite.match import dp
from usdsprite.match import movements
from usdsprite.match.dp import path_cost, reference_path, viterbi
from usdsprite.match.features import cost_matrix, cost_reference, limb_pairs, pose_features
from usdsprite.match.graph import build_graph
from usdsprite.match.stats import remap_stats


def random_poses(n, seed=0, missing=0.0, topo=HUMAN15):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(100, 600, (n, topo.n_joints, 2))
    pos[rng.uniform(size=pos.shape[:2]) < missing] = np.nan
    return SkeletonSequence(topo, np.arange(n), pos, np.ones(pos.shape[:2]), np.ones(pos.shape[:2], bool),
                            30, (800, 800))


def walking(n, seed=0, phase=0.0, speed=1.0):
    """A smooth periodic 2D pose sequence (a stick figure swinging its limbs)."""
    rng = np.random.default_rng(seed)
    t = phase + speed * np.arange(n) / 10.0
    base = np.array([[0, -60], [0, -40], [-15, -40], [-20, -20], [-22, 0], [15, -40], [20, -20],
                     [22, 0], [0, 0], [-10, 0], [-10, 30], [-10, 60], [10, 0], [10, 30], [10, 60]], float)
    pos = np.repeat(base[None], n, axis=0) * 3 + 400
    waves = np.stack([np.sin(t), np.cos(1.7 * t + 0.3), np.sin(0.37 * t + 1.0)], axis=1) * 25
    for j, (wx, wy) in {4: (0, 1), 7: (1, 2), 11: (2, 0), 14: (0, 2), 3: (1, 0), 6: (2, 1),
                        10: (1, 1), 13: (2, 2), 0: (0, 1)}.items():
        pos[:, j, 0] += waves[:, wx]
        pos[:, j, 1] += 0.5 * waves[:, wy]
    pos += rng.normal(0, 0.05, pos.shape)
    return SkeletonSequence(HUMAN15, np.arange(n), pos, np.ones((n, 15)), np.ones((n, 15), bool), 30, (800, 800))


def test_compact_embedding_gives_the_same_cost():
    from usdsprite.match.features import cost_block, embed
    s = MatchSettings(ratio_weight=0.5, angle_weight=1.0)
    a, b = pose_features(random_poses(6, 1), s), pose_features(random_poses(8, 2), s)
    full = cost_block(embed(a, "left"), embed(b, "right"), a.constant)
    compact = cost_block(embed(a, "left", True), embed(b, "right", True), a.constant)
    assert embed(a, "left", True).shape[1] == 3 * 17 + 2 * 14 + 2  # pairs: 3 values, limbs: 2
    no_ratio = pose_features(random_poses(6, 1), MatchSettings(ratio_weight=0.0, angle_weight=1.0))
    assert embed(no_ratio, "left", True).shape[1] == 2 * 17 + 2 * 14 + 2
    directions = pose_features(random_poses(6, 1), MatchSettings())  # the defaults: limbs alone
    assert embed(directions, "left", True).shape[1] == 2 * 14 + 2
    np.testing.assert_allclose(compact, full, atol=2e-5)


def test_human_skeleton_has_17_adjacent_pairs():
    pairs = limb_pairs(HUMAN15)
    assert len(pairs) == 17
    assert (pairs[:, 0] == HUMAN15.index("neck")).sum() == 6  # four limbs meet at the neck


@pytest.mark.parametrize("missing", [0.0, 0.15])
@pytest.mark.parametrize("ratio", [0.0, 0.5])
def test_fast_cost_equals_the_reference(missing, ratio):
    s = MatchSettings(ratio_weight=ratio)
    a, b = pose_features(random_poses(7, 1, missing), s), pose_features(random_poses(9, 2, missing), s)
    np.testing.assert_allclose(cost_matrix(a, b, s), cost_reference(a, b, s), atol=2e-5)


def _moved(seq, degrees, scale=0.4):
    angle = np.radians(degrees)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return SkeletonSequence(HUMAN15, seq.frames, (seq.positions - 300) @ rot.T * scale + 250,
                            seq.confidence, seq.visible, 30, (800, 800))


def test_cost_ignores_position_and_scale():
    s = MatchSettings()
    seq = random_poses(5, 3)
    c = cost_matrix(pose_features(seq, s), pose_features(_moved(seq, 0), s), s)
    assert np.diag(c).max() < 1e-5
    off = c + np.eye(5) * 10
    assert off.min() > 0.05


def test_directions_see_roll_and_the_roll_estimate_takes_it_off():
    seq = random_poses(5, 3)
    rolled = _moved(seq, 8)
    s = MatchSettings(angle_weight=1.0)
    c = cost_matrix(pose_features(seq, s), pose_features(rolled, s))
    assert np.diag(c).min() > 0.01  # the sprite is shown as filmed: a rolled pose differs
    relative_only = s.replace(direction_weight=0.0)
    c0 = cost_matrix(pose_features(seq, relative_only), pose_features(rolled, relative_only))
    assert np.diag(c0).max() < 1e-5  # the paper's terms ignore the roll
    back = cost_matrix(pose_features(seq, s), pose_features(rolled, s, roll=np.radians(8)))
    assert np.diag(back).max() < 1e-5


@pytest.mark.parametrize("degrees", [-9.0, -3.0, 0.0, 6.0])
def test_roll_estimate_recovers_a_camera_roll(degrees):
    from usdsprite.match.features import estimate_roll
    src = walking(200, 1)
    tgt = _moved(walking(90, 2, phase=3.0, speed=1.3), degrees, 0.7)
    roll = estimate_roll(src, tgt, MatchSettings())
    assert abs(np.degrees(roll) - degrees) < 0.5
    # beyond max_roll the estimate is clipped; with max_roll 0 there is none
    assert np.degrees(estimate_roll(src, tgt, MatchSettings(max_roll=2.0))) == pytest.approx(
        np.clip(degrees, -2, 2), abs=0.5)
    assert estimate_roll(src, tgt, MatchSettings(max_roll=0.0)) == 0.0


def test_another_body_matches_as_well_as_the_same_body():
    """Limbs +-20 % longer shift every log ratio by a constant; the median takes it out."""
    s = MatchSettings(ratio_weight=0.5)
    src = walking(120, 4)
    rng = np.random.default_rng(9)
    scales = 1 + rng.uniform(-0.2, 0.2, 15)
    pos = src.positions.copy()
    for j, p in enumerate(HUMAN15.parents):  # parents come first: rebuild from the root
        if p >= 0:
            pos[:, j] = pos[:, p] + (src.positions[:, j] - src.positions[:, p]) * scales[j]
    other = SkeletonSequence(HUMAN15, src.frames, pos, src.confidence, src.visible, 30, (800, 800))
    same = cost_matrix(pose_features(src, s), pose_features(src, s))
    body = cost_matrix(pose_features(other, s), pose_features(src, s))
    assert (np.argmin(body, axis=1) == np.arange(120)).mean() >= 0.95
    assert np.diag(body).mean() < 1e-4 and np.diag(same).max() < 1e-5
    r = match(src, other, s)
    np.testing.assert_array_equal(r.source_index, np.arange(120))


def test_missing_target_joint_does_not_change_the_ranking():
    s = MatchSettings(angle_weight=1.0)
    src = pose_features(random_poses(20, 4), s)
    tgt_seq = random_poses(1, 5)
    pos = tgt_seq.positions.copy()
    pos[0, HUMAN15.index("l_wrist")] = np.nan
    tgt_missing = SkeletonSequence(HUMAN15, [0], pos, np.ones((1, 15)), np.ones((1, 15), bool), 30, (800, 800))
    full = cost_reference(pose_features(tgt_seq, s), src, s)[0]
    part = cost_reference(pose_features(tgt_missing, s), src, s)[0]
    # the missing joint's two pairs become the same constant for every source frame
    t = pose_features(tgt_missing, s)
    # only the l_elbow pair (l_shoulder, l_wrist) and the forearm's direction are lost
    assert (~t.mask[0]).sum() == 2
    assert np.isfinite(part).all()
    assert np.corrcoef(full, part)[0, 1] > 0.9


def test_joint_weights_match_only_the_upper_body():
    legs = ("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle")
    s = MatchSettings(joint_weights=tuple((j, 0.0) for j in legs))
    a = random_poses(3, 6)
    pos = a.positions.copy()
    pos[:, [HUMAN15.index(j) for j in legs]] += np.random.default_rng(0).normal(0, 80, (3, 6, 2))
    b = SkeletonSequence(HUMAN15, a.frames, pos, a.confidence, a.visible, 30, (800, 800))
    c = cost_matrix(pose_features(a, s), pose_features(b, s), s)
    assert np.diag(c).max() < 1e-5
    assert cost_matrix(pose_features(a, MatchSettings()), pose_features(b, MatchSettings()),
                       MatchSettings()).diagonal().min() > 0.01


def _setup(n_src=6, n_tgt=4, seed=0, **kw):
    kw.setdefault("jump_candidates", 3)
    s = MatchSettings(movement_min_length=2, **kw)
    src = random_poses(n_src, seed)
    tgt = random_poses(n_tgt, seed + 50)
    sf, tf = pose_features(src, s), pose_features(tgt, s)
    graph = build_graph(src.frames, sf, s)
    costs = cost_matrix(tf, sf, s).astype(np.float64)
    return s, src, tgt, graph, costs


def _fast(costs, graph, s):
    return viterbi([(0, costs.astype(np.float32))], len(costs), graph, s)


# the default moves (no graph jumps, max_skip 3, max_freeze 2), graph jumps, other limits
KERNELS = [dict(jump_candidates=0, max_freeze=2), dict(jump_candidates=3, max_freeze=2),
           dict(jump_candidates=0, max_freeze=3, max_skip=2),
           dict(jump_candidates=3, max_freeze=2, cost_cap=0.3, cost_cap_slope=0.1)]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("seed", range(4))
def test_dp_is_optimal_against_brute_force(seed, kernel):
    s, _, _, graph, costs = _setup(6, 4, seed, hold_penalty=0.1, freeze_penalty=0.2,
                                   jump_penalty=0.3, **kernel)
    costs = costs.astype(np.float32).astype(np.float64)
    brute = min((path_cost(p, costs, graph, s), p) for p in itertools.product(range(6), repeat=4))
    path, total = _fast(costs, graph, s)
    assert total == pytest.approx(brute[0], rel=1e-5)
    assert path_cost(path, costs, graph, s) == pytest.approx(total, rel=1e-5)
    ref_path, ref_total = reference_path(costs, graph, s)
    assert ref_total == pytest.approx(total, rel=1e-5)
    assert list(path) == ref_path


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("seed", range(3))
def test_fast_and_reference_dp_agree_on_larger_inputs(seed, kernel):
    s, _, _, graph, costs = _setup(40, 25, seed + 10, **kernel)
    costs = costs.astype(np.float32).astype(np.float64)
    path, total = _fast(costs, graph, s)
    ref_path, ref_total = reference_path(costs, graph, s)
    assert list(path) == ref_path and total == pytest.approx(ref_total, rel=1e-5)


@pytest.mark.parametrize("prices", [dict(hold_penalty=0.1, jump_penalty=0.2),
                                    dict(hold_penalty=3.0, jump_penalty=0.01)])  # cuts to the best
@pytest.mark.parametrize("kernel", KERNELS)
def test_rows_split_for_threads_give_the_same_optimum(kernel, prices, monkeypatch):
    """Long rows are split in chunks for the threads (the row's two best states then looked
    up across chunks): with 5-state chunks a 60-frame source runs that way, exactly."""
    s, _, _, graph, costs = _setup(60, 30, 7, **prices, **kernel)
    costs = costs.astype(np.float32).astype(np.float64)
    ref_path, ref_total = reference_path(costs, graph, s)
    for chunk in (5, 7, 2048):
        monkeypatch.setattr(dp, "CHUNK", chunk)
        path, total = _fast(costs, graph, s)
        assert list(path) == ref_path and total == pytest.approx(ref_total, rel=1e-5), chunk


@pytest.mark.parametrize("prices", [dict(hold_penalty=0.1, jump_penalty=0.2),
                                    dict(hold_penalty=3.0, jump_penalty=0.01)])  # cuts everywhere
@pytest.mark.parametrize("chunk", [5, 2048])
@pytest.mark.parametrize("seed", range(3))
def test_the_search_caps_costs_as_capping_them_first_does(seed, chunk, prices, monkeypatch):
    """The cap is applied a chunk of a row at a time inside the search, and a row's capped
    costs serve the next row's cuts when that row covered its states: with ranges that
    shrink, grow and pin, rows in several blocks and rows split in chunks, the same path and
    total as the search given the costs capped beforehand."""
    s, _, _, graph, costs = _setup(40, 30, seed + 20, cost_cap=0.3, cost_cap_slope=0.1, **prices)
    costs = costs.astype(np.float32)
    rng = np.random.default_rng(seed)
    lo = rng.integers(0, 15, 30)
    hi = np.minimum(lo + rng.integers(0, 25, 30), 39)
    lo[[4, 17]] = hi[[4, 17]]  # pins
    monkeypatch.setattr(dp, "CHUNK", chunk)

    def blocks(c):
        return [(t0, c[t0:t0 + 7]) for t0 in range(0, 30, 7)]
    inside = viterbi(blocks(costs), 30, graph, s, lo, hi)
    first = viterbi(blocks(dp.capped(costs, s)), 30, graph, s.replace(cost_cap=0.0), lo, hi)
    assert list(inside[0]) == list(first[0]) and inside[1] == first[1]
    assert not np.array_equal(dp.capped(costs, s), costs)  # the cap does cut costs here


@pytest.mark.parametrize("kernel", KERNELS)
def test_backpointers_take_half_a_byte_when_the_codes_fit(kernel, monkeypatch):
    """The default moves (3 advances and the cut, 3 repeat counts: 12 codes) are stored two a
    byte, exactly; with the graph's jumps there are more than 16 codes and a byte each. An
    odd row length and chunk edges inside a row are on the way."""
    s, _, _, graph, costs = _setup(61, 30, 3, hold_penalty=0.1, jump_penalty=0.2, **kernel)
    costs = costs.astype(np.float32).astype(np.float64)
    sizes, real = [], dp.tables.table
    monkeypatch.setattr(dp.tables, "table", lambda n, dtype: sizes.append(n) or real(n, dtype))
    ref_path, ref_total = reference_path(costs, graph, s)
    for chunk in (5, 7, 2048):
        monkeypatch.setattr(dp, "CHUNK", chunk)
        path, total = _fast(costs, graph, s)
        assert list(path) == ref_path and total == pytest.approx(ref_total, rel=1e-5), chunk
    n_codes = (s.max_freeze + 1) * (s.max_skip + 1 + int(np.diff(graph.in_ptr).max()))
    assert (n_codes <= 16) == (s.jump_candidates == 0)
    assert sizes == [30 * (31 if n_codes <= 16 else 61)] * 3


@pytest.mark.parametrize("cap", [0.0, 0.3])
def test_a_capped_cost_keeps_one_spoiled_frame_from_paying_for_two_jumps(cap):
    """Target frame t is source frame t (cost 1 off the diagonal), except that frame 5 is
    spoiled (cost 3 against every source frame) and source frame 19 happens to fit it:
    uncapped, the search jumps there and back (2.2 against 3); with the cap the spoiled frame
    costs 0.57 against every frame, and it plays on (the two jumps would cost 1.28)."""
    s, _, _, graph, _ = _setup(20, 10, 0, jump_candidates=0, jump_penalty=0.5,
                               jump_distance_weight=0.3, cost_cap=cap)
    costs = np.ones((10, 20))
    costs[np.arange(10), np.arange(10)] = 0.0
    costs[5], costs[5, 19] = 3.0, 0.0  # 19 -> 6 goes back 13 frames: a loop, not a stutter
    path, total = _fast(costs, graph, s)
    ref_path, ref_total = reference_path(costs, graph, s)
    assert list(path) == ref_path and total == pytest.approx(ref_total, rel=1e-5)
    assert path_cost(path, costs, graph, s) == pytest.approx(total, rel=1e-5)
    assert list(path) == (list(range(10)) if cap else [0, 1, 2, 3, 4, 19, 6, 7, 8, 9])


@pytest.mark.parametrize("penalty", [0.0, 2.0])
@pytest.mark.parametrize("chunk", [3, 2048])
def test_a_cut_back_by_a_few_frames_costs_the_stutter_penalty(penalty, chunk, monkeypatch):
    """Target frame t fits source frame 10 + t (cost 0, else 1), but frame 4 fits 12 (a
    detector's noisy frame; 14 and 15 cost 1.5 there): without the penalty the search cuts back
    from 13 to 12 and advances by 3 (0.4 + 0.3 + 0.02); with it, that cut costs 2 more and
    it holds 13 instead (1.005 + 0.01). The departures near the row's best state are priced one by
    one: with 3-state chunks they lie in several chunks. The same path and total as the
    plain reference either way."""
    monkeypatch.setattr(dp, "CHUNK", chunk)
    s, _, _, graph, _ = _setup(30, 10, 0, jump_candidates=0, stutter_penalty=penalty)
    costs = np.ones((10, 30))
    costs[np.arange(10), 10 + np.arange(10)] = 0.0
    costs[4, 14:16], costs[4, 12] = 1.5, 0.0
    path, total = _fast(costs, graph, s)
    ref_path, ref_total = reference_path(costs, graph, s)
    assert list(path) == ref_path and total == pytest.approx(ref_total, rel=1e-5)
    assert path_cost(path, costs, graph, s) == pytest.approx(total, rel=1e-5)
    stutters = remap_stats(np.asarray(path), np.arange(30), s.max_skip, s.stutter_window)["stutters"]
    assert stutters == (0 if penalty else 1), path
    assert list(path) == ([10, 11, 12, 13, 13] if penalty else [10, 11, 12, 13, 12]) + list(range(15, 20))


def _rotating_limbs(n, sigma, seed=0):
    """Every limb of the walking figure turned by a slow rotation, then each limb's direction
    by Gaussian noise of ``sigma`` radians a frame: joints placed from the hip along the tree."""
    rng = np.random.default_rng(seed)
    base = walking(n, seed)
    topo = base.topology
    pos = base.positions.copy()
    for parent, child in topo.limbs:  # parents come before children in HUMAN15's limbs
        d = base.positions[:, child] - base.positions[:, parent]
        turn = 0.02 * np.arange(n) + rng.normal(0, sigma, n) if sigma else 0.02 * np.arange(n)
        c, s_ = np.cos(turn), np.sin(turn)
        pos[:, child] = pos[:, parent] + np.stack([c * d[:, 0] - s_ * d[:, 1], s_ * d[:, 0] + c * d[:, 1]], 1)
    return SkeletonSequence(topo, base.frames, pos, base.confidence, base.visible, 30, (800, 800))


@pytest.mark.parametrize("sigma", [0.02, 0.05, 0.1])
def test_the_target_noise_is_measured_from_its_own_frames(sigma):
    """Each limb's direction a frame off by Gaussian noise of sigma radians, on motion that
    turns every limb steadily: the estimate is sigma within 15 %; the same motion without
    noise, or with its frames 3 apart (no three consecutive), measures about nothing."""
    from usdsprite.match.features import direction_noise
    s = MatchSettings()
    assert direction_noise(_rotating_limbs(400, sigma), s) == pytest.approx(sigma, rel=0.15)
    assert direction_noise(_rotating_limbs(400, 0.0), s) < 0.005
    spread = _rotating_limbs(400, sigma)
    spread = SkeletonSequence(spread.topology, spread.frames * 3, spread.positions, spread.confidence,
                              spread.visible, 30, (800, 800))
    assert direction_noise(spread, s) == 0.0


def test_a_noisy_target_pays_more_for_a_jump():
    """The jump price a match used (in its stats) is jump_penalty plus jump_noise_frames
    times the direction cost of the target's measured noise; 0 frames leaves it as given."""
    from usdsprite.match.features import direction_noise
    source, target = walking(200), _rotating_limbs(80, 0.1, seed=3)
    s = MatchSettings()
    sigma = direction_noise(target, s)
    used = match(source, target, s).stats
    assert used["jump_price"] == pytest.approx(s.jump_penalty + s.jump_noise_frames * s.direction_weight
                                               * sigma ** 2, rel=1e-5)
    assert used["jump_price"] > s.jump_penalty + 0.06 and used["target_noise_degrees"] > 5
    assert match(source, target, s.replace(jump_noise_frames=0)).stats["jump_price"] == s.jump_penalty


def test_a_cost_cap_slope_of_zero_is_refused():
    with pytest.raises(MatchError, match="cost_cap_slope"):
        MatchSettings(cost_cap=0.3, cost_cap_slope=0.0)


def test_freeze_penalty_grows_with_the_run():
    s = MatchSettings(hold_penalty=0.01, freeze_penalty=0.1, max_freeze=3, jump_candidates=0)
    src = random_poses(1, 0)
    graph = build_graph(src.frames, pose_features(src, s), s)
    costs = np.zeros((4, 1))
    assert path_cost([0, 0, 0, 0], costs, graph, s) == pytest.approx(0.01 + 0.11 + 0.21)
    assert path_cost([0] * 5, np.zeros((5, 1)), graph, s) == np.inf  # over max_freeze
    path, total = _fast(costs, graph, s)
    assert total == pytest.approx(0.33)
    with pytest.raises(MatchError):
        _fast(np.zeros((6, 1)), graph, s)


def test_skip_and_jump_prices():
    s = MatchSettings(skip_penalty=0.05, jump_penalty=1.5, jump_candidates=0, max_skip=3)

    src = random_poses(10, 0)
    graph = build_graph(src.frames, pose_features(src, s), s)
    zero = np.zeros((2, 10))
    assert path_cost([2, 3], zero, graph, s) == 0
    assert path_cost([2, 5], zero, graph, s) == pytest.approx(0.10)
    assert path_cost([2, 6], zero, graph, s) == pytest.approx(1.5)  # a cut, no graph edge
    prev = np.zeros((2, 10))
    prev[0, 6] = 0.4  # the pose on screen before the cut is 0.4 away from the landing frame
    assert path_cost([2, 6], prev, graph, s) == pytest.approx(1.5 + s.jump_distance_weight * 0.4)
    s2 = s.replace(jump_candidates=4)
    f2 = pose_features(src, s2)
    g2 = build_graph(src.frames, f2, s2)
    for dep, land, cost in g2.edges():
        d = cost_reference(f2.take(dep + 1 if dep < 9 else dep), f2.take(land))[0, 0]
        stutter = s2.stutter_penalty if 0 < dep - land <= 30 else 0
        assert cost == pytest.approx(1.5 + s2.jump_distance_weight * d + stutter, abs=1e-5)
        assert not 0 <= land - dep <= 3


def test_advances_do_not_cross_clip_gaps():
    s = MatchSettings(jump_candidates=0)
    src = random_poses(6, 0)
    gapped = SkeletonSequence(HUMAN15, [0, 1, 2, 10, 11, 12], src.positions, src.confidence, src.visible, 30, (800, 800))
    graph = build_graph(gapped.frames, pose_features(gapped, s), s)
    assert not graph.advance_ok[3].any()
    assert graph.advance_ok[4, 0] and graph.nxt[2] == 2
    assert remap_stats(np.array([1, 2, 3, 4]), gapped.frames, 3, 30)["jumps"] == 1


def test_identity_gives_the_diagonal():
    seq = walking(200)
    r = match(seq, seq)
    np.testing.assert_array_equal(r.source_frames, seq.frames)
    assert r.stats["jumps"] == 0 and r.stats["longest_freeze"] == 0


def test_retime_is_recovered():
    src = walking(400)
    tgt = walking(150, phase=5.0, speed=0.6)  # phase 5.0 is source frame 50
    r = match(src, tgt)
    true = 50 + 0.6 * np.arange(150)
    assert np.abs(r.source_frames - true).max() <= 1.5
    assert r.stats["stutters"] == 0 and r.stats["longest_freeze"] <= 2


def test_pins_and_exclusions_are_honoured():
    src, tgt = walking(300), walking(60, phase=3.0)
    r = match(src, tgt, MatchSettings(pins=((10, 200),), exclude=((0, 20),)))
    assert r.source_frames[10] == 200
    assert (r.source_frames > 20).all()
    with pytest.raises(MatchError, match="target frame 99 is not in the target"):
        match(src, tgt, MatchSettings(pins=((99, 5),)))
    with pytest.raises(MatchError, match="source frame 900 is not in the source"):
        match(src, tgt, MatchSettings(pins=((5, 900),)))
    with pytest.raises(MatchError, match="excluded"):
        match(src, tgt, MatchSettings(pins=((5, 10),), exclude=((0, 20),)))


def test_bad_inputs():
    other = Topology(("a", "a/b", "a/b/c"))
    seq = random_poses(5, 0, topo=other)
    with pytest.raises(MatchError, match="skeletons differ"):
        match(walking(10), seq)
    with pytest.raises(MatchError, match="more than 2 times the usable source"):
        match(walking(10), walking(30), MatchSettings(max_reuse=2))
    with pytest.raises(MatchError, match="bad match settings: max_skip"):
        MatchSettings(max_skip=0)


def test_frames_without_joints_are_bridged_and_reported():
    src = walking(200)
    tgt = walking(40, phase=2.0)
    pos = tgt.positions.copy()
    pos[15:18] = np.nan
    holey = SkeletonSequence(HUMAN15, tgt.frames, pos, tgt.confidence, tgt.visible, 30, (800, 800))
    r = match(src, holey)
    assert r.stats["fallback_frames"] == [15, 16, 17]
    assert r.stats["jumps"] == 0  # bridged by playing on
    assert np.abs(r.source_frames - (20 + np.arange(40))).max() <= 1


def test_settings_round_trip():
    s = MatchSettings(pins=((3, 4),), exclude=((1, 2),), joint_weights=(("head", 0.5),))
    assert MatchSettings.from_dict(s.as_dict()) == s
    with pytest.raises(MatchError, match="unknown match settings: nope"):
        MatchSettings.from_dict({"nope": 1})



@pytest.mark.parametrize("width", [0, 1, 4])
@pytest.mark.parametrize("chunks", [1, 2, 5, 7])
def test_the_departures_of_cuts_are_found_across_chunks(chunks, width):
    """The row's best state and the best outside its stutter window (the departures of
    cuts), found from each chunk's lowest value, equal a plain sort: both in one chunk, in
    two, the window across chunks, ties, +inf, a lone state; width 0 is the second best."""
    rng = np.random.default_rng(chunks)
    cases = [rng.random(40).astype(np.float32) for _ in range(30)]
    for x in cases[:10]:
        x[rng.integers(40)] = x[rng.integers(40)] = -1.0  # a tie for the best
    tie2 = rng.random(40).astype(np.float32)
    tie2[[3, 4]] = -1.0
    cases += [tie2, np.full(40, np.inf, np.float32)]
    lone = np.full(40, np.inf, np.float32)
    lone[17] = 0.5
    cases.append(lone)
    n = np.arange(50)
    w_start, w_end = np.maximum(n - width, 0), np.minimum(n + width, 49)
    for x in cases:
        a, span = 3, 35
        vn = np.full(50, -5.0, np.float32)  # outside the row: never chosen
        vn[a:a + span] = x[:span]
        low = np.array([x[dp._edge(0, span, chunks, ch):dp._edge(0, span, chunks, ch + 1)].min()
                        for ch in range(chunks)], np.float32)
        got = np.full(2, -7, np.int64)
        dp._departures(vn, a, span, chunks, low, w_start, w_end, got)
        order = [int(i) + a for i in np.argsort(x[:span], kind="stable") if np.isfinite(x[i])]
        best = order[0] if order else -1
        outside = [i for i in order if not w_start[best] <= i <= w_end[best]]
        assert list(got) == [best, outside[0] if outside else -1], (chunks, x[:span])


# --- memory: no transparent huge pages (their first touch is slow on virtual machines) ----

_VM_FLAGS = """
import sys
{setup}
addr = a.ctypes.data + a.nbytes // 2
inside = False
for line in open("/proc/self/smaps"):
    head = line.split()
    if head and "-" in head[0] and all(c in "0123456789abcdef-" for c in head[0]):
        lo, hi = (int(x, 16) for x in head[0].split("-"))
        inside = lo <= addr < hi
    elif line.startswith("VmFlags") and inside:
        print(line.split(":", 1)[1].strip())
"""


def _vm_flags(setup: str) -> list[str]:
    """The kernel's flags of the mapping that holds the middle of the array ``a`` made by
    ``setup`` in a fresh interpreter (``hg``: huge pages asked for, ``nh``: declined)."""
    import os
    import subprocess
    import sys
    import textwrap
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}  # as a shell's
    out = subprocess.run([sys.executable, "-c", _VM_FLAGS.format(setup=textwrap.dedent(setup))],
                         capture_output=True, text=True, check=True, env=env).stdout
    return out.split()


@pytest.mark.skipif(not __import__("os").path.exists("/sys/kernel/mm/transparent_hugepage"),
                    reason="a Linux kernel with transparent huge pages")
def test_large_arrays_do_not_ask_for_huge_pages():
    # numpy alone asks for them on a large array: the check can see it
    assert "hg" in _vm_flags("import numpy as np; a = np.ones(64 << 20, np.uint8)")
    # in a process tuned first (the command line, the batch's workers) it does not
    assert "hg" not in _vm_flags("from usdsprite.process import tune_for_command; "
                                 "tune_for_command(); import numpy as np; a = np.ones(64 << 20, np.uint8)")
    # the search's backpointer table declines them even where numpy was imported first
    flags = _vm_flags("""
        import numpy as np
        from usdsprite.core import tables
        a = tables.table((1024, 65536), np.uint8)
        a[:] = 7
        assert a.shape == (1024, 65536) and a.dtype == np.uint8 and (a == 7).all()
    """)
    assert "nh" in flags and "hg" not in flags


_REFAULTS = """
import resource, numpy as np
from usdsprite.process import keep_freed_memory
kept = keep_freed_memory() if {keep} else True
faults = []
for _ in range(3):  # a 48 MB temporary made, used and freed three times
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(48 << 20, np.uint8)
    del a
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(kept, *faults)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_one_command_process_keeps_the_memory_it_frees():
    """The command line's process (``usdsprite``, see ``cli.run``) keeps what it frees for
    its next blocks: a temporary made again is not faulted in again (a fault is slow on a
    virtual machine). By default glibc maps each large block afresh and faults it in anew."""
    import os
    import subprocess
    env = dict(os.environ, NUMPY_MADVISE_HUGEPAGE="0")  # small pages, as the command's process has
    runs = {}
    for keep in (False, True):
        out = subprocess.run([sys.executable, "-c", _REFAULTS.format(keep=keep)], capture_output=True,
                             text=True, check=True, env=env).stdout.split()
        runs[keep] = (out[0], [int(v) for v in out[1:]])
    pages = (48 << 20) // 4096
    assert runs[False][0] == "True" and min(runs[False][1]) > 0.9 * pages  # every time anew
    assert runs[True][0] == "True" and runs[True][1][0] > 0.9 * pages  # the first time only
    assert max(runs[True][1][1:]) < 0.05 * pages, runs


def test_a_brief_visit_is_merged_into_the_neighbour_that_fits_it():
    """A run shorter than min_run, entered and left by jumps, goes into the neighbouring
    movement that fits its target frames better (a target's cut whose first frames were
    spoiled then lands where it happened, not where the longer shot before it ends); the
    longer neighbour on a tie or without a price; runs reached by playing on stay."""
    ids = np.repeat([0, 1, 2], [20, 20, 20])  # three movements of 20 source frames
    path = np.r_[0:10, 45, 46, 25:35]  # movement 0, a visit to 2, then movement 1
    ok = np.ones((60, 3), bool)
    assert movements.runs_of(path, ids, 4, ok, 3) == [[0, 11, 0], [12, 21, 1]]  # the longer
    fits = {0: 5.0, 1: 1.0, 2: 0.0}
    got = movements.runs_of(path, ids, 4, ok, 3, lambda a, b, m: fits[m] * (b - a + 1))
    assert got == [[0, 9, 0], [10, 21, 1]]
    assert movements.runs_of(path, ids, 4, ok, 3, lambda a, b, m: 1.0) == [[0, 11, 0], [12, 21, 1]]
    reached = np.r_[0:10, 19, 20, 21, 45:55]  # 19 -> 20 plays on into movement 1: it stays
    assert movements.runs_of(reached, ids, 4, ok, 3, lambda a, b, m: fits[m]) == \
        [[0, 10, 0], [11, 12, 1], [13, 22, 2]]


def test_each_frame_keeps_its_cheapest_incoming_jumps():
    """The graph keeps at most ``cap`` jumps into each frame, the cheapest (then by
    departure), listed by departure: as a plain sort per landing frame gives."""
    from usdsprite.match.graph import _incoming
    rng = np.random.default_rng(3)
    n, cap = 12, 4
    dep = rng.integers(0, n, 200)
    land = rng.integers(0, n, 200)
    cost = rng.integers(0, 5, 200).astype(float)  # ties in cost, broken by departure
    ptr, src, price = _incoming(n, dep, land, cost, cap)
    for s in range(n):
        mine = sorted((c, d) for d, l, c in zip(dep, land, cost) if l == s)[:cap]
        want = sorted(mine, key=lambda e: e[1])
        assert list(zip(price[ptr[s]:ptr[s + 1]], src[ptr[s]:ptr[s + 1]])) == [(c, d) for c, d in want]


@pytest.mark.parametrize("seed", range(6))
def test_smoothing_every_piece_at_once_equals_piece_by_piece(seed):
    """Paths of holds, advances, skips and jumps over a source with clip gaps and unusable
    frames, some picks pinned: the vectorised smoothing gives the reference's picks."""
    rng = np.random.default_rng(seed)
    n_s, n_t = 120, 400
    frames = np.concatenate([np.arange(0, 50), np.arange(60, 130)])
    valid = rng.uniform(size=n_s) > 0.03
    path = [int(rng.integers(n_s))]
    for _ in range(n_t - 1):
        r = rng.uniform()
        step = 0 if r < 0.2 else 1 if r < 0.6 else 2 if r < 0.8 else 3 if r < 0.9 else None
        path.append(int(rng.integers(n_s)) if step is None else min(path[-1] + step, n_s - 1))
    path = np.array(path)
    ids = np.repeat(np.arange(n_s // 15), 15)[:n_s]
    runs = movements.runs_of(path, ids, 1)
    fixed = rng.uniform(size=n_t) < 0.05
    for window in (0, 3, 5, 9):
        want = movements.smoothed_reference(path, frames, runs, window, 3, fixed, valid)
        got = movements.smoothed(path, frames, runs, window, 3, fixed, valid)
        assert np.array_equal(got, want), window
        if window == 5:
            assert (want != path).any()  # the case smooths something
