"""Writing outputs so that a failure never leaves a half-written file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from pathlib import Path

from usdsprite.errors import OutputError


def check_writable_dir(directory: Path, what: Path) -> None:
    """Raise :class:`OutputError` naming ``what`` unless ``directory`` can take new files."""
    if not directory.is_dir():
        raise OutputError(f"output folder {str(directory)!r} does not exist", path=what)
    if not os.access(directory, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(directory)!r} is not writable", path=what)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temporary_beside(target: Path, suffix: str | None = None) -> Path:
    """A new empty file beside ``target`` (hidden, same suffix), with the permissions a
    plain new file would get (mkstemp's 0600 would survive the rename and lock others out)."""
    target = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix if suffix is None else suffix,
                               dir=target.parent if str(target.parent) else ".")
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())
    return Path(tmp)


@contextlib.contextmanager
def atomic_output(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    The temporary name keeps ``path``'s suffix (USD picks the file format from
    it). On any exception the temporary file is removed and ``path`` is left
    as it was. A symbolic link is written through: the file it points at is replaced
    and the link stays.
    """
    path = Path(path)
    if path.is_symlink():  # write through the link: replace what it points at, keep the link
        path = Path(os.path.realpath(path))
    if path.is_dir():
        raise OutputError("output path is a folder, not a file", path=path)
    directory = path.parent if str(path.parent) else Path(".")
    check_writable_dir(directory, path)
    tmp = temporary_beside(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


@contextlib.contextmanager
def sequence_lock(folder: Path, name: str, record: dict):
    """Hold the sequence ``name`` in ``folder`` for a writer whose settings are ``record``.

    Writers with the same record share the sequence (farm chunks of one render run side by
    side); a writer with another record, while any holder is alive, is refused with one line
    naming what differs. The lock is ``.NAME.lock`` beside the frames, holding the record:
    every holder keeps a shared ``flock`` on it for its run; the record is written, and the
    file removed by the last holder, only under an exclusive ``flock`` of the folder itself,
    so two writers never both find it free. ``flock`` works across the processes of one
    machine and, on Linux, over NFS.
    """
    import fcntl
    import json

    lock = folder / f".{name}.lock"
    mine = json.dumps(record, sort_keys=True)
    guard = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(guard, fcntl.LOCK_EX)
        try:
            f = open(lock, "a+")
        except OSError as exc:
            raise OutputError(f"cannot make the sequence's lock file: {exc.strerror}", path=lock) from None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # no holder left: the record is ours
            f.seek(0)
            f.truncate()
            f.write(mine)
            f.flush()
            fcntl.flock(f, fcntl.LOCK_SH)
        except BlockingIOError:
            fcntl.flock(f, fcntl.LOCK_SH)
            f.seek(0)
            theirs = f.read()
            if theirs != mine:
                f.close()
                raise OutputError(f"another render is writing {name} with other settings "
                                  f"({_differences(theirs, record)}): wait for it to finish, "
                                  "or write elsewhere with another -o", path=folder / name) from None
        finally:
            fcntl.flock(guard, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(guard, fcntl.LOCK_EX)
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # the last one out
                lock.unlink(missing_ok=True)
            except BlockingIOError:
                pass
            f.close()
            fcntl.flock(guard, fcntl.LOCK_UN)
    finally:
        os.close(guard)


def _differences(theirs: str, mine: dict) -> str:
    import json
    try:
        other = json.loads(theirs)
    except ValueError:
        return "unreadable lock record"
    keys = sorted(k for k in set(other) | set(mine) if other.get(k) != mine.get(k))
    return "; ".join(f"{k}: {str(other.get(k))[:60]} there, {str(mine.get(k))[:60]} here"
                     for k in keys[:3]) or "the same record"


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
    import sys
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
        import sys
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
