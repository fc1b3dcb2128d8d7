"""The ``usdsprite`` command line.

Exceptions become exit codes here and only here (see :mod:`usdsprite.errors`):
a user sees one line naming the file, prim and frame, and a traceback only
with ``--traceback``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import shlex
import sys
from pathlib import Path

import usdsprite
from usdsprite import errors
from usdsprite.core.projection import PROJECTIONS, VIEWS, OrbitCamera


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"image size {text!r} must be positive")
    return w, h


def _range(text: str) -> tuple[int, int]:
    try:
        a, _, b = text.partition("-")
        return int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FIRST-LAST such as 0-120, got {text!r}") from None


_FRAME_ITEM = re.compile(r"(-?\d+)(?:-(-?\d+)(?:x(\d+))?)?")


def frame_list(text: str) -> list[int]:
    """Frames as farm managers and ``oiiotool --frames`` give them: ``1001-1100``,
    ``1001-1100x2`` (every second), ``1001,1005,1010-1020``; sorted, each once."""
    frames: set[int] = set()
    for item in text.split(","):
        m = _FRAME_ITEM.fullmatch(item.strip())
        if not m:
            raise argparse.ArgumentTypeError(
                f"expected frames such as 1001-1100, 1001-1100x2 or 1001,1005,1010-1020, got {text!r}")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3) or 1)
        if b < a or step < 1:
            raise argparse.ArgumentTypeError(f"{item.strip()!r}: the last frame comes before the "
                                             "first, or the step is 0")
        if (b - a) // step > 10_000_000:
            raise argparse.ArgumentTypeError(f"{item.strip()!r}: more than 10 million frames")
        frames.update(range(a, b + 1, step))
    return sorted(frames)


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return v


def _camera_options(p: argparse.ArgumentParser, default_size=(1920, 1080)) -> None:
    g = p.add_argument_group("camera")
    g.add_argument("--view", choices=sorted(VIEWS), help="named view (sets azimuth and elevation)")
    g.add_argument("--azimuth", type=float, help="degrees about the up axis; 0 = front (default 0)")
    g.add_argument("--elevation", type=float, help="degrees above the horizon (default 0)")
    g.add_argument("--projection", choices=PROJECTIONS, default="orthographic")
    g.add_argument("--fov", type=_positive, default=40.0, help="vertical field of view, degrees (perspective)")
    g.add_argument("--image-size", type=_size, default=default_size, metavar="WxH",
                   help=f"image size in pixels (default {default_size[0]}x{default_size[1]})")


def _orbit_camera(args) -> OrbitCamera:
    az, el = VIEWS.get(args.view, (0.0, 0.0))
    if args.azimuth is not None:
        az = args.azimuth
    if args.elevation is not None:
        el = args.elevation
    return OrbitCamera(az, el, args.projection, tuple(args.image_size), args.fov)


def _joint_map(args):
    if not getattr(args, "joint_map", None):
        return None
    from usdsprite.core.rigs import load_joint_map
    return load_joint_map(args.joint_map)


def _write(seq, args, footage=None) -> None:
    from usdsprite.formats.usdskel import write_skeleton_stage
    write_skeleton_stage(seq, args.output, footage=footage, provenance={"command": args.command_line})
    _say(args, f"wrote {args.output} ({seq.n_frames} frames, {seq.frames[0]}-{seq.frames[-1]}, "
               f"{seq.fps:g} fps)")


@contextlib.contextmanager
def _progress(args, label: str, total: int | None = None):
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


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text)


def cmd_import_bvh(args) -> None:
    from usdsprite.importers import import_bvh
    seq = import_bvh(args.file, _orbit_camera(args), fps=args.fps, joint_map=_joint_map(args),
                     first_frame=args.first_frame, frame_range=args.range,
                     max_memory=args.max_memory)
    _write(seq, args)


def cmd_import_keypoints(args) -> None:
    from usdsprite.importers import import_coco, import_openpose
    fps, size = args.fps, args.image_size
    if args.footage:
        from usdsprite.formats.footage import open_footage
        foot = open_footage(args.footage)
        size = size or foot.size
        if fps is None and foot.kind == "video":  # an image sequence has no rate of its own
            fps = foot.fps
            _say(args, f"frame rate {fps:g} fps from {args.footage}")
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
    _write(seq, args)
    _say(args, f"  {seq.empty_summary()}")
    swaps = {g: f for g, f in notes.get("side_swaps", {}).items() if len(f)}
    if swaps:
        from usdsprite.core.skeleton import format_ranges, ranges_of
        _say(args, "  left and right put back (the detector's swaps; --keep-swaps to keep them): "
             + "; ".join(f"{g} at {len(f)} frames ({format_ranges(ranges_of(f + shift))})"
                         for g, f in swaps.items()))
    if assumed:
        _say(args, "  assumed 30 fps (keypoint files carry no rate; most plates are 24 or 23.976): "
                   "give --fps, or --footage VIDEO to take the video's")


def cmd_import_usdskel(args) -> None:
    from usdsprite.importers import import_usdskel
    camera = args.camera or _orbit_camera(args)
    seq = import_usdskel(args.file, camera=camera, image_size=args.image_size,
                         joint_map=_joint_map(args), skeleton=args.skeleton, fps=args.fps)
    _write(seq, args)


def cmd_export_keypoints(args) -> None:
    from usdsprite.formats.openpose import write_folder
    from usdsprite.formats.usdskel import read_skeleton_stage
    seq, _ = read_skeleton_stage(args.file)
    files = write_folder(seq, args.output, prefix=args.prefix or Path(args.file).stem)
    _say(args, f"wrote {len(files)} OpenPose files to {args.output}")


def _remap_and_footage(path):
    from usdsprite.formats.remap import read_remap_stage, source_footage
    remap = read_remap_stage(path)
    return remap, source_footage(remap)


def cmd_export_otio(args) -> None:
    from usdsprite.formats.timeline import write_timeline
    remap, footage = _remap_and_footage(args.remap)
    write_timeline(remap, footage, args.output, args.format)
    _say(args, f"wrote {args.output} ({len(remap.target_frames)} frames, {args.format})")


def cmd_export_nuke(args) -> None:
    from usdsprite.formats.nuke import write_nuke
    remap, footage = _remap_and_footage(args.remap)
    write_nuke(remap, footage, args.output, args.format, args.first_frame)
    _say(args, f"wrote {args.output} ({len(remap.target_frames)} keys, {args.format})")


def cmd_inspect(args) -> None:
    from usdsprite.formats.usdcheck import format_inspection, inspect_file
    info = inspect_file(args.file)
    print(json.dumps(info, indent=2) if args.json else format_inspection(info))


def cmd_check(args) -> None:
    from usdsprite.formats.usdcheck import check_file
    problems = check_file(args.file)
    if problems:
        raise errors.CheckFailed(problems, path=args.file)
    _say(args, f"{args.file}: no problems found")


def _pin(text: str) -> tuple[int, int]:
    try:
        t, s = text.split("=")
        return int(t), int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TARGET=SOURCE frames such as 1001=57, got {text!r}") from None


def _weight(text: str) -> tuple[str, float]:
    try:
        j, w = text.split("=")
        return j, float(w)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected JOINT=WEIGHT such as l_ankle=0, got {text!r}") from None


#: Settings given as repeatable options, with their parser and metavar.
_REPEATED = {"pins": ("--pin", _pin, "T=S"), "exclude": ("--exclude", _range, "FIRST-LAST"),
             "joint_weights": ("--weight", _weight, "JOINT=W")}


def _settings_options(p: argparse.ArgumentParser) -> None:
    """One option per MatchSettings field, help from the field's documentation."""
    import dataclasses

    from usdsprite.match import MatchSettings
    g = p.add_argument_group("match settings (defaults in brackets)")
    for f in dataclasses.fields(MatchSettings):
        doc = f.metadata["doc"]
        if f.name in _REPEATED:
            flag, kind, metavar = _REPEATED[f.name]
            g.add_argument(flag, dest=f"set_{f.name}", type=kind, action="append", metavar=metavar,
                           help=f"{doc} (repeatable)")
        elif isinstance(f.default, bool):
            g.add_argument(f"--{f.name.replace('_', '-')}", dest=f"set_{f.name}",
                           action=argparse.BooleanOptionalAction, help=f"{doc} [{f.default}]")
        else:
            g.add_argument(f"--{f.name.replace('_', '-')}", dest=f"set_{f.name}", type=type(f.default),
                           metavar=type(f.default).__name__.upper(), help=f"{doc} [{f.default}]")


def _settings_from(args):
    from usdsprite.match import MatchSettings
    changes = {k[4:]: v for k, v in vars(args).items() if k.startswith("set_") and v is not None}
    return MatchSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()})


def _check_outputs(*paths) -> None:
    """Every output can be written: its folder exists and takes files, it is not a folder."""
    from usdsprite.formats.files import check_writable_dir
    for path in paths:
        if not path:
            continue
        path = Path(path)
        if path.is_dir():
            raise errors.OutputError("output path is a folder, not a file", path=path)
        check_writable_dir(path.parent if str(path.parent) else Path("."), path)


def _hold_layer(path, into: list) -> None:
    """``path``'s layer parsed and held in ``into``; a failure is left to the read that
    follows, which says it in one line."""
    from usdsprite.formats.usdskel import open_layer
    try:
        into.append(open_layer(path))
    except Exception:  # noqa: BLE001 - reading the stage raises it again, properly
        pass


def _warm_matcher() -> None:
    from usdsprite.match.matcher import warm_up
    warm_up()


def cmd_match(args) -> None:
    import threading

    from usdsprite.formats.remap import write_remap_json, write_remap_stage
    from usdsprite.formats.usdskel import open_layer, read_skeleton_stage
    from usdsprite.match.review import review_remap
    settings = _settings_from(args)
    _check_outputs(args.output, args.json)  # before a long match, not after
    # numba and the matcher's cached kernels load (0.15 s and 0.4 s) while USD parses the
    # stages, which lets go of the interpreter; imported here, after USD's modules, so that
    # no two threads load libraries at once
    warm = threading.Thread(target=_warm_matcher, daemon=True)
    warm.start()
    # both parsed at once (held: the remap references the source, so it is parsed once);
    # the target, the smaller, is read while the source is still being parsed
    source_layer = []
    parse = threading.Thread(target=_hold_layer, args=(args.source, source_layer), daemon=True)
    parse.start()
    try:
        target_layer = open_layer(args.target)
        target, target_footage = read_skeleton_stage(args.target)
    except errors.UsdSpriteError:
        parse.join()
        read_skeleton_stage(args.source)  # of two bad stages the source is said first
        raise
    parse.join()
    source, source_footage = read_skeleton_stage(args.source)
    warm.join()
    from usdsprite.match import match
    if source_footage is None and target_footage is not None:
        print("usdsprite: warning: the source records no footage and the target does: are "
              "--source and --target swapped? (render assembles the source's footage) "
              f"[{args.source}]", file=sys.stderr)
    try:
        with _progress(args, "matching", target.n_frames * (2 if settings.refine else 1)) as progress:
            result = match(source, target, settings, max_memory=args.max_memory, progress=progress)
    except errors.MatchError as exc:
        exc.path = exc.path or f"{args.source} -> {args.target}"
        raise
    if args.json:  # both or neither: the JSON is renamed into place only once the stage is
        from usdsprite.formats.files import atomic_output
        with atomic_output(args.json) as tmp:
            try:
                write_remap_json(result, tmp)
            except errors.OutputError as exc:
                exc.path = str(args.json)  # the user's name, not the temporary's
                raise
            write_remap_stage(result, args.source, args.target, args.output, command=args.command_line)
    else:
        write_remap_stage(result, args.source, args.target, args.output, command=args.command_line)
    del source_layer, target_layer
    st = result.stats
    review = review_remap(result.target_frames, result.source_index, result.cost, source,
                          result.settings.as_dict(), st["fallback_frames"])
    for warning in review.warnings:
        print(f"usdsprite: warning: {warning} [{args.output}]", file=sys.stderr)
    _say(args, f"wrote {args.output}" + (f" and {args.json}" if args.json else "")
         + f": {len(result.target_frames)} target frames from {review.used} "
         f"source frames, {st['jumps']} jumps, longest freeze {st['longest_freeze']}, "
         f"{st['stutters']} stutters" + (f", {len(st['fallback_frames'])} frames without usable joints"
                                         if st["fallback_frames"] else ""))


def _box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,W,H in pixels such as 600,100,300,800, "
                                         f"got {text!r}") from None
    return x, y, w, h


def _key(text: str) -> tuple[int, str]:
    frame, sep, path = text.partition("=")
    try:
        return int(frame), path
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FRAME=FILE such as 120=fix.json, got {text!r}") from None


def cmd_track(args) -> None:
    import dataclasses
    import os

    from usdsprite.track import TrackSettings, summarise_flags, track_footage
    settings = TrackSettings(window=args.window, levels=args.levels, fb_threshold=args.fb_threshold,
                             model=args.model, mirror=not args.no_mirror)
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
    with _progress(args, "tracking") as progress:
        result = track_footage(args.footage, args.init, keys, occluded, settings,
                               args.first_frame, args.fps, args.init_frame, progress, args.init_box,
                               args.colorspace, args.max_memory)
    out_dir = Path(args.output).resolve().parent
    footage = dataclasses.replace(result.footage, path=os.path.relpath(Path(args.footage).resolve(), out_dir))
    if args.matte:
        from usdsprite.track import write_mattes
        pattern = write_mattes(args.footage, result.sequence, args.matte, args.first_frame, args.fps)
        footage = dataclasses.replace(footage, matte_path=os.path.relpath(Path(pattern).resolve(), out_dir))
        _say(args, f"wrote mattes {pattern}")
    from usdsprite.formats.usdskel import write_skeleton_stage
    seq = result.sequence
    write_skeleton_stage(seq, args.output, footage=footage,
                         provenance={"command": args.command_line, "track": settings.as_dict()})
    _say(args, f"wrote {args.output} ({seq.n_frames} frames {seq.frames[0]}-{seq.frames[-1]}, "
               f"{seq.image_size[0]}x{seq.image_size[1]}, {seq.fps:g} fps)")
    if result.stats:
        _say(args, f"landmarks ({settings.model}) used for {100 * result.stats['model_share']:.1f} % "
                   f"of joint-frames, {result.stats['side_swaps']} left/right swaps of the model's "
                   "put back" if result.stats["model_share"] else
             f"the landmark model ({settings.model}) does not read this figure: tracked by the "
             "flow alone")
    lines = summarise_flags(result.flagged)
    if lines:
        _say(args, "needs a look (lost, or forward-backward error over "
                   f"{settings.fb_threshold:g} px):")
        for line in lines:
            _say(args, f"  {line}")


def cmd_annotate(args) -> None:
    from usdsprite.annotate.server import Annotator, serve
    app = Annotator(args.footage, args.output, args.first_frame, args.fps)
    server = serve(app, args.port)
    host, port = server.server_address[:2]
    print(f"annotating {args.footage} ({len(app.footage.frames)} frames): open "
          f"http://{host}:{port}/?token={app.token} "
          f"- saves to {args.output}/, then: usdsprite track {args.footage} --annotations {args.output} "
          "-o SOURCE.usda (Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    finally:
        server.server_close()


def cmd_render(args) -> None:
    from usdsprite.render import RenderSettings, render
    settings = RenderSettings(start=args.start, compression=args.compression, half=not args.float,
                              transition=args.transition, transition_frames=args.transition_frames,
                              multipart=args.multipart, reproducible=args.reproducible,
                              follow_links=args.follow_links,
                              input_colorspace=args.input_colorspace,
                              output_colorspace=args.output_colorspace)
    with _progress(args, "rendering") as progress:
        render(args.remap, args.output, settings, args.frames, say=lambda t: _say(args, t),
               threads=args.threads, progress=progress)


def cmd_report(args) -> None:
    from usdsprite.report import build_comparison, build_report
    if len(args.remap) > 2:
        raise errors.UsageError("report takes one remap, or two to compare")
    if len(args.remap) == 2:
        if args.movie or args.exr:
            raise errors.UsageError("--movie and --exr are for the report of one remap")
        out = build_comparison(*args.remap, args.output, png=args.png)
    else:
        out = build_report(args.remap[0], args.output, png=args.png, movie=args.movie, exr=args.exr)
    for kind, path in out.items():
        _say(args, f"wrote {kind} {path}")


def cmd_batch(args) -> int:
    from usdsprite.batch import run_batch, table
    tls = {k: getattr(args, k) for k in ("tls_ca_file", "tls_cert", "tls_key") if getattr(args, k)}
    if tls and not args.scheduler:
        raise errors.UsageError("--tls-ca-file, --tls-cert and --tls-key are for --scheduler "
                                "(the local cluster makes its own TLS credentials)")
    if args.dashboard and args.scheduler:
        raise errors.UsageError("--dashboard is for the local cluster (a scheduler of your own "
                                "serves its dashboard where it was started)")
    with _progress(args, "batch") as progress:  # on a terminal; failures are said anyway
        results = run_batch(args.manifest, args.scheduler, say=lambda t: _say(args, t), tls=tls,
                            worker_logs=args.traceback, dashboard=args.dashboard,
                            progress=progress)
    print(table(results))
    return errors.EXIT_OK if all(r.status == "done" for r in results) else errors.EXIT_BATCH


def cmd_demo(args) -> None:
    from usdsprite.demo import run_demo
    run_demo(Path(args.output), say=lambda text: _say(args, text))


EXAMPLES = {
    "import bvh": "usdsprite import bvh mocap/walk.bvh -o walk.usda --fps 24 --view three-quarter",
    "import keypoints": "usdsprite import keypoints detections/sh020 --format openpose --footage "
                        "plates/sh020.####.exr --fps 23.976 -o sh020_target.usda",
    "import usdskel": "usdsprite import usdskel rig_anim.usdc -o target.usda --camera /World/cam",
    "export keypoints": "usdsprite export keypoints source.usda -o openpose_json/",
    "export otio": "usdsprite export otio remap.usda -o retime.otio",
    "export nuke": "usdsprite export nuke remap.usda -o retime.nk --first-frame 1001",
    "track": "usdsprite track plates/sh010.####.exr -o source.usda --matte mattes/",
    "annotate": "usdsprite annotate plates/sh010.####.exr -o annotations",
    "match": "usdsprite match --source source.usda --target target.usda -o remap.usda --json remap.json",
    "render": "usdsprite render remap.usda -o out/sprite.####.exr --frames 1001-1050",
    "report": "usdsprite report remap.usda -o report.html --exr 'exr/sprite.####.exr' --movie preview.webm",
    "batch": "usdsprite batch shots.toml --scheduler tls://farm:8786 --tls-ca-file ca.pem "
             "--tls-cert me.pem --tls-key me.key",
    "inspect": "usdsprite inspect source.usda",
    "check": "usdsprite check remap.usda",
    "demo": "usdsprite demo -o out/demo",
}



class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's default in its help (unless it says it already, or there is none)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if (action.option_strings and "default" not in text and f"({default})" not in text
                and default not in (None, False, True)
                and default is not argparse.SUPPRESS and not isinstance(default, (list, tuple))):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse, with the closest option suggested for a misspelt one (as Python 3.14's
    ``suggest_on_error`` does; this runs on 3.11)."""

    def error(self, message):
        import difflib
        words = re.findall(r"(--?[\w-]+)", message.split(":", 1)[-1]) if "unrecognized" in message else []
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        hint = ""
        if words:
            known = sorted(_all_options(self._root()))
            near = difflib.get_close_matches(words[0], known, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]}?)" if near else ""
        elif choice:
            options = re.findall(r"'?([\w-]+)'?", choice.group(2))
            near = difflib.get_close_matches(choice.group(1), options, n=1, cutoff=0.5)
            hint = f" (did you mean {near[0]}?)" if near else ""
        # one line (the usage block would make it several): what is wrong, and where help is
        self.exit(errors.EXIT_USAGE, f"{self.prog}: error: {message}{hint} "
                                   f"(see {self.prog} --help)\n")

    def _root(self):
        return getattr(self, "_usdsprite_root", self)


def _all_options(parser) -> set[str]:
    out = set(parser._option_string_actions)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                out |= _all_options(child)
    return out


def _finish_parsers(parser, path=()) -> None:
    """Give every command the formatter, its example and a link to the root (suggestions)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                key = " ".join((*path, name))
                child.formatter_class = _HelpFormatter
                child._usdsprite_root = parser._root()
                if key in EXAMPLES:
                    child.epilog = f"example:\n  {EXAMPLES[key]}"
                _finish_parsers(child, (*path, name))


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="usdsprite", description="Articulated video sprites for USD pipelines.",
                     formatter_class=_HelpFormatter)
    parser.add_argument("--version", action="version", version=f"usdsprite {usdsprite.__version__}")
    parser.add_argument("--traceback", action="store_true", help="show the full traceback on errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    imp = sub.add_parser("import", help="make a skeleton stage from mocap, keypoints or a DCC rig")
    isub = imp.add_subparsers(dest="kind", required=True, metavar="KIND")

    p = isub.add_parser("bvh", help="BVH motion capture seen through a camera")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="skeleton stage to write (.usda/.usdc)")
    _camera_options(p)
    p.add_argument("--fps", type=_positive, help="resample to this frame rate (default: the file's)")
    p.add_argument("--joint-map", help="JSON joint map for a rig usdsprite does not know")
    p.add_argument("--first-frame", type=int, default=0, help="number of the first output frame")
    p.add_argument("--range", type=_range, metavar="FIRST-LAST",
                   help="BVH frames to use (0-based, inclusive, before resampling)")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse a file that would need more than "
                   "this (8G, 512M; default: what the system has available)")
    p.set_defaults(func=cmd_import_bvh)

    p = isub.add_parser("keypoints", help="2D detector keypoints (OpenPose folder or COCO JSON)")
    p.add_argument("path", help="folder of OpenPose *.json files, or a COCO keypoint JSON")
    p.add_argument("--format", choices=("openpose", "coco"),
                   help="default: openpose for a folder, coco for a JSON file")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--fps", type=_positive, help="frame rate of the footage (default: --footage's, "
                   "else 30, said when assumed)")
    p.add_argument("--footage", metavar="VIDEO|PATTERN", help="the footage the keypoints were "
                   "detected on: its frame rate (and size) are used")
    p.add_argument("--image-size", type=_size, metavar="WxH", help="footage size (default: --footage's, "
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
    _camera_options(p)
    p.add_argument("--skeleton", metavar="PRIM", help="which Skeleton, when the file has several")
    p.add_argument("--joint-map", help="JSON joint map for a rig usdsprite does not know")
    p.add_argument("--fps", type=_positive, help="resample to this frame rate")
    p.set_defaults(func=cmd_import_usdskel)

    exp = sub.add_parser("export", help="write skeletons for other tools")
    esub = exp.add_subparsers(dest="kind", required=True, metavar="KIND")
    p = esub.add_parser("keypoints", help="OpenPose BODY_25 JSON, one file per frame")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="folder to write")
    p.add_argument("--format", choices=("openpose",), default="openpose")
    p.add_argument("--prefix", help="file name prefix (default: the stage's name)")
    p.set_defaults(func=cmd_export_keypoints)
    p = esub.add_parser("otio", help="the retime as an OpenTimelineIO timeline (or a CMX 3600 EDL)")
    p.add_argument("remap", help="remap stage written by `usdsprite match`")
    p.add_argument("-o", "--output", required=True, help="timeline to write (.otio, .edl)")
    p.add_argument("--format", choices=("otio", "edl"), default="otio", help="default otio")
    p.set_defaults(func=cmd_export_otio)
    p = esub.add_parser("nuke", help="the retime as a Nuke Read + TimeWarp (or a .chan curve)")
    p.add_argument("remap", help="remap stage written by `usdsprite match`")
    p.add_argument("-o", "--output", required=True, help="script to write (.nk, .chan)")
    p.add_argument("--format", choices=("nk", "chan"), default="nk", help="default nk")
    p.add_argument("--first-frame", type=int, help="renumber the target frames to start here "
                                                  "(default: the remap's own, 1001 for the demo)")
    p.set_defaults(func=cmd_export_nuke)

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
    p.add_argument("--colorspace", metavar="NAME",
                   help="what the footage's pixels are (an OCIO name: sRGB, linear, ACEScg, ...); "
                        "default: what the files declare, sRGB for a video")
    p.add_argument("--init-box", type=_box, metavar="X,Y,W,H",
                   help="without --init: the person to track, when the first frame has several")
    p.add_argument("--annotations", metavar="DIR", help="what `usdsprite annotate` saved: init, "
                                                       "corrections and occlusions")
    p.add_argument("--init-frame", type=int, help="the frame INIT shows, if the file does not say")
    p.add_argument("--key", type=_key, action="append", metavar="FRAME=FILE",
                   help="a correction: the joints on another frame (repeatable)")
    p.add_argument("--occluded", action="append", metavar="JOINT:FIRST-LAST",
                   help="frames where a joint (or, without JOINT:, the body) is hidden (repeatable)")
    p.add_argument("-o", "--output", required=True, help="source skeleton stage to write")
    p.add_argument("--matte", metavar="DIR", help="also write an alpha matte of the person per frame "
                                                  "(GrabCut seeded from the skeleton) as DIR/matte.####.png")
    p.add_argument("--first-frame", type=int, default=0, help="number of a video's first frame")
    p.add_argument("--fps", type=_positive, help="frame rate (default: the video's, or 24)")
    p.add_argument("--window", type=int, default=21, help="Lucas-Kanade window, pixels")
    p.add_argument("--levels", type=int, default=3, help="pyramid levels")
    p.add_argument("--fb-threshold", type=_positive, default=1.0,
                   help="forward-backward error that flags a joint, pixels")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("annotate", help="a page on 127.0.0.1 to click joints and mark occlusions")
    p.add_argument("footage", help="video, or image sequence such as plates/plate.####.exr")
    p.add_argument("-o", "--output", default="annotations", help="folder to save in")
    p.add_argument("--port", type=int, default=8765, help="port on 127.0.0.1 (0: any free one)")
    p.add_argument("--first-frame", type=int, default=0, help="number of a video's first frame")
    p.add_argument("--fps", type=_positive, help="frame rate (default: the video's, 24 for a sequence)")
    p.set_defaults(func=cmd_annotate)

    p = sub.add_parser("match", help="pick a source frame for every target frame")
    p.add_argument("--source", required=True, help="source skeleton stage (from footage)")
    p.add_argument("--target", required=True, help="target skeleton stage")
    p.add_argument("-o", "--output", required=True, help="remap stage to write (.usda/.usdc)")
    p.add_argument("--json", help="also write the remap as JSON here")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse a match that would need more "
                   "than this (8G, 512M; default: what the system has available)")
    _settings_options(p)
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("render", help="assemble the EXR sequence of a remap from the source footage")
    p.add_argument("remap", help="remap stage written by `usdsprite match`")
    p.add_argument("-o", "--output", required=True, help="frame pattern: out/sprite.####.exr, %%04d or $F4")
    p.add_argument("--start", type=int, default=1001, help="number of the first output frame (1001)")
    p.add_argument("--frames", type=frame_list, metavar="FRAMES",
                   help="only these output frames (a farm chunk): 1001-1100, 1001-1100x2 (every "
                        "second) or 1001,1005,1010-1020")
    p.add_argument("--compression", help="EXR compression (default: keep an EXR source's, else zip)")
    p.add_argument("--float", action="store_true", help="32-bit float instead of half when re-encoding")
    p.add_argument("--transition", choices=("cut", "crossfade", "flow"), default="cut",
                   help="at jumps: cut, crossfade, or flow (optical-flow blend of both sides)")
    p.add_argument("--transition-frames", type=int, default=4, help="length of the blend, frames")
    p.add_argument("--input-colorspace", metavar="NAME",
                   help="what the footage's pixels are, overriding the source stage and the files")
    p.add_argument("--reproducible", action="store_true",
                   help="the same bytes every run (DateTime from $SOURCE_DATE_EPOCH, else 1970-01-01), "
                        "so a farm can checksum the frames")
    p.add_argument("--threads", type=_count, metavar="N", help="frames written at once (default: "
                   "one per core)")
    p.add_argument("--follow-links", action="store_true",
                   help="write through output frames that are symbolic links out of the output "
                        "folder (default: refused)")
    p.add_argument("--output-colorspace", metavar="NAME", default="lin_rec709_scene",
                   help="what the EXRs' pixels are (an OCIO name; default lin_rec709_scene, e.g. ACEScg)")
    p.add_argument("--multipart", action="store_true",
                   help="with a matte: a beauty part and a matte part instead of premultiplied RGBA")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("report", help="an HTML page (and PNG, movie) showing what the matcher "
                       "chose; two remaps of one target: a comparison")
    p.add_argument("remap", nargs="+", metavar="REMAP", help="a remap stage (two: compared side by side)")
    p.add_argument("-o", "--output", required=True, help="HTML file to write")
    p.add_argument("--png", help="also the report as one PNG image")
    p.add_argument("--movie", help="also a preview movie, target skeleton beside the assembled "
                   "frames: .webm plays in the page, .mp4 (MPEG-4 part 2) is linked")
    p.add_argument("--exr", metavar="PATTERN", help="the rendered sequence (e.g. "
                   "'exr/sprite.####.exr'): a strip of its frames through the OCIO view")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("batch", help="run the shots of a TOML manifest on a Dask cluster")
    p.add_argument("manifest")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. "
                   "tls://farm:8786 (default: a local cluster of 2 worker processes, TLS with "
                   "credentials made for the run)")
    p.add_argument("--tls-ca-file", metavar="PEM", help="with a tls:// --scheduler: the CA the "
                   "scheduler's certificate is signed by")
    p.add_argument("--tls-cert", metavar="PEM", help="with a tls:// --scheduler: this client's "
                   "certificate")
    p.add_argument("--tls-key", metavar="PEM", help="with a tls:// --scheduler: this client's key")
    p.add_argument("--dashboard", action="store_true", help="serve Dask's pages (the dashboard, "
                   "if bokeh is installed) for the local cluster on a free 127.0.0.1 port")
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("inspect", help="joints, frames, fps, footage and visibility of a stage")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("check", help="validate a stage with USD's validators and usdsprite's checks")
    p.add_argument("file")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("demo", help="run the whole pipeline on the samples shipped with usdsprite")
    p.add_argument("-o", "--output", default="out/demo", help="folder for the outputs (default out/demo)")
    p.set_defaults(func=cmd_demo)
    _finish_parsers(parser)
    return parser


#: Commands whose process exits the ordinary way: ``batch`` starts Dask, whose clean-up
#: (its workers, their scratch folders) runs when the interpreter exits.
TIDY_EXIT = ("batch",)


def run() -> None:
    """The ``usdsprite`` console command: :func:`main`, then out of the process at once.

    Every output is closed and renamed into place before a command returns; what is left is
    the interpreter taking apart what the command held (a 30 MB source layer, the match's
    arrays): 0.2 s after a 54,000 x 9,000 match had written both remaps. So the process ends
    there (``os._exit``, after flushing what was printed), except for :data:`TIDY_EXIT`.
    Such a process also keeps the memory it frees for its own next blocks
    (:func:`usdsprite.core.memory.keep_freed_memory`)."""
    import os
    argv = sys.argv[1:]
    if any(a in TIDY_EXIT for a in argv):
        sys.exit(main(argv))
    from usdsprite.core.memory import keep_freed_memory
    keep_freed_memory()
    code = main(argv)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):  # the reader left, or it is closed
            pass
    os._exit(code)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's own exit (2 for a mistake, 0 for --help): returned
        return exc.code if isinstance(exc.code, int) else errors.EXIT_USAGE
    args.command_line = shlex.join(["usdsprite", *argv])
    try:
        code = args.func(args)
    except errors.CheckFailed as exc:
        for problem in exc.problems:
            print(f"{exc.path}: {problem}", file=sys.stderr)
        print(f"usdsprite: {exc}", file=sys.stderr)
        return exc.exit_code
    except errors.UsdSpriteError as exc:
        if args.traceback:
            raise
        print(f"usdsprite: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("usdsprite: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout left (`usdsprite inspect X | head`): no error
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return errors.EXIT_OK
    except Exception as exc:  # a bug: say so in one line, keep the traceback for --traceback
        if args.traceback:
            raise
        text = str(exc).strip().splitlines()
        print(f"usdsprite: internal error: {type(exc).__name__}: {text[0] if text else ''} "
              "(run with --traceback and report it)", file=sys.stderr)
        return errors.EXIT_INTERNAL
    return code if isinstance(code, int) else errors.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
