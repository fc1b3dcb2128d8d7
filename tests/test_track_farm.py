"""Tracking a long take on the farm: chunks tracked apart on a real Dask cluster and stitched,
against one process; the spans and the stitch on constructed tracks."""

import shutil

import numpy as np
import pytest

from conftest import MOCAP, shared_path
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
from usdsprite.errors import InputError
from usdsprite.track.chunks import spans, stitch


def _seq(frames, offset):
    """Every joint at ``frame + offset`` on both axes: a track moving 1 px a frame."""
    frames = np.asarray(frames)
    pos = np.repeat((frames + offset).astype(float)[:, None, None], 15, axis=1).repeat(2, axis=2)
    n = len(frames)
    return SkeletonSequence(HUMAN15, frames, pos, np.full((n, 15), 0.9 if offset else 0.5, np.float32),
                            np.ones((n, 15), bool), 24, (640, 480))


def test_spans_cover_the_footage_with_overlaps():
    for first, last, size, overlap in ((0, 2999, 1000, 48), (1001, 9000, 1500, 48), (0, 100, 40, 8)):
        parts = spans(first, last, size, overlap)
        assert parts[0][0] == first and parts[-1][1] == last
        for (a, b), (c, d) in zip(parts, parts[1:]):
            assert b - c + 1 == overlap and b - a + 1 == size
        assert parts[-1][1] - parts[-1][0] + 1 < size * 3 // 2 + overlap  # no sliver at the end
    assert spans(0, 1200, 1500, 48) == [(0, 1200)]
    with pytest.raises(InputError, match="longer than twice the overlap"):
        spans(0, 100, 90, 48)


def test_stitch_crossfades_each_overlap_without_a_jump():
    a, b = _seq(np.arange(1001, 1061), 0), _seq(np.arange(1051, 1121), 6)  # b is 6 px off a
    s = stitch([b, a])
    assert s.frames.tolist() == list(range(1001, 1121))
    x = s.positions[:, 0, 0] - s.frames
    assert np.allclose(x[:50], 0) and np.allclose(x[60:], 6)  # each chunk's own track outside
    step = np.diff(x[49:61])
    assert np.allclose(step, 6 / 11)  # the 6 px spread evenly over the 10 shared frames
    assert (s.confidence[:55] == 0.5).all() and (s.confidence[56:] == 0.9).all()
    with pytest.raises(InputError, match="do not overlap"):
        stitch([_seq(np.arange(0, 10), 0), _seq(np.arange(20, 30), 0)])


def _loop(path, frames):
    """Treadmill clip 27 played forward and back until ``frames`` long (one person)."""
    from harness.clips import forward_and_back
    return forward_and_back(shared_path("video", "treadmill") / "27_Tennage_Hooligan.mp4", path,
                            period=180, loops=frames // 180 + 1, frames=frames)


@pytest.mark.slow
@pytest.mark.shared
@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="needs Debian's ffmpeg package")
def test_a_long_take_tracked_in_chunks_on_a_cluster_matches_one_process(tmp_path):
    """1,200 frames in three chunks over a local cluster's two workers: the stitched track
    within 0.5 px (median) of one process's, no jump at a seam; a rerun tracks nothing again,
    and a chunk that is gone is the only one tracked again."""
    from usdsprite.batch import run_batch
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.track import track_footage
    _loop(tmp_path / "take.mp4", 1200)
    one = track_footage(tmp_path / "take.mp4", None).sequence  # no clicks: the detector starts it
    manifest = tmp_path / "farm.toml"
    manifest.write_text(f"""
[[shot]]
name = "long"
source = {{ footage = "take.mp4", track_chunk = 450, track_overlap = 48 }}
target = {{ bvh = "{MOCAP / '01_01.bvh'}", fps = 24, image_size = [720, 720] }}
output = "out"
report = false
""")
    said = []
    (result,) = run_batch(manifest, say=said.append)
    assert result.status == "done", (result.error, said)
    chunks = sorted((tmp_path / "out" / "tracking" / "take1").glob("chunk.*.usda"))
    assert [c.name for c in chunks] == ["chunk.0-449.usda", "chunk.402-851.usda", "chunk.804-1199.usda"]
    stitched, footage = read_skeleton_stage(tmp_path / "out" / "source.usda")
    assert footage.frame_range == (0, 1199) and stitched.n_frames == 1200
    gap = np.linalg.norm(stitched.positions - one.positions, axis=2)
    assert np.median(gap) <= 0.5, np.median(gap)
    # the joints' mean motion from frame to frame: through each overlap (and the frame either
    # side) no more than anywhere else
    motion = np.linalg.norm(np.diff(stitched.positions, axis=0), axis=2).mean(axis=1)
    seams = np.zeros(len(motion), bool)
    for seam in (402, 804):
        seams[seam - 1:seam + 49] = True
    assert motion[seams].max() <= motion[~seams].max(), (motion[seams].max(), motion[~seams].max())
    times = {c: c.stat().st_mtime_ns for c in chunks}
    (result,) = run_batch(manifest, say=said.append)
    assert result.status == "done" and all(c.stat().st_mtime_ns == t for c, t in times.items())
    chunks[1].unlink()
    (tmp_path / "out" / "source.usda").unlink()
    (result,) = run_batch(manifest, say=said.append)
    assert result.status == "done"
    assert chunks[0].stat().st_mtime_ns == times[chunks[0]] and chunks[1].exists()
    assert chunks[2].stat().st_mtime_ns == times[chunks[2]]
