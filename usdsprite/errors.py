"""One exception family for usdsprite, each kind with its own exit code.

The CLI maps these to exit codes in one place (:mod:`usdsprite.cli`); a user
sees one line, not a traceback, unless they pass ``--traceback``. Messages
follow USD's style: ``@file@``, ``</prim/path>``, attribute, frame, and end
with what to do.
"""

from __future__ import annotations

#: Exit codes, documented in the README.
EXIT_OK = 0
EXIT_INTERNAL = 1  # a bug: unexpected exception
EXIT_USAGE = 2  # bad command line (argparse's own code)
EXIT_INPUT = 3  # an input file is missing, unreadable or invalid
EXIT_OUTPUT = 4  # an output cannot be written
EXIT_CHECK = 5  # `usdsprite check` found problems
EXIT_MATCH = 6  # the matcher cannot honour the request (pins, topology)
EXIT_BATCH = 7  # a batch ran, and at least one shot failed


class UsdSpriteError(Exception):
    """Base of every error usdsprite raises on purpose."""

    exit_code = EXIT_INTERNAL

    def __init__(self, message: str, *, path: str | None = None, where: str | None = None):
        self.path = None if path is None else str(path)
        self.where = where
        super().__init__(message)

    def __str__(self) -> str:
        text = super().__str__()
        loc = []
        if self.where:
            loc.append(self.where)
        if self.path:
            loc.append(f"@{self.path}@")
        return f"{text} [{' '.join(loc)}]" if loc else text


class InputError(UsdSpriteError):
    """An input file is missing, unreadable, truncated or semantically invalid."""

    exit_code = EXIT_INPUT


class TopologyError(InputError):
    """A joint hierarchy is not a tree, or two skeletons do not share one."""


class UsageError(UsdSpriteError):
    """The command line itself is wrong (options that do not go together, a bad value)."""

    exit_code = EXIT_USAGE


class OutputError(UsdSpriteError):
    """An output location cannot be written."""

    exit_code = EXIT_OUTPUT


class CheckFailed(UsdSpriteError):
    """``usdsprite check`` found problems; ``problems`` lists them all."""

    exit_code = EXIT_CHECK

    def __init__(self, problems: list[str], *, path: str | None = None):
        self.problems = list(problems)
        super().__init__(f"{len(self.problems)} problem(s) found", path=path)


class MatchError(UsdSpriteError):
    """The matcher cannot honour a request (a pin, a topology, a range)."""

    exit_code = EXIT_MATCH
