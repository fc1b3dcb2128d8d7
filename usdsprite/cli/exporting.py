"""``usdsprite export keypoints | otio | nuke``: skeletons and retimes for other tools."""

from __future__ import annotations

from pathlib import Path

from usdsprite import errors
from usdsprite.cli import common


def _format(args, formats: tuple[str, ...]) -> str:
    """The format: ``--format``, else the output's extension (``.edl``, ``.otio``, ``.nk``,
    ``.chan``), else the first of ``formats``; a contradiction is a command-line mistake."""
    suffix = Path(args.output).suffix.lower().lstrip(".")
    from_name = suffix if suffix in formats else None
    if args.format and from_name and args.format != from_name:
        raise errors.UsageError(f"--format {args.format} and the output's extension .{suffix} say "
                                "different things: give one of them", path=args.output)
    return args.format or from_name or formats[0]


def cmd_export_keypoints(args) -> None:
    from usdsprite.formats.openpose import write_folder
    from usdsprite.formats.usdskel import read_skeleton_stage
    seq, _ = read_skeleton_stage(args.file)
    files = write_folder(seq, args.output, prefix=args.prefix or Path(args.file).stem)
    common.say(args, f"wrote {len(files)} OpenPose files to {args.output}")


def cmd_export_otio(args) -> None:
    from usdsprite.formats.timeline import write_timeline
    kind = _format(args, ("otio", "edl"))
    remap, footage = common.remap_and_footage(args.remap)
    clips = write_timeline(remap, footage, args.output, kind, args.first_frame)
    common.say(args, f"wrote {args.output} ({len(remap.target_frames)} frames in {clips} clips, {kind})")


def cmd_export_nuke(args) -> None:
    from usdsprite.formats.nuke import write_nuke
    kind = _format(args, ("nk", "chan"))
    remap, footage = common.remap_and_footage(args.remap)
    keys = write_nuke(remap, footage, args.output, kind, args.first_frame, args.place)
    what = "lines" if kind == "chan" else "retime keys"
    common.say(args, f"wrote {args.output} ({len(remap.target_frames)} frames, {keys} {what}, {kind})")


def add_parsers(sub) -> None:
    """``export`` and its kinds."""
    exp = sub.add_parser("export", help="write skeletons for other tools")
    esub = exp.add_subparsers(dest="kind", required=True, metavar="KIND")
    p = esub.add_parser("keypoints", help="OpenPose BODY_25 JSON, one file per frame")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="folder to write")
    p.add_argument("--format", choices=("openpose",), default="openpose")
    p.add_argument("--prefix", help="file name prefix (default: the stage's name)")
    p.set_defaults(func=cmd_export_keypoints)
    _retime_parser(esub, "otio", "the retime as an OpenTimelineIO timeline (or a CMX 3600 EDL)",
                   "timeline", ("otio", "edl"), cmd_export_otio)
    p = _retime_parser(esub, "nuke", "the retime as a Nuke Read + TimeWarp (or a .chan curve)",
                       "script", ("nk", "chan"), cmd_export_nuke)
    p.add_argument("--place", choices=("source", "target"), default="source",
                   help="as render --place: target enables the script's placement (a Reformat to "
                        "the target's image and a Transform keyed per frame); source leaves "
                        "them in, disabled")


def _retime_parser(esub, name: str, help: str, what: str, formats: tuple[str, ...], func):
    """An ``export`` of the retime: the remap, ``-o`` and ``--format`` (its extension by default)."""
    p = esub.add_parser(name, help=help)
    p.add_argument("remap", help="remap stage written by `usdsprite match`")
    ext = ", ".join(f".{f}" for f in formats)
    p.add_argument("-o", "--output", required=True, help=f"{what} to write ({ext})")
    p.add_argument("--format", choices=formats, help=f"default: the output's extension ({ext}), "
                                                      f"else {formats[0]}")
    p.add_argument("--first-frame", type=int, help="renumber the target frames to start here, as "
                   "render --start does (default: the remap's own target frames, as render numbers "
                   "its files by default; 1001 for the demo)")
    p.set_defaults(func=func)
    return p
