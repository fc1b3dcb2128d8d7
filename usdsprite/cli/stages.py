"""``usdsprite inspect``, ``check`` and ``demo``."""

from __future__ import annotations

import json
from pathlib import Path

from usdsprite import errors
from usdsprite.cli import common


def cmd_inspect(args) -> None:
    from usdsprite.formats.usdcheck import format_inspection, inspect_file
    info = inspect_file(args.file)
    print(json.dumps(info, indent=2) if args.json else format_inspection(info))


def cmd_check(args) -> None:
    from usdsprite.formats.usdcheck import check_file
    problems = check_file(args.file)
    if problems:
        raise errors.CheckFailed(problems, path=args.file)
    common.say(args, f"{args.file}: no problems found")


def cmd_demo(args) -> None:
    from usdsprite.demo import run_demo
    run_demo(Path(args.output), say=lambda text: common.say(args, text))


def add_parsers(sub) -> None:
    """``inspect``, ``check`` and ``demo``."""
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
