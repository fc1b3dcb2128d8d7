"""Tracking a long take on the farm: its chunks on a local Dask cluster, against one worker
and against one process.

Builds a 3,000-frame clip from the shared treadmill clip 27 (played forward and back, one
person; encoded once with Debian's ``ffmpeg``), then:

- ``one process``: ``usdsprite track CLIP -o OUT`` (the default landmark model, no clicks),
  the track every chunk is compared with;
- the same clip's chunks (``batch``'s ``track_chunk_task``, its default 1,500 frames sharing 48) on a
  local cluster of one one-thread worker, then of two, each timed from the first chunk's
  submission to the stitched stage (worker start-up not included, the decoding is);
- the stitched track against one process's: median and 90th percentile of every joint's
  distance, and the joints' frame-to-frame motion through the overlaps against elsewhere.

Goals: the stitched track within 0.5 px (median) of one process's, no more motion at a seam
than elsewhere, and two workers' wall time at most 0.65 of one's.

    .venv/bin/python benchmarks/track_farm.py [--frames 3000] [--repeat 2]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import markdown
import numpy as np
import quiet

ROOT = Path(__file__).resolve().parent.parent
CLIP = ROOT.parent / "shared" / "data" / "video" / "treadmill" / "27_Tennage_Hooligan.mp4"
CLI = Path(sys.executable).with_name("usdsprite")


def long_take(path: Path, frames: int) -> Path:
    from harness.clips import forward_and_back
    return forward_and_back(CLIP, path, period=180, loops=frames // 180 + 1, frames=frames)


def farm(shot, parts, workers: int) -> tuple[float, Path]:
    """Seconds the chunks and the stitch take on a fresh local cluster of ``workers``
    one-thread workers, and the stitched stage."""
    from distributed import Client, LocalCluster

    from usdsprite.batch import _worker_plugin
    from usdsprite.batch.tasks import stitch_task, track_chunk_task
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=50) as cluster, Client(cluster) as client:
        client.register_plugin(_worker_plugin())
        client.submit(sum, [1]).result()  # the workers are up
        t = time.perf_counter()
        chunks = [client.submit(track_chunk_task, shot, 0, a, b, pure=False) for a, b in parts]
        out = client.submit(stitch_task, shot, 0, *chunks, pure=False).result()
        return time.perf_counter() - t, Path(out)


def main() -> None:
    from usdsprite.track.chunks import CHUNK_FRAMES
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--chunk", type=int, default=CHUNK_FRAMES)
    p.add_argument("--repeat", type=int, default=2)
    quiet.add_arguments(p)
    markdown.add_argument(p, "track_farm")
    args = p.parse_args()
    if not CLIP.exists() or shutil.which("ffmpeg") is None:
        sys.exit(f"needs the shared clip {CLIP} and Debian's ffmpeg")
    with markdown.recording(args.markdown, "Tracking on the farm", __doc__) as page:
        _run(args, page)


def _run(args, page) -> None:
    from usdsprite.batch.manifest import load_manifest
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.track.chunks import OVERLAP, spans
    print(quiet.before(args))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        take = long_take(tmp / "take.mp4", args.frames)
        t = time.perf_counter()
        subprocess.run([str(CLI), "-q", "track", str(take), "-o", str(tmp / "one.usda")], check=True)
        one_seconds = time.perf_counter() - t
        one, _ = read_skeleton_stage(tmp / "one.usda")
        manifest = tmp / "farm.toml"  # no clicks: the detector starts every chunk, as it starts one process
        manifest.write_text(f"""[[shot]]
name = "long"
source = {{ footage = "take.mp4", track_chunk = {args.chunk} }}
target = {{ bvh = "{ROOT / 'usdsprite' / 'demo' / 'mocap' / '01_01.bvh'}" }}
output = "out"
""")
        shot = load_manifest(manifest)[0]
        parts = spans(0, args.frames - 1, args.chunk, OVERLAP)
        walls = {1: [], 2: []}
        for _ in range(args.repeat):
            for workers in (1, 2):
                shutil.rmtree(tmp / "out", ignore_errors=True)
                seconds, stage = farm(shot, parts, workers)
                walls[workers].append(seconds)
                print(f"{workers} worker{'s' if workers > 1 else ' '}: {seconds:6.1f} s")
        stitched, _ = read_skeleton_stage(stage)
    gap = np.linalg.norm(stitched.positions - one.positions, axis=2)
    motion = np.linalg.norm(np.diff(stitched.positions, axis=0), axis=2).mean(axis=1)
    seams = np.zeros(len(motion), bool)
    for a, _ in parts[1:]:
        seams[a - 1:a + OVERLAP + 1] = True
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    print(f"clip: {args.frames} frames of treadmill clip 27 (720x720, forward and back); chunks "
          f"{', '.join(f'{a}-{b}' for a, b in parts)}")
    print(f"one process (usdsprite track): {one_seconds:.1f} s")
    print(f"median wall time: one worker {w1:.1f} s, two workers {w2:.1f} s: ratio {w2 / w1:.2f} "
          "(goal <= 0.65)")
    print(f"stitched against one process: median {np.median(gap):.3f} px, p90 {np.percentile(gap, 90):.2f} px, "
          f"most {gap.max():.1f} px (goal: median <= 0.5)")
    print(f"frame-to-frame motion: through the seams at most {motion[seams].max():.1f} px, elsewhere at most "
          f"{motion[~seams].max():.1f} px (median {np.median(motion):.1f})")
    print(quiet.after())
    page.goal("stitched track against one process's, median px", f"{np.median(gap):.3f}", "<= 0.5",
              np.median(gap) <= 0.5)
    page.goal("most motion through a seam / elsewhere", f"{motion[seams].max() / motion[~seams].max():.2f}",
              "<= 1", motion[seams].max() <= motion[~seams].max())
    page.goal("two one-thread workers' wall time / one's", f"{w2 / w1:.2f}", "<= 0.65", w2 / w1 <= 0.65)


if __name__ == "__main__":
    main()
