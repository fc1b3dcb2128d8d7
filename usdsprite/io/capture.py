"""What C and C++ libraries print, captured or dropped: USD's multi-line warnings kept for the
one-line error that names the file, OpenEXR's complaints about a damaged file dropped while a
pool of threads decodes."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading


_QUIET = threading.local()


class _UnlessQuiet:
    """A stream whose writes are dropped in a thread inside :func:`quiet_thread`."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        return len(text) if getattr(_QUIET, "on", False) else self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def quiet_thread():
    """Inside :func:`libraries_silenced`: what this thread prints through Python is dropped
    too (the OpenEXR package prints its warning about a damaged file to ``sys.stdout``)."""
    _QUIET.on = True
    try:
        yield
    finally:
        _QUIET.on = False


_SILENCED = threading.Lock()
_silenced: dict = {"depth": 0, "undo": None}  # the scope shared by every thread inside it


@contextlib.contextmanager
def libraries_silenced():
    """For the length of the block, what C and C++ libraries print on file descriptors 1 and
    2 is dropped (OpenEXR's own lines on a damaged file, which the caller reports in one line
    of its own), and so is what a thread prints through Python inside :func:`quiet_thread`;
    the rest of Python's printing still arrives: ``sys.stdout`` and ``sys.stderr``, when they
    are those descriptors, are moved onto copies of them (a progress bar, the command's own
    lines). For a pool of threads decoding files: one redirection for all of them, where one
    per file (:class:`captured_output`) would have to take turns. Threads that enter it
    while it is on share it (two renders in one Dask worker); the last to leave puts things
    back. Not beside a :class:`captured_output` of another thread."""
    with _SILENCED:
        if _silenced["depth"] == 0:
            _silenced["undo"] = _silence()
        _silenced["depth"] += 1
    try:
        yield
    finally:
        with _SILENCED:
            _silenced["depth"] -= 1
            if _silenced["depth"] == 0:
                _silenced.pop("undo")()


def _silence():
    """Turn :func:`libraries_silenced` on; returns what turns it off."""
    originals, moved, saved = {}, [], {}
    for name, fd in (("stdout", 1), ("stderr", 2)):
        stream = getattr(sys, name)
        stream.flush()
        saved[fd] = os.dup(fd)
        try:
            real = stream.fileno() == fd
        except (AttributeError, OSError, ValueError):  # pytest's capture, a StringIO
            real = False
        inner = stream
        if real:
            inner = open(saved[fd], "w", buffering=1, encoding=stream.encoding,
                         errors=stream.errors, closefd=False)
            moved.append(inner)
        originals[name] = stream
        setattr(sys, name, _UnlessQuiet(inner))
    sink = os.open(os.devnull, os.O_WRONLY)
    os.dup2(sink, 1)
    os.dup2(sink, 2)

    def undo():
        for stream in moved:
            stream.flush()
        for name, stream in originals.items():
            setattr(sys, name, stream)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(sink)
    return undo


class captured_output:
    """File descriptor ``fd`` (2, stderr; 1, stdout) into a temporary file for a moment
    (messages printed from C++, such as USD's multi-line warnings); ``text`` holds them
    afterwards. Process-wide: hold a lock around it where threads may print."""

    def __init__(self, fd: int = 2):
        self.fd = fd

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = os.dup(self.fd)
        self._file = tempfile.TemporaryFile()
        os.dup2(self._file.fileno(), self.fd)
        self.text = ""
        return self

    def __exit__(self, *exc):
        os.dup2(self._saved, self.fd)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode("utf-8", "replace")
        self._file.close()
        return False
