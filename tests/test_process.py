"""Importing usdsprite as a library changes nothing global; the command line tunes its own
process (``usdsprite.process``)."""

import json
import os
import subprocess
import sys

import pytest

_IMPORT_ALL = """
import json, os, pkgutil, importlib, resource, sys
# the libraries first (some set variables of their own: OpenCV its library path, ...)
for lib in ("numpy", "numba", "pxr.Usd", "pxr.UsdSkel", "OpenImageIO", "OpenEXR", "cv2",
            "ai_edge_litert.interpreter", "distributed", "opentimelineio", "rich", "fileseq",
            "threadpoolctl"):
    importlib.import_module(lib)
before = dict(os.environ)
import usdsprite
for m in pkgutil.walk_packages(usdsprite.__path__, "usdsprite."):
    importlib.import_module(m.name)
import numpy as np, OpenImageIO
faults = []
for _ in range(3):  # a 48 MB temporary made, used and freed three times
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(48 << 20, np.uint8)
    del a
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
print(json.dumps({"changed": sorted(k for k in set(before) | set(os.environ)
                                    if before.get(k) != os.environ.get(k)),
                  "faults": faults, "exr_core": OpenImageIO.get_int_attribute("openexr:core"),
                  "modules": len([m for m in sys.modules if m.startswith("usdsprite.")])}))
"""


def _clean_env():
    from usdsprite.process import ENVIRONMENT
    return {k: v for k, v in os.environ.items()
            if k not in ENVIRONMENT and k not in ("OPENIMAGEIO_OPTIONS", "PXR_PLUGINPATH_NAME")}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_importing_every_module_changes_no_environment_variable_nor_the_allocator():
    # small pages, so that a fault is a page (with huge pages a 48 MB block is 24 faults)
    env = dict(_clean_env(), NUMPY_MADVISE_HUGEPAGE="0")
    out = subprocess.run([sys.executable, "-c", _IMPORT_ALL], capture_output=True, text=True,
                         env=env, check=True).stdout
    got = json.loads(out)
    assert got["modules"] > 40  # every module was imported, the USD adapters included
    assert got["changed"] == []
    pages = (48 << 20) // 4096
    assert min(got["faults"]) > 0.9 * pages  # glibc's default: each large block mapped anew
    assert got["exr_core"] == 1  # OpenImageIO's own default


def test_the_command_line_tunes_its_process_before_numpy():
    code = ("import os, sys; from usdsprite.cli import run; "
            "assert 'numpy' not in sys.modules, 'numpy came with the command line'; "
            "sys.argv = ['usdsprite', 'inspect', '--help']; import atexit; "
            "from usdsprite import process; "
            "process.exit_now = lambda code: print(os.environ['NUMPY_MADVISE_HUGEPAGE'], "
            "os.environ['OPENBLAS_THREAD_TIMEOUT'], os.environ['OPENIMAGEIO_OPTIONS'], code); run()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_clean_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-4:] == ["0", "10", "openexr:core=0", "0"]


def test_a_users_own_settings_win(monkeypatch):
    from usdsprite import process
    monkeypatch.setenv("OPENBLAS_THREAD_TIMEOUT", "3")
    monkeypatch.setenv("OPENIMAGEIO_OPTIONS", "threads=1")
    for name in ("NUMPY_MADVISE_HUGEPAGE", "OPENCV_FFMPEG_LOGLEVEL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(process, "keep_freed_memory", lambda: None)
    monkeypatch.setitem(sys.modules, "OpenImageIO", None)  # not imported yet
    process.tune_for_command()
    assert os.environ["OPENBLAS_THREAD_TIMEOUT"] == "3"
    assert os.environ["OPENIMAGEIO_OPTIONS"] == "threads=1,openexr:core=0"
    monkeypatch.setenv("OPENIMAGEIO_OPTIONS", "openexr:core=1")
    process.tune_for_command(keep_memory=False)
    assert os.environ["OPENIMAGEIO_OPTIONS"] == "openexr:core=1"
