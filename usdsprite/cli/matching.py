"""``usdsprite match``: a remap from a source and a target skeleton stage."""

from __future__ import annotations

import argparse
import sys

from usdsprite import errors
from usdsprite.cli import common, values


#: Settings given as repeatable options, with their parser and metavar.
_REPEATED = {"pins": ("--pin", values.pin, "T=[TAKE:]S"),
             "exclude": ("--exclude", values.source_range, "[TAKE:]FIRST-LAST"),
             "joint_weights": ("--weight", values.weight, "JOINT=W")}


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
    if args.steering:
        from usdsprite.steer.steering import read_steering
        if changes:
            name = sorted(changes)[0]
            flag = _REPEATED[name][0] if name in _REPEATED else f"--{name.replace('_', '-')}"
            raise errors.UsageError(f"{flag}: the steering file {args.steering} holds the match "
                                    "settings; change them there (usdsprite steer), not beside it")
        return read_steering(args.steering)
    return MatchSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()})


def _hold_layers(paths, into: list) -> None:
    """Each of ``paths``' layers parsed and held in ``into``; a failure is left to the read
    that follows, which says it in one line."""
    from usdsprite.formats.usdskel import open_layer
    for path in paths:
        try:
            into.append(open_layer(path))
        except Exception:  # noqa: BLE001 - reading the stage raises it again, properly
            pass


def _warm_matcher() -> None:
    from usdsprite.match.matcher import warm_up
    warm_up()


def cmd_match(args) -> None:
    import threading

    from usdsprite.formats.library import takes_of
    from usdsprite.formats.remap import write_remap
    from usdsprite.formats.usdskel import open_layer, read_skeleton_stage
    from usdsprite.match.review import review_remap
    settings = _settings_from(args)
    command = args.command_line
    if args.steering:  # every steered remap records the one command that makes it
        from usdsprite.steer import steering
        command = steering.command(args.source, args.target, args.output, args.steering, args.json)
    common.check_outputs(args.output, args.json)  # before a long match, not after
    # numba and the matcher's cached kernels load (0.15 s and 0.4 s) while USD parses the
    # stages, which lets go of the interpreter; imported here, after USD's modules, so that
    # no two threads load libraries at once
    warm = threading.Thread(target=_warm_matcher, daemon=True)
    warm.start()
    # the sources parsed while the target (the smaller) is read; held, so that reading the
    # takes and referencing them from the remap parse each once
    source_layers: list = []
    parse = threading.Thread(target=_hold_layers, args=(args.source, source_layers), daemon=True)
    parse.start()
    try:
        target_layer = open_layer(args.target)
        target, target_footage = read_skeleton_stage(args.target)
    except errors.UsdSpriteError:
        parse.join()
        takes_of(args.source)  # of two bad inputs the source is said first
        raise
    parse.join()
    takes = takes_of(args.source)
    warm.join()
    from usdsprite.match.takes import match_takes
    if all(t.footage is None for t in takes) and target_footage is not None:
        print("usdsprite: warning: the source records no footage and the target does: are "
              "--source and --target swapped? (render assembles the source's footage) "
              f"[{args.source[0]}]", file=sys.stderr)
    try:
        with common.progress_bar(args, "matching", target.n_frames * (2 if settings.refine else 1)) as progress:
            result, lib = match_takes([(t.ref.name, t.sequence) for t in takes], target, settings,
                                      max_memory=args.max_memory, progress=progress)
    except errors.MatchError as exc:
        exc.path = exc.path or f"{' + '.join(map(str, args.source))} -> {args.target}"
        raise
    write_remap(result, [t.ref for t in takes], args.target, args.output, command,
                target.image_size, args.json)
    del source_layers, target_layer
    st = result.stats
    _say_level(args, st.get("level", ""), target, takes)
    review = review_remap(result.target_frames, result.source_index, result.cost, lib.sequence,
                          result.settings.as_dict(), st["fallback_frames"], lib.name_of)
    for warning in review.warnings:
        print(f"usdsprite: warning: {warning} [{args.output}]", file=sys.stderr)
    used_takes = len(set(result.source_takes.tolist()))
    common.say(args, f"wrote {args.output}" + (f" and {args.json}" if args.json else "")
         + f": {len(result.target_frames)} target frames from {review.used} "
         + (f"frames of {used_takes} of {len(takes)} takes" if len(takes) > 1 else "source frames")
         + f", {st['jumps']} jumps, longest freeze {st['longest_freeze']}, "
         f"{st['stutters']} stutters" + (f", {len(st['fallback_frames'])} frames without usable joints"
                                         if st["fallback_frames"] else ""))


def _say_level(args, used: str, target, takes) -> None:
    """One line when one side has detail (feet, hands) the other lacks: what was matched on."""
    from usdsprite.core.skeleton import level_of
    for who, level in [("target", level_of(target.topology))] + [
            (f"source {t.ref.name}" if len(takes) > 1 else "source", level_of(t.sequence.topology)) for t in takes]:
        if used and level and level != used:
            print(f"usdsprite: warning: the {who}'s skeleton is {level}, the other side's {used}: "
                  f"matched on {used} alone [{args.output}]", file=sys.stderr)
            return


def add_parser(sub) -> None:
    """``match``, with one option per :class:`~usdsprite.match.MatchSettings` field."""
    p = sub.add_parser("match", help="pick a source frame for every target frame")
    p.add_argument("--source", required=True, action="append", metavar="STAGE",
                   help="source skeleton stage (tracked from footage), or a library of takes "
                        "(`usdsprite library`); repeat it for several takes, which are matched "
                        "as one source")
    p.add_argument("--target", required=True, help="target skeleton stage")
    p.add_argument("-o", "--output", required=True, help="remap stage to write (.usda/.usdc)")
    p.add_argument("--json", help="also write the remap as JSON here")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse a match that would need more "
                   "than this (8G, 512M; default: what the system has available)")
    p.add_argument("--steering", metavar="FILE", help="match with the settings of a steering file "
                   "(`usdsprite steer`'s Save: pins, excludes, weights and the rest); the remap "
                   "then records the command that remakes it byte for byte")
    _settings_options(p)
    p.set_defaults(func=cmd_match)


def cmd_library(args) -> None:
    from usdsprite.formats.library import write_library
    common.check_outputs(args.output)
    takes = write_library(args.takes, args.output, command=args.command_line)
    frames = sum(t.sequence.n_frames for t in takes)
    common.say(args, f"wrote {args.output}: {len(takes)} takes ({', '.join(t.ref.name for t in takes)}), "
                     f"{frames} frames")


def add_library_parser(sub) -> None:
    """``library``: take stages into one library stage, for ``match --source``."""
    p = sub.add_parser("library", help="make one library of takes from tracked source stages")
    p.add_argument("takes", nargs="+", metavar="TAKE", help="tracked source stages (or libraries)")
    p.add_argument("-o", "--output", required=True, help="library stage to write (.usda/.usdc)")
    p.set_defaults(func=cmd_library)


def cmd_steer(args) -> None:
    from usdsprite.steer.server import close, serve
    from usdsprite.steer.session import Session
    app = Session(args.remap, exr=args.exr, steering_path=args.steering)
    server = serve(app, args.port)
    host, port = server.server_address[:2]
    print(f"steering {args.remap} ({len(app.remap.target_frames)} target frames): open "
          f"http://{host}:{port}/?token={server.token} - Save writes {app.steering_path} and the "
          f"remap, for `usdsprite match ... --steering {app.steering_path}` (Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    finally:
        close(server)


def add_steer_parser(sub) -> None:
    """``steer``: the steering page."""
    p = sub.add_parser("steer", help="steer a match in the browser: pin, exclude, weigh, re-match, "
                                     "save and approve")
    p.add_argument("remap", help="remap stage to steer (it is rewritten on Save and Approve, the "
                                 "previous one kept as REMAP.undo.usda)")
    p.add_argument("--exr", metavar="PATTERN", help="the rendered frames (sprite.####.exr), shown "
                                                    "where the pick is still the one rendered")
    p.add_argument("--steering", metavar="FILE", help="where Save writes the steering "
                   "(default: REMAP.steering.json beside the remap)")
    p.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (0: any free one)")
    p.set_defaults(func=cmd_steer)
