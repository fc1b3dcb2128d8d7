"""usdsprite: articulated video sprites for USD pipelines.

Importing the package makes its codeless USD schema (``schemas/``) known to
USD. The core (:mod:`usdsprite.core`) stays free of ``pxr``, so registration
goes through ``PXR_PLUGINPATH_NAME``, which USD reads when its plugin registry
first starts; if ``pxr`` is already running (inside a DCC, or a script that
imported it first) the plugin is registered directly as well. Inside Maya or
Houdini, put ``usdsprite/schemas`` on ``PXR_PLUGINPATH_NAME`` before start-up.

It also shortens how long OpenBLAS's idle threads spin (``OPENBLAS_THREAD_TIMEOUT``,
unless set): the matcher alternates BLAS products with numba's threaded search, and
threads left spinning after a product took the cores from the search (the 54,000 x
9,000 match: search 2.0 s with the default spin, 1.0 s without). And it stops numpy
from asking Linux for transparent huge pages (``NUMPY_MADVISE_HUGEPAGE=0``, unless set): a
huge page is cleared whole at its first touch, and on virtual machines (farm nodes, the
benchmark's machine) that touch is where the host backs the memory. The same match spent
4 to 9 s of system time in those faults, 0.9 s in ordinary pages; the whole command went
from 10.9-12.4 s to 4.5-5.0 s (4 alternating runs each). Both act only when numpy has not
been imported yet, as in the command line and the batch's own workers; the search's
backpointer table declines huge pages itself (:func:`usdsprite.core.memory.table`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__version__ = "0.1.0"

os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "10")  # 2**10 cycles of spinning, not 2**28
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


def _announce_schema() -> None:
    var = "PXR_PLUGINPATH_NAME"
    entries = [e for e in os.environ.get(var, "").split(os.pathsep) if e]
    if str(SCHEMA_DIR) not in entries:
        os.environ[var] = os.pathsep.join([str(SCHEMA_DIR), *entries])
    if "pxr.Plug" in sys.modules:
        sys.modules["pxr.Plug"].Registry().RegisterPlugins(str(SCHEMA_DIR))


_announce_schema()
# FFmpeg inside OpenCV prints its own complaints ("moov atom not found") straight to the
# terminal; usdsprite reports the failure itself, in one line naming the file.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
