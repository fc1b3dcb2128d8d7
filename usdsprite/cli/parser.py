"""The argument parser: one parser function per command (in the command's module), every
option's default in its help, an example at the end of each command's help, and the
closest option, value or command suggested for a misspelt one."""

from __future__ import annotations

import argparse
import difflib
import sys

import usdsprite
from usdsprite import errors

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
    "match": "usdsprite match --source source.usda --target target.usda -o remap.usda --json remap.json\n"
             "  usdsprite match --source takes.usda --target target.usda -o remap.usda --pin 1010=take2:57",
    "library": "usdsprite library takes/*.usda -o takes.usda",
    "steer": "usdsprite steer remap.usda --exr 'exr/sprite.####.exr'",
    "render": "usdsprite render remap.usda -o out/sprite.####.exr --frames 1001-1050",
    "report": "usdsprite report remap.usda -o report.html --exr 'exr/sprite.####.exr' --movie preview.webm",
    "batch": "usdsprite batch shots.toml --scheduler tls://farm:8786 --tls-ca-file ca.pem "
             "--tls-cert me.pem --tls-key me.key",
    "inspect": "usdsprite inspect source.usda",
    "check": "usdsprite check remap.usda",
    "demo": "usdsprite demo -o out/demo",
}

#: Python 3.14's argparse suggests the closest choice and command itself (``suggest_on_error``).
ARGPARSE_SUGGESTS = sys.version_info >= (3, 14)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's default in its help (unless it says it already, or there is none)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if (action.option_strings and "default" not in text and f"({default})" not in text
                and default not in (None, False, True)
                and default is not argparse.SUPPRESS and not isinstance(default, (list, tuple))):
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """argparse, keeping a record of its own options, their choices and its commands (from the
    actions its public methods return), so that a mistake can be answered with the closest
    one; a mistake is one line and exit 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        if ARGPARSE_SUGGESTS:
            kwargs.setdefault("suggest_on_error", True)
        self.choices_of: dict[str, tuple | None] = {}  # option string -> its choices, or None
        self.takes_value: dict[str, bool] = {}
        self.commands: dict[str, Parser] = {}
        self.root: Parser = self  # the command line's own parser, which holds the arguments
        self.argv: list[str] | None = None
        super().__init__(*args, **kwargs)  # which adds -h

    def _record(self, action):
        for flag in action.option_strings:
            self.choices_of[flag] = tuple(action.choices) if action.choices else None
            self.takes_value[flag] = action.nargs != 0
        return action

    def add_argument(self, *args, **kwargs):
        return self._record(super().add_argument(*args, **kwargs))

    def add_argument_group(self, *args, **kwargs):
        group = super().add_argument_group(*args, **kwargs)
        add = group.add_argument
        group.add_argument = lambda *a, **k: self._record(add(*a, **k))
        return group

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", Parser)
        action = super().add_subparsers(**kwargs)
        add = action.add_parser

        def add_parser(name, **kw):
            key = " ".join((*self.prog.split()[1:], name))
            if key in EXAMPLES:
                kw.setdefault("epilog", f"example:\n  {EXAMPLES[key]}")
            child = add(name, **kw)
            child.root = self.root
            self.commands[name] = child
            return child
        action.add_parser = add_parser
        return action

    def error(self, message):
        """One line (the usage block would make it several): what is wrong, the closest option,
        value or command meant (found in the arguments :func:`parse` was given), and the help of
        the command reached."""
        reached, hint = (suggestion(self.root, self.root.argv) if self.root.argv is not None
                         else (self, ""))
        reached.exit(errors.EXIT_USAGE, f"{reached.prog}: error: {message}{hint} "
                                        f"(see {reached.prog} --help)\n")


def closest(word: str, known, cutoff: float = 0.6) -> str | None:
    near = difflib.get_close_matches(word, sorted(known), n=1, cutoff=cutoff)
    return near[0] if near else None


def suggestion(root: Parser, argv: list[str]) -> tuple[Parser, str]:
    """For arguments that do not parse: the command's parser reached and a hint (``" (did
    you mean --compression?)"``, or ``""``), found by walking ``argv`` through the parsers'
    records: the first option no parser on the way knows, a value outside its option's
    choices, or a word where a command is expected."""
    parser, options = root, dict(root.choices_of)
    it = iter(argv)
    for word in it:
        if word.startswith("-") and word != "-":
            flag, has_value, _ = word.partition("=")
            if not flag.startswith("--") and "-" + flag in options:  # -output for --output
                return parser, f" (did you mean -{flag}?)"
            if not flag.startswith("--") and flag[:2] in options and len(flag) > 2:
                flag, has_value, _ = flag[:2], "=", flag[2:]  # -oOUT: a short option and its value
            flag = _unabbreviated(flag, options)
            if flag not in options:
                near = closest(flag, options)
                return parser, f" (did you mean {near}?)" if near else ""
            if options[flag] is not None:
                value = _ if has_value else next(it, None)
                if value is not None and value not in options[flag] and not ARGPARSE_SUGGESTS:
                    near = closest(value, options[flag], 0.5)
                    return parser, f" (did you mean {near}?)" if near else ""
            elif parser.takes_value.get(flag, root.takes_value.get(flag)) and not has_value:
                next(it, None)
        elif parser.commands:
            if word not in parser.commands:
                near = None if ARGPARSE_SUGGESTS else closest(word, parser.commands, 0.5)
                return parser, f" (did you mean {near}?)" if near else ""
            parser = parser.commands[word]
            options = {**root.choices_of, **parser.choices_of}
    return parser, ""


def _unabbreviated(flag: str, options) -> str:
    """``flag``, or the one option it abbreviates (argparse takes a unique prefix)."""
    if flag in options or not flag.startswith("--"):
        return flag
    longer = [o for o in options if o.startswith(flag)]
    return longer[0] if len(longer) == 1 else flag


def parse(parser: Parser, argv: list[str]) -> argparse.Namespace:
    """``argv`` parsed; a mistake exits 2 with one line naming the command's help and, where
    one is close, the option, value or command meant."""
    parser.argv = list(argv)
    args, extras = parser.parse_known_args(argv)
    if extras:
        parser.error(f"unrecognized arguments: {' '.join(extras)}")
    return args


def build_parser() -> Parser:
    from usdsprite.cli import batching, exporting, importing, matching, rendering, stages, tracking
    parser = Parser(prog="usdsprite", description="Articulated video sprites for USD pipelines.")
    parser.add_argument("--version", action="version", version=f"usdsprite {usdsprite.__version__}")
    parser.add_argument("--traceback", action="store_true", help="show the full traceback on errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    importing.add_parsers(sub)
    exporting.add_parsers(sub)
    tracking.add_track_parser(sub)
    tracking.add_annotate_parser(sub)
    matching.add_parser(sub)
    matching.add_library_parser(sub)
    matching.add_steer_parser(sub)
    rendering.add_render_parser(sub)
    rendering.add_report_parser(sub)
    batching.add_parser(sub)
    stages.add_parsers(sub)
    return parser
