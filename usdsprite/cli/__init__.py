"""The ``usdsprite`` command line.

Exceptions become exit codes here and only here (see :mod:`usdsprite.errors`): a user sees
one line naming the file, prim and frame, and a traceback only with ``--traceback``. Each
command's parser and its function live in one module of this package (``importing``,
``exporting``, ``tracking``, ``matching``, ``rendering``, ``batching``, ``stages``); the
parser itself is :mod:`usdsprite.cli.parser`.
"""

from __future__ import annotations

import shlex
import sys

from usdsprite import errors
from usdsprite.cli.parser import EXAMPLES, build_parser, parse

__all__ = ["EXAMPLES", "build_parser", "main", "run"]


def run() -> None:
    """The ``usdsprite`` console command: the process tuned for one command
    (:func:`usdsprite.process.tune_for_command`), :func:`main`, then out of the process at once
    (:func:`usdsprite.process.exit_now`), except after ``batch``, whose Dask clean-up (its
    workers, their scratch folders) runs when the interpreter exits."""
    from usdsprite import process
    process.tune_for_command(keep_memory=False)  # before numpy is first imported
    code, command = _main(sys.argv[1:], parsed=lambda args: args.command == "batch"
                          or process.keep_freed_memory())
    if command == "batch":
        sys.exit(code)
    process.exit_now(code)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit code."""
    return _main(sys.argv[1:] if argv is None else list(argv))[0]


def _main(argv: list[str], parsed=None) -> tuple[int, str | None]:
    """The exit code, and the command that ran (None when the arguments did not parse);
    ``parsed(args)`` is called once they parse, before the command runs."""
    try:
        args = parse(build_parser(), argv)
    except SystemExit as exc:  # argparse's own exit (2 for a mistake, 0 for --help): returned
        return (exc.code if isinstance(exc.code, int) else errors.EXIT_USAGE), None
    args.command_line = shlex.join(["usdsprite", *argv])
    if parsed is not None:
        parsed(args)
    return _run_command(args), args.command


def _run_command(args) -> int:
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
