"""What the commands share: progress bars, printing, camera options, output checks."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from usdsprite import errors
from usdsprite.cli import values


def camera_options(p: argparse.ArgumentParser, default_size=(1920, 1080)) -> None:
    from usdsprite.core.projection import PROJECTIONS, VIEWS
    g = p.add_argument_group("camera")
    g.add_argument("--view", choices=sorted(VIEWS), help="named view (sets azimuth and elevation)")
    g.add_argument("--azimuth", type=float, help="degrees about the up axis; 0 = front (default 0)")
    g.add_argument("--elevation", type=float, help="degrees above the horizon (default 0)")
    g.add_argument("--projection", choices=PROJECTIONS, default="orthographic")
    g.add_argument("--fov", type=values.positive, default=40.0, help="vertical field of view, degrees (perspective)")
    g.add_argument("--image-size", type=values.image_size, default=default_size, metavar="WxH",
                   help=f"image size in pixels (default {default_size[0]}x{default_size[1]})")


def orbit_camera(args):
    from usdsprite.core.projection import VIEWS, OrbitCamera
    az, el = VIEWS.get(args.view, (0.0, 0.0))
    if args.azimuth is not None:
        az = args.azimuth
    if args.elevation is not None:
        el = args.elevation
    return OrbitCamera(az, el, args.projection, tuple(args.image_size), args.fov)


def joint_map(args):
    if not getattr(args, "joint_map", None):
        return None
    from usdsprite.core.rigs import load_joint_map
    return load_joint_map(args.joint_map)


def write_stage(seq, args, footage=None) -> None:
    from usdsprite.formats.usdskel import write_skeleton_stage
    write_skeleton_stage(seq, args.output, footage=footage, provenance={"command": args.command_line})
    say(args, f"wrote {args.output} ({seq.n_frames} frames, {seq.frames[0]}-{seq.frames[-1]}, "
               f"{seq.fps:g} fps)")


@contextlib.contextmanager
def progress_bar(args, label: str, total: int | None = None):
    """A progress bar on a terminal (stderr), nothing otherwise: yields ``update(done)`` or None."""
    if not sys.stderr.isatty() or args.quiet:
        yield None
        return
    from rich.console import Console
    from rich.progress import Progress
    bar = Progress(console=Console(stderr=True), transient=True, redirect_stdout=False,
                   redirect_stderr=False)  # what the command prints stays where it goes
    bar.start()
    task = bar.add_task(label, total=total)

    def update(done, total=None, text=None):
        bar.update(task, completed=done, **({"total": total} if total else {}),
                   **({"description": text} if text else {}))
    try:
        yield update
    finally:
        bar.stop()


def say(args, text: str) -> None:
    if not args.quiet:
        print(text)


def check_outputs(*paths) -> None:
    """Every output can be written, checked before the work: its folder made and taking
    files, the output itself not a folder."""
    from usdsprite.io.atomic import output_folder
    for path in paths:
        if not path:
            continue
        path = Path(path)
        if path.is_dir():
            raise errors.OutputError("output path is a folder, not a file", path=path)
        output_folder(path.parent, path)


def remap_and_footage(path):
    """The remap stage at ``path`` and the footage of each of its takes."""
    from usdsprite.formats.remap import read_remap_stage, take_footage
    remap = read_remap_stage(path)
    return remap, take_footage(remap)
