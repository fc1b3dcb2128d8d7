"""The skeleton model: topology rules and sequence invariants."""

import numpy as np
import pytest

from usdsprite.core.skeleton import HUMAN15, HUMAN_JOINTS, SkeletonSequence, Topology
from usdsprite.errors import InputError, TopologyError


def make_seq(n=4, topo=HUMAN15, **kw):
    rng = np.random.default_rng(1)
    j = topo.n_joints
    args = dict(frames=np.arange(n), positions=rng.uniform(0, 500, (n, j, 2)),
                confidence=np.ones((n, j)), visible=np.ones((n, j), bool), fps=24, image_size=(640, 480))
    args.update(kw)
    return SkeletonSequence(topo, **args)


def test_human15_order_and_limbs():
    assert HUMAN15.names == HUMAN_JOINTS
    assert HUMAN15.n_joints == 15
    limbs = {(HUMAN15.names[a], HUMAN15.names[b]) for a, b in HUMAN15.limbs}
    assert limbs == {
        ("head", "neck"), ("neck", "r_shoulder"), ("neck", "l_shoulder"),
        ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("l_shoulder", "l_elbow"),
        ("l_elbow", "l_wrist"), ("neck", "pelvis"), ("pelvis", "r_hip"), ("pelvis", "l_hip"),
        ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("l_hip", "l_knee"), ("l_knee", "l_ankle")}
    assert all(p < i for i, p in enumerate(HUMAN15.parents) if p >= 0)


def test_parent_is_nearest_ancestor_path_as_in_usdskel():
    # "a/x/b": x is not a joint, so b's parent is a (UsdSkel's rule).
    topo = Topology(("a", "a/x/b", "a/x/b/c"))
    assert list(topo.parents) == [-1, 0, 1]


@pytest.mark.parametrize("paths, message", [
    ((), "no joints"),
    (("a", "b"), "one tree"),
    (("a/b", "a"), "parents must come first"),
    (("a", "a"), "twice"),
    (("a", "/a/b"), "relative path"),
])
def test_bad_topologies(paths, message):
    with pytest.raises(TopologyError, match=message):
        Topology(paths)


def test_joint_lookup_by_leaf_or_path():
    topo = Topology(("hips", "hips/l/end", "hips/r", "hips/r/end"))
    assert topo.index("hips/r/end") == 3
    assert topo.index("r") == 2
    with pytest.raises(TopologyError, match="ambiguous"):
        topo.index("end")
    with pytest.raises(TopologyError, match="unknown joint"):
        topo.index("knee")


def test_missing_joints_are_nan_invisible_and_zero_confidence():
    pos = np.full((2, 15, 2), 100.0)
    pos[1, 4] = np.nan
    pos[0, 3, 0] = np.nan  # one coordinate NaN makes the joint missing
    seq = make_seq(2, positions=pos)
    assert seq.missing[1, 4] and seq.missing[0, 3]
    assert np.isnan(seq.positions[0, 3]).all()
    assert seq.confidence[1, 4] == 0 and not seq.visible[1, 4]
    assert seq.missing.sum() == 2


@pytest.mark.parametrize("change, message", [
    (dict(frames=[0, 2, 1, 3]), "must increase"),
    (dict(frames=[0.5, 1, 2, 3]), "whole numbers"),
    (dict(fps=0), "frame rate"),
    (dict(image_size=(0, 10)), "image size"),
    (dict(confidence=np.full((4, 15), 1.5)), r"\[0, 1\]"),
    (dict(positions=np.full((4, 15, 2), np.inf)), "infinite"),
    (dict(positions=np.full((4, 15, 2), 1e9)), "exceeds"),
    (dict(positions=np.zeros((4, 14, 2))), "shape"),
])
def test_sequence_rejects_bad_data(change, message):
    with pytest.raises(InputError, match=message):
        make_seq(**change)


def test_empty_sequence_is_an_error():
    with pytest.raises(InputError, match="no frames"):
        make_seq(0)


def test_arrays_are_frozen():
    seq = make_seq()
    with pytest.raises(ValueError):
        seq.positions[0, 0, 0] = 1.0


def test_take_renumber_and_gaps():
    seq = make_seq(5, frames=[10, 11, 14, 15, 20])
    assert seq.frame_gaps() == [(12, 13), (16, 19)]
    assert list(seq.renumbered(1001).frames) == [1001, 1002, 1005, 1006, 1011]
    sub = seq.take([0, 2])
    assert list(sub.frames) == [10, 14]
    np.testing.assert_array_equal(sub.positions[1], seq.positions[2])
