"""A benchmark's own page in ``docs/benchmarks/``: what it printed, and its goals as a table.

Each benchmark takes ``--markdown [PATH]`` (default ``docs/benchmarks/<benchmark>.md``) and
runs inside :func:`recording`: every line it prints still goes to the terminal and is kept
for the page, and :meth:`Page.goal` adds a row to the goals table (the figure, the goal, met
or missed). The README's table for a benchmark repeats rows of that table, which
``tests/test_readme.py`` checks, so neither can drift from what the benchmark printed.
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "benchmarks"


def add_argument(parser, name: str) -> None:
    parser.add_argument("--markdown", nargs="?", const=str(DOCS / f"{name}.md"), metavar="PATH",
                        help=f"also write the page docs/benchmarks/{name}.md (or PATH)")


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown processor"


class _Tee(io.TextIOBase):
    def __init__(self, stream, kept: list[str]):
        self._stream, self._kept = stream, kept

    def write(self, text):
        self._kept.append(text)
        return self._stream.write(text)

    def flush(self):
        self._stream.flush()


class Page:
    """The page being recorded: :meth:`goal` rows and the printed output."""

    def __init__(self, title: str, about: str, command: str):
        self.title, self.about, self.command = title, about, command
        self.goals: list[tuple[str, str, str, str]] = []
        self.printed: list[str] = []

    def goal(self, what: str, figure: str, goal: str, met: bool | None) -> None:
        """A row of the goals table; ``met`` None: a figure without a goal of its own."""
        self.goals.append((what, figure, goal, "" if met is None else ("met" if met else "**missed**")))

    def text(self) -> str:
        out = [f"# {self.title}", "", self.about.strip(), "",
               f"Run as `{self.command}` on {cpu_model()}, {os.cpu_count()} cores, "
               f"Python {platform.python_version()}; the page is what that run printed.", ""]
        if self.goals:
            out += ["| measure | figure | goal | |", "|---|---|---|---|"]
            out += [f"| {w} | {f} | {g} | {m} |" for w, f, g, m in self.goals]
            out.append("")
        out += ["```text", "".join(self.printed).rstrip("\n"), "```", ""]
        return "\n".join(out)


@contextlib.contextmanager
def recording(path: str | None, title: str, doc: str, argv: list[str] | None = None):
    """Yield a :class:`Page`; with ``path``, what is printed meanwhile is kept and the page
    written there at the end (only when the block ends without an error)."""
    about = doc.strip().split("\n\n")[0].replace("\n", " ")
    args = [a for a in (sys.argv[1:] if argv is None else argv)]
    page = Page(title, about, " ".join([f"benchmarks/{Path(sys.argv[0]).name}", *args]))
    if path is None:
        yield page
        return
    saved = sys.stdout
    sys.stdout = _Tee(saved, page.printed)
    try:
        yield page
    finally:
        sys.stdout = saved
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(page.text())
    print(f"wrote {path}")
