"""``usdsprite render`` and ``usdsprite report``: the EXR sequence of a remap, and the page that shows it."""

from __future__ import annotations

from usdsprite import errors
from usdsprite.cli import common, values


def cmd_render(args) -> None:
    from usdsprite.render import RenderSettings, render
    settings = RenderSettings(start=args.start, compression=args.compression, half=not args.float,
                              transition=args.transition, transition_frames=args.transition_frames,
                              multipart=args.multipart, reproducible=args.reproducible,
                              follow_links=args.follow_links,
                              input_colorspace=args.input_colorspace,
                              output_colorspace=args.output_colorspace,
                              piz_encoder=args.piz_encoder, place=args.place)
    with common.progress_bar(args, "rendering") as progress:
        render(args.remap, args.output, settings, args.frames, say=lambda t: common.say(args, t),
               threads=args.threads, progress=progress)


def cmd_report(args) -> None:
    from usdsprite.report import build_comparison, build_report
    if len(args.remap) > 2:
        raise errors.UsageError("report takes one remap, or two to compare")
    if len(args.remap) == 2:
        if args.movie or args.exr or args.place:
            raise errors.UsageError("--movie, --exr and --place are for the report of one remap")
        out = build_comparison(*args.remap, args.output, png=args.png)
    else:
        out = build_report(args.remap[0], args.output, png=args.png, movie=args.movie, exr=args.exr,
                           place=args.place)
    for kind, path in out.items():
        common.say(args, f"wrote {kind} {path}")


def add_render_parser(sub) -> None:
    """``render``."""
    p = sub.add_parser("render", help="assemble the EXR sequence of a remap from the source footage")
    p.add_argument("remap", help="remap stage written by `usdsprite match`")
    p.add_argument("-o", "--output", required=True, help="frame pattern: out/sprite.####.exr, %%04d or $F4")
    p.add_argument("--start", type=int, help="number of the first output frame (default: the "
                   "remap's first target frame, so that files are numbered as the target; another "
                   "number renumbers, and says so)")
    p.add_argument("--place", choices=("source", "target"), default="source",
                   help="source: each frame where it was filmed (a pure retime copies EXR pixels "
                        "as they are); target: moved and scaled so that the source skeleton's root "
                        "and size land on the target's, over a smoothed path, the display window "
                        "the target's image")
    p.add_argument("--frames", type=values.frame_list, metavar="FRAMES",
                   help="only these output frames (a farm chunk): 1001-1100, 1001-1100x2 (every "
                        "second) or 1001,1005,1010-1020")
    p.add_argument("--compression", type=values.compression, metavar="NAME", help="EXR compression (default: keep an EXR source's, else zip)")
    p.add_argument("--float", action="store_true", help="32-bit float instead of half when re-encoding")
    p.add_argument("--transition", choices=("cut", "crossfade", "flow"), default="cut",
                   help="at jumps: cut, crossfade, or flow (optical-flow blend of both sides)")
    p.add_argument("--transition-frames", type=int, default=4, help="length of the blend, frames")
    p.add_argument("--input-colorspace", metavar="NAME",
                   help="what the footage's pixels are, overriding the source stage and the files")
    p.add_argument("--reproducible", action="store_true",
                   help="the same bytes every run (DateTime from $SOURCE_DATE_EPOCH, else 1970-01-01), "
                        "so a farm can checksum the frames")
    p.add_argument("--threads", type=values.count, metavar="N", help="frames written at once (default: "
                   "one per core)")
    p.add_argument("--follow-links", action="store_true",
                   help="write through output frames that are symbolic links out of the output "
                        "folder (default: refused)")
    p.add_argument("--output-colorspace", metavar="NAME", default="lin_rec709_scene",
                   help="what the EXRs' pixels are (an OCIO name; default lin_rec709_scene, e.g. ACEScg)")
    p.add_argument("--piz-encoder", choices=("usdsprite", "openexr"), default="usdsprite",
                   help="who encodes PIZ: usdsprite (OpenEXR's bytes, faster; OpenEXR's own with an "
                        "OpenEXR release it was not checked against) or openexr (the library's own)")
    p.add_argument("--multipart", action="store_true",
                   help="with a matte: a beauty part and a matte part instead of premultiplied RGBA")
    p.set_defaults(func=cmd_render)


def add_report_parser(sub) -> None:
    """``report``."""
    p = sub.add_parser("report", help="an HTML page (and PNG, movie) showing what the matcher "
                       "chose; two remaps of one target: a comparison")
    p.add_argument("remap", nargs="+", metavar="REMAP", help="a remap stage (two: compared side by side)")
    p.add_argument("-o", "--output", required=True, help="HTML file to write")
    p.add_argument("--png", help="also the report as one PNG image")
    p.add_argument("--movie", help="also a preview movie, target skeleton beside the assembled "
                   "frames: .webm plays in the page, .mp4 (MPEG-4 part 2) is linked")
    p.add_argument("--exr", metavar="PATTERN", help="the rendered sequence (e.g. "
                   "'exr/sprite.####.exr'): a strip of its frames through the OCIO view")
    p.add_argument("--place", choices=("source", "target"),
                   help="tiles and movie with each frame where it was filmed (source) or placed "
                        "where the target is (target, as render --place target); default: as the "
                        "--exr frames were rendered, else source")
    p.set_defaults(func=cmd_report)
