"""``usdsprite import bvh | keypoints | usdskel``: skeleton stages from motion capture, detector keypoints and DCC rigs."""

from __future__ import annotations

from pathlib import Path

from usdsprite import errors
from usdsprite.cli import common, values


def cmd_import_bvh(args) -> None:
    from usdsprite.importers import import_bvh
    notes: dict = {}
    seq = import_bvh(args.file, common.orbit_camera(args), fps=args.fps, joint_map=common.joint_map(args),
                     first_frame=args.first_frame, frame_range=args.range,
                     max_memory=args.max_memory, notes=notes)
    common.write_stage(seq, args)
    if "range_cut" in notes:
        a, b = notes["range_cut"]
        common.say(args, f"  --range {args.range[0]}-{args.range[1]} runs past the file: imported "
                         f"its frames {a}-{b}")


def cmd_import_keypoints(args) -> None:
    from usdsprite.importers import import_coco, import_openpose
    fps, size = args.fps, args.image_size
    if args.footage:
        from usdsprite.formats.media import open_footage
        foot = open_footage(args.footage)
        size = size or foot.size
        if fps is None and foot.kind == "video":  # an image sequence has no rate of its own
            fps = foot.fps
            common.say(args, f"frame rate {fps:g} fps from {args.footage}")
    assumed = fps is None
    if assumed:
        fps = 30.0
    kind = args.format or ("openpose" if Path(args.path).is_dir() else "coco")
    notes: dict = {}
    if kind == "openpose":
        if args.video:
            raise errors.UsageError("--video applies to --format coco only")
        seq = import_openpose(args.path, fps=fps, image_size=size, person=args.person,
                              repair_swaps=not args.keep_swaps, notes=notes)
    else:
        seq = import_coco(args.path, fps=fps, image_size=size, person=args.person,
                          video=args.video, repair_swaps=not args.keep_swaps, notes=notes)
    shift = 0
    if args.first_frame is not None:
        shift = args.first_frame - int(seq.frames[0])
        seq = seq.renumbered(args.first_frame)
    common.write_stage(seq, args)
    common.say(args, f"  {seq.empty_summary()}")
    swaps = {g: f for g, f in notes.get("side_swaps", {}).items() if len(f)}
    if swaps:
        from usdsprite.core.skeleton import format_ranges, ranges_of
        common.say(args, "  left and right put back (the detector's swaps; --keep-swaps to keep them): "
             + "; ".join(f"{g} at {len(f)} frames ({format_ranges(ranges_of(f + shift))})"
                         for g, f in swaps.items()))
    if assumed:
        common.say(args, "  assumed 30 fps (keypoint files carry no rate; most plates are 24 or 23.976): "
                   "give --fps, or --footage VIDEO to take the video's")


def cmd_import_usdskel(args) -> None:
    from usdsprite.importers import import_usdskel
    camera = args.camera or common.orbit_camera(args)
    seq = import_usdskel(args.file, camera=camera, image_size=args.image_size,
                         joint_map=common.joint_map(args), skeleton=args.skeleton, fps=args.fps)
    common.write_stage(seq, args)


def add_parsers(sub) -> None:
    """``import`` and its kinds."""
    imp = sub.add_parser("import", help="make a skeleton stage from mocap, keypoints or a DCC rig")
    isub = imp.add_subparsers(dest="kind", required=True, metavar="KIND")

    p = isub.add_parser("bvh", help="BVH motion capture seen through a camera")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="skeleton stage to write (.usda/.usdc)")
    common.camera_options(p)
    p.add_argument("--fps", type=values.positive, help="resample to this frame rate (default: the file's)")
    p.add_argument("--joint-map", help="JSON joint map for a rig usdsprite does not know")
    p.add_argument("--first-frame", type=int, default=0, help="number of the first output frame")
    p.add_argument("--range", type=values.frame_range, metavar="FIRST-LAST",
                   help="BVH frames to use (0-based, inclusive, before resampling)")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse a file that would need more than "
                   "this (8G, 512M; default: what the system has available)")
    p.set_defaults(func=cmd_import_bvh)

    p = isub.add_parser("keypoints", help="2D detector keypoints (OpenPose folder or COCO JSON)")
    p.add_argument("path", help="folder of OpenPose *.json files, or a COCO keypoint JSON")
    p.add_argument("--format", choices=("openpose", "coco"),
                   help="default: openpose for a folder, coco for a JSON file")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--fps", type=values.positive, help="frame rate of the footage (default: --footage's, "
                   "else 30, said when assumed)")
    p.add_argument("--footage", metavar="VIDEO|PATTERN", help="the footage the keypoints were "
                   "detected on: its frame rate (and size) are used")
    p.add_argument("--image-size", type=values.image_size, metavar="WxH", help="footage size (default: --footage's, "
                   "the file's, or the keypoints' extent)")
    p.add_argument("--person", type=int, help="track id, or index in the first frame, of the person to follow")
    p.add_argument("--video", help="COCO files with several videos: which one")
    p.add_argument("--first-frame", type=int, help="renumber frames to start here")
    p.add_argument("--keep-swaps", action="store_true",
                   help="keep single frames whose legs or arms the detector gave left for right "
                        "(default: put them back)")
    p.set_defaults(func=cmd_import_keypoints)

    p = isub.add_parser("usdskel", help="a 3D UsdSkel animation from a DCC, projected to 2D")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--camera", metavar="PRIM", help="a UsdGeom.Camera in the file, e.g. /World/cam")
    common.camera_options(p)
    p.add_argument("--skeleton", metavar="PRIM", help="which Skeleton, when the file has several")
    p.add_argument("--joint-map", help="JSON joint map for a rig usdsprite does not know")
    p.add_argument("--fps", type=values.positive, help="resample to this frame rate")
    p.set_defaults(func=cmd_import_usdskel)
