"""Shared fixtures: the real data in ../shared/data, and running the CLI."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# The suite runs the commands in-process (``main(argv)``): its process is tuned as the command
# line's is (``usdsprite.cli.run``), before numpy is first imported; freed memory is given back,
# as in a long-lived process.
from usdsprite.process import tune_for_command

tune_for_command(keep_memory=False)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("USDSPRITE_SHARED_DATA", ROOT.parent / "shared" / "data"))
SAMPLES = ROOT / "samples"
MOCAP = ROOT / "usdsprite" / "demo" / "mocap"  # the CMU clips shipped for the demo
DATA = Path(__file__).resolve().parent / "data"
# the benchmarks' harness (matching cases with known answers, the peers): not in the product
sys.path.insert(0, str(ROOT / "benchmarks"))

#: Debian's Chromium, which the browser tests drive through Playwright.
CHROMIUM = Path(__import__("shutil").which("chromium") or "/usr/bin/chromium")
needs_chromium = pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium package")


def launch_chromium(playwright, *extra: str):
    """Headless Chromium that fetches nothing of its own (no updates, sync or background
    requests), so that what the page loads is all the page's."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=[
        "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", *extra])


def pytest_collection_modifyitems(config, items):
    """A test that needs the demo's outputs (the whole pipeline, run once a session: a minute
    and a half here) is slow: the default run leaves it to the full one."""
    for item in items:
        if "demo_output" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)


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


@pytest.fixture
def annotate_footage(tmp_path):
    """For the annotator: a short textured clip (a pattern sliding right) as a PNG sequence, 1001-1010."""
    import cv2
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (360, 700)).astype(np.float32), (7, 7), 2)
    folder = tmp_path / "plates"
    folder.mkdir()
    for i in range(10):
        img = np.clip(tex[:, 40 - 2 * i:40 - 2 * i + 640], 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"plate.{1001 + i:04d}.png"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    return folder / "plate.####.png"


@pytest.fixture
def annotate_server(annotate_footage, tmp_path):
    """The annotator serving that clip in a thread: (address, notes folder, token)."""
    import threading

    from usdsprite.annotate.server import Annotator, serve
    app = Annotator(annotate_footage, tmp_path / "notes")
    srv = serve(app, 0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}", tmp_path / "notes", app.token
    srv.shutdown()
    srv.server_close()
