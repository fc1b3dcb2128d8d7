"""Process-wide tuning for a process that runs one usdsprite command and ends.

Only the command line (:func:`usdsprite.cli.run`) and the batch's workers
(:func:`usdsprite.batch.tune_worker`) call :func:`tune_for_command`; importing
``usdsprite`` as a library changes nothing global. Each setting and why it exists is in
``docs/design/process-tuning.md``:

- ``OPENBLAS_THREAD_TIMEOUT=10``: OpenBLAS's idle threads stop spinning soon after a
  product, so they leave the cores to the matcher's threaded search;
- ``NUMPY_MADVISE_HUGEPAGE=0``: numpy does not ask Linux for transparent huge pages, which
  are cleared whole at their first touch (slow on virtual machines);
- ``OPENCV_FFMPEG_LOGLEVEL=-8``: FFmpeg inside OpenCV prints nothing; usdsprite reports a
  failure itself, in one line naming the file;
- glibc's malloc keeps the memory it frees (``mallopt``), so a match's temporaries are not
  faulted in anew each time;
- OpenImageIO reads EXRs through the classic OpenEXR library (``openexr:core=0`` in
  ``OPENIMAGEIO_OPTIONS``), whose ``copy_image`` keeps compressed pixels unchanged (the
  render's fallback when its own chunk copy cannot be used).

The environment variables are set only where unset (a user's own value wins), and only act
when set before numpy (or OpenBLAS, OpenCV) is first imported: call this first.
"""

from __future__ import annotations

import ctypes
import os
import sys

from usdsprite.core.budget import GIB

#: Environment variables and their values, set unless the user set them.
ENVIRONMENT = {
    "OPENBLAS_THREAD_TIMEOUT": "10",  # 2**10 cycles of spinning, not 2**28
    "NUMPY_MADVISE_HUGEPAGE": "0",
    "OPENCV_FFMPEG_LOGLEVEL": "-8",
}

#: OpenImageIO's global option, added to ``OPENIMAGEIO_OPTIONS`` unless the user set it there.
OIIO_OPTION = "openexr:core=0"


def tune_for_command(keep_memory: bool = True) -> None:
    """Tune this process for one command (see the module's documentation). ``keep_memory``:
    also keep freed memory in malloc's heap (not for a long-lived process)."""
    for name, value in ENVIRONMENT.items():
        os.environ.setdefault(name, value)
    options = [o for o in os.environ.get("OPENIMAGEIO_OPTIONS", "").split(",") if o]
    if not any(o.startswith(OIIO_OPTION.split("=")[0] + "=") for o in options):
        os.environ["OPENIMAGEIO_OPTIONS"] = ",".join([*options, OIIO_OPTION])
        oiio = sys.modules.get("OpenImageIO")
        if oiio is not None:  # it read the variable at its import: too late for that
            name, value = OIIO_OPTION.split("=")
            oiio.attribute(name, int(value))
    if keep_memory:
        keep_freed_memory()


def keep_freed_memory(largest: int = GIB) -> bool:
    """Have glibc's malloc serve blocks of up to ``largest`` bytes from its heap and keep what
    is freed there (``mallopt``: ``M_MMAP_THRESHOLD``, ``M_TRIM_THRESHOLD``). By default a
    block over 128 kB is a fresh ``mmap`` and freed memory goes back to the system, so each
    temporary is faulted in anew. Returns whether it was set (False away from glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(mallopt(m_mmap_threshold, largest)) and bool(mallopt(m_trim_threshold, largest))


def exit_now(code: int) -> None:
    """End the process at once with ``code``, after flushing what was printed: every output
    is closed and renamed into place before a command returns, and what is left is the
    interpreter taking apart what the command held (a large layer, a match's arrays)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):  # the reader left, or it is closed
            pass
    os._exit(code)
