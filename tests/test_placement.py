"""The sprite placed where the target is: the placement on constructed ground truth, the
remap and EXR headers that record it, ``render --place target`` read back, and Nuke's
Transform."""

import json

import numpy as np
import OpenImageIO as oiio
import pytest

from usdsprite.core import placement
from usdsprite.core.skeleton import HUMAN15
from usdsprite.formats.remap import read_remap_stage


def _walker(n=120, seed=0):
    """Joint positions of a figure swinging its limbs, (n, 15, 2), about 100 px high."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(-40, 40, (15, 2)) * [0.5, 1.2]
    t = np.arange(n)[:, None, None]
    return base + 6 * np.sin(t / 5 + rng.uniform(0, 6, (1, 15, 1)))


def test_a_known_similarity_is_recovered_exactly():
    src = _walker() + [300, 200]
    s0, d0 = 1.7, np.array([-120.0, 35.0])
    tgt = s0 * src + d0
    m = placement.placements(src, np.arange(len(src)), np.arange(len(src)), tgt, HUMAN15)
    np.testing.assert_allclose(m[:, 0, 0], s0, rtol=1e-9)
    np.testing.assert_allclose(m[:, 1, 1], s0, rtol=1e-9)
    np.testing.assert_allclose(m[:, :2, 2], np.broadcast_to(d0, (len(src), 2)), atol=1e-6)
    assert (m[:, 0, 1] == 0).all() and (m[:, 2] == [0, 0, 1]).all()


def test_a_steady_target_gives_a_steady_sprite_through_tracker_jitter_and_cuts():
    rng = np.random.default_rng(1)
    filmed = _walker(120) + [300, 200]
    filmed[60:] += [250, -40]  # after a cut the next frames were filmed elsewhere in the plate
    tracked = filmed + rng.normal(0, 1.0, filmed.shape)  # the tracker's jitter, 1 px
    target = _walker(120) * 0.8 + [640, 360]  # the target stands still, limbs swinging
    frames = np.r_[0:60, 100:160]  # two clips of the source: the target cuts from one to the other
    picks = np.arange(120)
    m = placement.placements(tracked, frames, picks, target, HUMAN15)
    placed_root = np.einsum("tij,tj->ti", m[:, :2, :2], filmed[:, 8]) + m[:, :2, 2]
    # the filmed pelvis lands on the target's (its own limb swing aside) on both sides of the cut
    off = np.linalg.norm(placed_root - target[:, 8], axis=1)
    assert np.median(off) < 0.6 and off.max() < 2.5, (np.median(off), off.max())
    # and the tracker's jitter does not shake the sprite: where the filmed pelvis goes, and the
    # size it is shown at, are those of the filmed joints' placement to about half the jitter
    # (a 7-frame quadratic fit keeps 0.58 of white noise's spread, and 0.8 is the scale)
    def shake(m_a, m_b):
        at = lambda m: np.einsum("tij,tj->ti", m[:, :2, :2], filmed[:, 8]) + m[:, :2, 2]  # noqa: E731
        return np.linalg.norm(at(m_a) - at(m_b), axis=1), np.abs(m_a[:, 0, 0] / m_b[:, 0, 0] - 1)
    clean = placement.placements(filmed, frames, picks, target, HUMAN15)
    moved, sized = shake(m, clean)
    assert np.median(moved) < 0.6 and moved.max() < 1.6, (np.median(moved), moved.max())
    assert np.median(sized) < 0.01, np.median(sized)
    # (without the smoothing the sprite would shake with the jitter itself)
    raw_moved, raw_sized = shake(placement.placements(tracked, frames, picks, target, HUMAN15, window=1, path_window=1), clean)
    assert np.median(raw_moved) > 1.5 * np.median(moved) and np.median(raw_sized) > 2 * np.median(sized)


def test_clips_end_wherever_frame_numbers_do_not_run_on():
    assert placement.clips_of(np.array([10, 11, 12, 14, 15, 40, 41])).tolist() == [0, 0, 0, 1, 1, 2, 2]


def test_the_cleaned_paths_keep_a_hops_arc_and_lose_the_jitter():
    t = np.arange(40, dtype=float)
    arc = np.stack([3 * t, 200 - 0.5 * (t - 20) ** 2], axis=1)  # a ballistic arc, pixels
    rng = np.random.default_rng(4)
    noisy = arc + rng.normal(0, 1, arc.shape)
    clean = placement.denoised(noisy, np.zeros(40, np.int64))
    assert np.abs(placement.denoised(arc, np.zeros(40, np.int64)) - arc).max() < 1e-6  # exact on a parabola
    assert np.sqrt(np.mean((clean - arc) ** 2)) < 0.7  # less than the jitter (1 px)


@pytest.fixture(scope="module")
def placed(tmp_path_factory):
    """A remap of the walk take (small plates, grey mattes) rendered --place target."""
    from test_takes import SIZE, _take
    from usdsprite.cli import main
    from usdsprite.core.projection import OrbitCamera
    from usdsprite.demo import MOCAP
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.importers import import_bvh
    d = tmp_path_factory.mktemp("placed")
    source = _take(d, "walk", import_bvh(MOCAP / "131_01.bvh", OrbitCamera(image_size=SIZE), fps=24), 0)
    # the target twice the size on a larger screen, walking across it
    target = import_bvh(MOCAP / "131_03.bvh", OrbitCamera(image_size=(320, 180)), fps=24,
                        first_frame=1001).take(np.arange(40))
    write_skeleton_stage(target, d / "target.usda")
    assert main(["match", "--source", str(source), "--target", str(d / "target.usda"), "-o",
                 str(d / "remap.usda"), "--json", str(d / "remap.json")]) == 0
    assert main(["render", str(d / "remap.usda"), "-o", str(d / "exr" / "s.####.exr"), "--place",
                 "target"]) == 0
    return d, read_remap_stage(d / "remap.usda")


def test_the_remap_records_the_placement_of_every_frame(placed):
    d, remap = placed
    assert remap.placement.shape == (40, 3, 3) and remap.target_image_size == (320, 180)
    doc = json.loads((d / "remap.json").read_text())
    np.testing.assert_allclose(np.array(doc["placement"]), remap.placement, atol=1e-6)
    assert 1.5 < np.median(remap.placement[:, 0, 0]) < 2.5  # the target is about twice the size


def test_placed_frames_move_with_the_target_and_say_how(placed):
    d, remap = placed
    for k in range(len(remap.target_frames)):
        spec = oiio.ImageInput.open(str(d / "exr" / f"s.{1001 + k:04d}.exr")).spec()
        assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, 320, 180)
        m = np.array(spec.getattribute("usdsprite:placement"), dtype=np.float64).reshape(3, 3)
        np.testing.assert_allclose(m, remap.placement[k], atol=1e-4)
        assert spec.get_string_attribute("usdsprite:place") == "target"
        # the plate (160x90, wholly matted in) lands where the matrix puts it: its data window
        # is where bilinear sampling reaches into it, -1 < (x' - dx) / s < 160 (and likewise y)
        s, shift = m[0, 0], m[:2, 2]
        lo = np.clip(np.floor(shift - s) + 1, 0, [319, 179])
        hi = np.clip(np.ceil(shift + s * np.array([160, 90])) - 1, 0, [319, 179])
        assert abs(spec.x - lo[0]) <= 1 and abs(spec.y - lo[1]) <= 1, (k, spec.x, spec.y, lo)
        assert abs(spec.x + spec.width - 1 - hi[0]) <= 1 and abs(spec.y + spec.height - 1 - hi[1]) <= 1


def test_nuke_gets_the_placement_as_a_transform(placed, cli):
    from usdsprite.formats.nuke import placement_curves, read_placement
    from usdsprite.formats.remap import take_footage
    d, remap = placed
    for place, enabled in (("source", False), ("target", True)):
        assert cli("export", "nuke", d / "remap.usda", "-o", d / f"{place}.nk", "--place", place)[0] == 0
        tx, ty, scale, on = read_placement(d / f"{place}.nk")
        assert on == enabled
        want = placement_curves(remap, take_footage(remap), remap.target_frames)
        np.testing.assert_allclose(tx, want[0], atol=1e-4)
        np.testing.assert_allclose(ty, want[1], atol=1e-4)
        np.testing.assert_allclose(scale, remap.placement[:, 0, 0], atol=1e-4)
    # Nuke's y points up: a pixel at the top of the plate goes to the top of the target's image
    s, dx, dy = remap.placement[0, 0, 0], remap.placement[0, 0, 2], remap.placement[0, 1, 2]
    y_top_cv = 0.0
    y_nuke = 90 - (y_top_cv + 0.5)  # the top row's centre, in the plate, Nuke's way
    placed_nuke = s * y_nuke + ty[0]
    assert abs((180 - placed_nuke - 0.5) - (s * y_top_cv + dy)) < 1e-3
    # and the left column's centre (0 in OpenCV's coordinates, 0.5 in Nuke's) to the placed one
    assert abs((s * 0.5 + tx[0]) - (dx + 0.5)) < 1e-3


def _centroid(alpha: np.ndarray, x0: int = 0, y0: int = 0) -> np.ndarray:
    ys, xs = np.nonzero(alpha > 0)
    w = alpha[ys, xs]
    return np.array([(xs * w).sum() / w.sum() + x0, (ys * w).sum() / w.sum() + y0])


@pytest.mark.slow
def test_the_demos_placed_sprite_follows_the_target(demo_output, tmp_path, cli):
    """On the demo, rendered --place target: each file's matte is the source frame's moved by
    the matrix its header records, and the placed pelvis follows the target's (0.46 px off
    at the median, 2.5 px at most; its frame-to-frame motion the target's to 0.53 px at the
    median, 2.5 px at most)."""
    import cv2

    from usdsprite.formats.usdskel import read_skeleton_stage
    out, code, _, err = demo_output
    assert code == 0, err
    code, _, err = cli("render", out / "remap.usda", "-o", tmp_path / "placed" / "s.####.exr", "--place", "target")
    assert code == 0, err
    remap = read_remap_stage(out / "remap.usda")
    source, footage = read_skeleton_stage(out / "source.usda")
    target, _ = read_skeleton_stage(out / "target.usda")
    pelvis = list(target.topology.names).index("pelvis")
    picks = np.searchsorted(source.frames, remap.source_frames)
    placed = np.einsum("tij,tj->ti", remap.placement[:, :2, :2], source.positions[picks, pelvis]) \
        + remap.placement[:, :2, 2]
    off = placed - target.positions[:, pelvis]
    assert np.median(np.linalg.norm(off, axis=1)) < 1 and np.linalg.norm(off, axis=1).max() < 3
    motion = np.linalg.norm(np.diff(off, axis=0), axis=1)
    assert np.median(motion) < 1 and motion.max() < 3, (np.median(motion), motion.max())
    for k, (t, s) in enumerate(zip(remap.target_frames.tolist(), remap.source_frames.tolist())):
        buf = oiio.ImageBuf(str(tmp_path / "placed" / f"s.{t:04d}.exr"))
        spec = buf.spec()
        assert (spec.full_width, spec.full_height) == tuple(target.image_size)
        m = np.array(spec.getattribute("usdsprite:placement"), dtype=np.float64).reshape(3, 3)
        matte = cv2.imread(footage.matte_path.replace("####", f"{s:04d}"), cv2.IMREAD_GRAYSCALE) / 255.0
        want = m[:2, :2] @ _centroid(matte) + m[:2, 2]
        got = _centroid(buf.get_pixels(oiio.FLOAT)[..., 3], spec.x, spec.y)
        assert np.linalg.norm(got - want) < 1.0, (t, got, want)
