"""EXR assembly speed on 1920x1080 frames, against a plain file copy and one oiiotool run.

Makes 48 RGBA half zip frames, a source stage recording them and a remap that retimes
them (every frame shown once, in another order). Then, in one run:

1. pure retime (compression unchanged: no pixel re-encoded) against copying the same
   frames with ``shutil.copyfile``; goal >= 0.5 of the copy's throughput;
2. a conversion (zip to piz) against one ``oiiotool --frames`` run doing the same
   conversion on the same frames; goal >= 2 times oiiotool's throughput, both cores
   (oiiotool itself keeps about 1.5 of the 2 cores busy, printed below);
3. the same conversion with ``--piz-encoder openexr`` (OpenEXR's own PIZ encoder instead of
   usdsprite's): what usdsprite's encoder is worth (``docs/design/piz-encoder.md``).

Both renders are ``usdsprite render`` run as a fresh process, as a user or a farm task runs
it (start-up, reading the remap and the source stage included), like ``oiiotool``.

Medians of ``--repeat`` runs; prints frames/s, the ratios and the load average, after
waiting for a quiet machine (see ``quiet.py``: a run that starts loaded is marked LOADED).
Every step's frames are kept by default, so each step writes into memory the machine has
not used yet; ``--recycle`` removes them once timed, so that later steps write into memory
used before (on a virtual machine the first touch of fresh memory is slow, and both the
figures and their ratios differ between the two, and each has its page).

    .venv/bin/python benchmarks/render_speed.py [--repeat 5] [--frames 48] [--recycle]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import markdown
import quiet
from usdsprite.process import tune_for_command

tune_for_command(keep_memory=False)  # before numpy, as the command line's process is tuned
import numpy as np  # noqa: E402
import OpenImageIO as oiio


def make_shot(folder: Path, n: int) -> Path:
    from usdsprite.core.footage import Footage
    from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
    from usdsprite.formats.remap import write_remap_stage
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.match import MatchSettings, RemapResult

    plates = folder / "plates"
    plates.mkdir()
    rng = np.random.default_rng(0)
    base = rng.uniform(0, 1, (1080, 1920, 4)).astype(np.float32)
    for f in range(1, n + 1):
        spec = oiio.ImageSpec(1920, 1080, 4, oiio.HALF)
        spec.attribute("compression", "zip")
        out = oiio.ImageOutput.create(str(plates / f"plate.{f:04d}.exr"))
        out.open(str(plates / f"plate.{f:04d}.exr"), spec)
        out.write_image(np.roll(base, f * 7, axis=1))
        out.close()
    pos = rng.uniform(100, 900, (n, 15, 2))
    seq = SkeletonSequence(HUMAN15, np.arange(1, n + 1), pos, np.ones((n, 15)), np.ones((n, 15), bool),
                           24, (1920, 1080))
    write_skeleton_stage(seq, folder / "src.usda",
                         footage=Footage("plates/plate.####.exr", (1, n), (1920, 1080), 24.0))
    write_skeleton_stage(seq, folder / "tgt.usda")
    order = np.r_[n // 2:n, 0:n // 2]  # every frame once, in another order
    result = RemapResult(seq.frames, seq.frames[order], order, np.zeros(n, np.float32),
                         np.array([[1, n]]), np.array([[1, n]]), MatchSettings(), {}, 24.0)
    write_remap_stage(result, folder / "src.usda", folder / "tgt.usda", folder / "remap.usda")
    return folder / "remap.usda"


def cli(remap: Path, out: Path, *options: str) -> None:
    """``usdsprite render REMAP -o OUT [options]`` as a fresh process."""
    subprocess.run([str(Path(sys.executable).with_name("usdsprite")), "-q", "render", str(remap), "-o",
                    str(out), *options], check=True, capture_output=True)


def timed(fn, out: Path, recycle: bool) -> float:
    """Seconds ``fn`` takes to write its frames into the new folder ``out``; with
    ``recycle`` the folder is then removed (untimed)."""
    os.sync()  # the step before's files written out first: no step pays for another's writes
    t = time.perf_counter()
    fn()
    took = time.perf_counter() - t
    if recycle:  # their cached pages are freed for the next step's files and buffers
        shutil.rmtree(out)
    return took


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--frames", type=int, default=48)
    p.add_argument("--recycle", action="store_true",
                   help="remove each step's frames once timed: every step then writes into memory "
                        "the machine has used before (by default each takes fresh memory, which a "
                        "virtual machine backs at its first touch, a cost that falls on every "
                        "program here, oiiotool's frame buffers most)")
    quiet.add_arguments(p)
    markdown.add_argument(p, "render_speed")
    args = p.parse_args()
    if args.recycle and args.markdown == str(markdown.DOCS / "render_speed.md"):
        args.markdown = str(markdown.DOCS / "render_speed_recycled.md")
    with markdown.recording(args.markdown, "EXR assembly speed" + (" (--recycle)" if args.recycle else ""),
                            __doc__) as page:
        _run(args, page)


def _run(args, page) -> None:
    oiiotool = shutil.which("oiiotool", path=str(Path(sys.executable).parent)) or shutil.which("oiiotool")
    if not oiiotool:
        sys.exit("needs oiiotool (it comes with the OpenImageIO wheel)")
    n = args.frames
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        remap = make_shot(d, n)
        plates = d / "plates"
        copy, retime, tool, convert, tool_cores, theirs = [], [], [], [], [], []
        print(quiet.before(args))
        for r in range(args.repeat):
            out = d / f"copy{r}"
            out.mkdir()
            copy.append(n / timed(lambda: [shutil.copyfile(f, out / f.name)
                                           for f in sorted(plates.glob("*.exr"))], out, args.recycle))
            retime.append(n / timed(lambda: cli(remap, d / f"retime{r}" / "s.####.exr"),
                                    d / f"retime{r}", args.recycle))
            # oiiotool reads one "#" as four digits: give it printf padding
            cmd = [oiiotool, "--frames", f"1-{n}", str(plates / "plate.%04d.exr"), "--compression", "piz",
                   "-o", str(d / f"tool{r}" / "s.%04d.exr")]
            (d / f"tool{r}").mkdir()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            wall = timed(lambda: subprocess.run(cmd, check=True, capture_output=True), d / f"tool{r}",
                         args.recycle)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            tool.append(n / wall)
            tool_cores.append((after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime) / wall)
            convert.append(n / timed(lambda: cli(remap, d / f"conv{r}" / "s.####.exr", "--compression", "piz"),
                                     d / f"conv{r}", args.recycle))
            theirs.append(n / timed(lambda: cli(remap, d / f"oexr{r}" / "s.####.exr", "--compression", "piz",
                                                "--piz-encoder", "openexr"), d / f"oexr{r}", args.recycle))
    med = statistics.median
    print(f"{n} frames 1920x1080 RGBA half, zip sources, 2 cores; renders as fresh processes; medians of {args.repeat}; "
          + ("each step's frames removed once timed (--recycle)" if args.recycle
             else "every step's frames kept"))
    print(f"plain file copy        {med(copy):7.1f} frames/s")
    print(f"render, pure retime    {med(retime):7.1f} frames/s   ratio to copy {med(retime) / med(copy):.2f} (goal >= 0.5)")
    print(f"oiiotool --frames piz  {med(tool):7.1f} frames/s   using {med(tool_cores):.2f} cores on average")
    print(f"render, zip to piz     {med(convert):7.1f} frames/s   ratio to oiiotool {med(convert) / med(tool):.2f} (goal >= 2)")
    print(f"  with OpenEXR's piz   {med(theirs):7.1f} frames/s   usdsprite's encoder {med(convert) / med(theirs):.2f} x as fast")
    print(quiet.after())
    mode = " (frames removed once timed)" if args.recycle else ""
    page.goal(f"pure retime / plain file copy{mode}", f"{med(retime) / med(copy):.2f}", ">= 0.5",
              med(retime) / med(copy) >= 0.5)
    page.goal(f"zip to piz / oiiotool{mode}", f"{med(convert) / med(tool):.2f}", ">= 2",
              med(convert) / med(tool) >= 2)
    page.goal(f"zip to piz, usdsprite's encoder / OpenEXR's{mode}", f"{med(convert) / med(theirs):.2f}",
              "(none: > 1 keeps the encoder)", None)


if __name__ == "__main__":
    main()
