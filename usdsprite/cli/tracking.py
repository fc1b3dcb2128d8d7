"""``usdsprite track`` and ``usdsprite annotate``: source skeletons from footage."""

from __future__ import annotations

from pathlib import Path

from usdsprite import errors
from usdsprite.cli import common, values


def cmd_track(args) -> None:
    import dataclasses
    import os

    from usdsprite.track import TrackSettings, summarise_flags, track_footage
    settings = TrackSettings(window=args.window, levels=args.levels, fb_threshold=args.fb_threshold,
                             model=args.model, mirror=not args.no_mirror, detail=args.detail)
    keys, occluded = list(args.key or ()), list(args.occluded or ())
    if args.annotations:
        from usdsprite.annotate import load_annotations
        found = load_annotations(args.annotations)
        if found["init"] is None and not args.init:
            raise errors.InputError("the annotations have no init.json", path=args.annotations)
        args.init = args.init or found["init"]
        keys += [(None, k) for k in found["keys"]]
        occluded += found["occluded"]
    if not args.init and settings.model == "none":
        raise errors.UsageError("give the joints of one frame (--init FILE or --annotations DIR), "
                                "or let the person detector find them: --model blazepose-full")
    with common.progress_bar(args, "tracking") as progress:
        result = track_footage(args.footage, args.init, keys, occluded, settings,
                               args.first_frame, args.fps, args.init_frame, progress, args.init_box,
                               args.colorspace, args.max_memory)
    out_dir = Path(args.output).resolve().parent
    footage = dataclasses.replace(result.footage, path=os.path.relpath(Path(args.footage).resolve(), out_dir))
    if args.matte:
        from usdsprite.track import write_mattes
        pattern = write_mattes(args.footage, result.sequence, args.matte, args.first_frame, args.fps)
        footage = dataclasses.replace(footage, matte_path=os.path.relpath(Path(pattern).resolve(), out_dir))
        common.say(args, f"wrote mattes {pattern}")
    from usdsprite.formats.usdskel import write_skeleton_stage
    seq = result.sequence
    write_skeleton_stage(seq, args.output, footage=footage,
                         provenance={"command": args.command_line, "track": settings.as_dict()})
    common.say(args, f"wrote {args.output} ({seq.n_frames} frames {seq.frames[0]}-{seq.frames[-1]}, "
               f"{seq.image_size[0]}x{seq.image_size[1]}, {seq.fps:g} fps)")
    if result.note:
        common.say(args, result.note)
    if result.stats.get("people"):
        people = result.stats["people"]
        boxes = [",".join(f"{v:.0f}" for v in box) for box in people["boxes"]]
        common.say(args, f"the person detector found {len(boxes)} people on frame {people['frame']} "
                         f"(boxes X,Y,W,H: {'; '.join(boxes)}): tracking the most confident, the "
                         f"first; to track another, give --init-box around them (e.g. "
                         f"--init-box {boxes[1]}) or click their joints with --init")
    if result.stats.get("start_frame") is not None:
        common.say(args, f"the person detector found nobody before frame {result.stats['start_frame']}: "
                         "tracking starts there (the frames before it are tracked back from it)")
    if result.stats:
        common.say(args, f"landmarks ({settings.model}) used for {100 * result.stats['model_share']:.1f} % "
                   f"of joint-frames, {result.stats['side_swaps']} left/right swaps of the model's "
                   "put back" if result.stats["model_share"] else
             f"the landmark model ({settings.model}) does not read this figure: tracked by the "
             "flow alone")
    lines = summarise_flags(result.flagged)
    if lines:
        common.say(args, "needs a look (lost, or forward-backward error over "
                   f"{settings.fb_threshold:g} px):")
        for line in lines:
            common.say(args, f"  {line}")


def cmd_annotate(args) -> None:
    from usdsprite.annotate.server import Annotator, serve
    app = Annotator(args.footage, args.output, args.first_frame, args.fps, args.detail)
    server = serve(app, args.port)
    host, port = server.server_address[:2]
    print(f"annotating {args.footage} ({len(app.footage.frames)} frames): open "
          f"http://{host}:{port}/?token={app.token} "
          f"- saves to {args.output}/, then: usdsprite track {args.footage} --annotations {args.output} "
          + (f"--detail {args.detail} " if args.detail != "body" else "")
          + "-o SOURCE.usda (Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    finally:
        server.server_close()


def add_track_parser(sub) -> None:
    """``track``."""
    p = sub.add_parser("track", help="track the joints through footage into a source skeleton stage")
    p.add_argument("footage", help="video (mp4, mov, avi, mkv) or image sequence (frame.####.exr, "
                                   "frame.%%04d.png, frame.$F4.jpg)")
    p.add_argument("--init", help="joints on one frame: joints JSON, OpenPose JSON or stage "
                                  "(without it, with --model, the person detector finds them on "
                                  "the first frame)")
    p.add_argument("--model", default="blazepose-full",
                   choices=("none", "blazepose-lite", "blazepose-full", "blazepose-heavy"),
                   help="learned landmark model fused with the flow and the keys; none: Lucas-Kanade "
                        "and the keys alone (default blazepose-full)")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse footage whose frames would need "
                   "more than this (8G, 512M; default: what the system has available)")
    p.add_argument("--no-mirror", action="store_true",
                   help="run the model once a frame, not also on the mirrored crop (1.4-1.6 times "
                        "faster with the full model, 0.5-0.9 px more error on the treadmill clips)")
    _detail_option(p, "; joints the --init file has not start from the landmark model")
    p.add_argument("--colorspace", metavar="NAME",
                   help="what the footage's pixels are (an OCIO name: sRGB, linear, ACEScg, ...); "
                        "default: what the files declare, sRGB for a video")
    p.add_argument("--init-box", type=values.box, metavar="X,Y,W,H",
                   help="without --init: the person to track, when the first frame has several")
    p.add_argument("--annotations", metavar="DIR", help="what `usdsprite annotate` saved: init, "
                                                       "corrections and occlusions")
    p.add_argument("--init-frame", type=int, help="the frame INIT shows, if the file does not say")
    p.add_argument("--key", type=values.key, action="append", metavar="FRAME=FILE",
                   help="a correction: the joints on another frame (repeatable)")
    p.add_argument("--occluded", action="append", metavar="JOINT:FIRST-LAST",
                   help="frames where a joint (or, without JOINT:, the body) is hidden (repeatable)")
    p.add_argument("-o", "--output", required=True, help="source skeleton stage to write")
    p.add_argument("--matte", metavar="DIR", help="also write an alpha matte of the person per frame "
                                                  "(GrabCut seeded from the skeleton) as DIR/matte.####.png")
    p.add_argument("--first-frame", type=int, default=0, help="number of a video's first frame")
    p.add_argument("--fps", type=values.positive, help="frame rate (default: the video's, or 24)")
    p.add_argument("--window", type=int, default=21, help="Lucas-Kanade window, pixels")
    p.add_argument("--levels", type=int, default=3, help="pyramid levels")
    p.add_argument("--fb-threshold", type=values.positive, default=1.0,
                   help="forward-backward error that flags a joint, pixels")
    p.set_defaults(func=cmd_track)


def _detail_option(p, more: str) -> None:
    from usdsprite.core.skeleton import LEVELS
    p.add_argument("--detail", default="body", choices=LEVELS, metavar="LEVEL",
                   help="the skeleton's level: body (15 joints, the default), body+feet (heels "
                        "and big toes too) or body+feet+hands (index and thumb tips too)" + more)


def add_annotate_parser(sub) -> None:
    """``annotate``."""
    p = sub.add_parser("annotate", help="a page on 127.0.0.1 to click joints and mark occlusions")
    p.add_argument("footage", help="video, or image sequence such as plates/plate.####.exr")
    p.add_argument("-o", "--output", default="annotations", help="folder to save in")
    p.add_argument("--port", type=int, default=8765, help="port on 127.0.0.1 (0: any free one)")
    p.add_argument("--first-frame", type=int, default=0, help="number of a video's first frame")
    p.add_argument("--fps", type=values.positive, help="frame rate (default: the video's, 24 for a sequence)")
    _detail_option(p, "; the body's joints must be clicked, the others may be left to the model")
    p.set_defaults(func=cmd_annotate)
