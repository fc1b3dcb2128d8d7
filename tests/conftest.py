"""Shared fixtures: the real data in ../shared/data, and running the CLI."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("USDSPRITE_SHARED_DATA", ROOT.parent / "shared" / "data"))
SAMPLES = ROOT / "samples"
DATA = Path(__file__).resolve().parent / "data"


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data; skips the test with a clear reason when absent."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"needs the shared data set: {path} is not there")
    return path


@pytest.fixture
def cli(capsys):
    """Run ``usdsprite`` in-process; return (exit code, stdout, stderr)."""
    from usdsprite.cli import main

    def run(*argv):
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture(scope="session")
def demo_output(tmp_path_factory):
    """``usdsprite demo`` run once for the session: (output folder, exit code, stdout, stderr)."""
    import contextlib
    import io

    from usdsprite.cli import main
    out = tmp_path_factory.mktemp("demo") / "demo"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["demo", "-o", str(out)])
    return out, code, stdout.getvalue(), stderr.getvalue()


def blender_python() -> Path:
    """The Python of a virtual environment with PyPI's ``bpy`` (Blender as a module), which
    pins numpy 1.26 and so cannot share usdsprite's: ``$USDSPRITE_BLENDER_PYTHON`` or
    ``.venv-blender`` beside the checkout (``.ci/run`` makes it). Skips when absent."""
    path = Path(os.environ.get("USDSPRITE_BLENDER_PYTHON", ROOT / ".venv-blender" / "bin" / "python"))
    if not path.exists():
        pytest.skip(f"needs Blender's bpy in a virtual environment of its own: {path} is not there "
                    "(python3 -m venv .venv-blender && .venv-blender/bin/pip install bpy==5.0.1)")
    return path
