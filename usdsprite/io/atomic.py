"""Writing outputs so that a failure never leaves a half-written file behind: a temporary
beside the output, renamed into place once complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from usdsprite.errors import OutputError


def output_folder(directory: Path, what: Path) -> Path:
    """``directory``, made (with its parents) when missing, as every command makes its output
    folders; :class:`OutputError` naming ``what`` when it cannot be made or take new files."""
    directory = Path(directory) if str(directory) else Path(".")
    blocker = next((p for p in (directory, *directory.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise OutputError(f"output folder {str(directory)!r} cannot be: {str(blocker)!r} is a "
                          "file, not a folder", path=what)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot make the output folder {str(directory)!r}: "
                          f"{exc.strerror or exc}", path=what) from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(directory)!r} is not writable", path=what)
    return directory


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temporary_beside(target: Path, suffix: str | None = None) -> Path:
    """A new empty file beside ``target`` (hidden, same suffix), with the permissions a
    plain new file would get (mkstemp's 0600 would survive the rename and lock others out)."""
    target = Path(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix if suffix is None else suffix,
                                   dir=target.parent if str(target.parent) else ".")
    except OSError as exc:  # a folder that takes no files (/proc, a read-only mount)
        raise OutputError(f"cannot write here: {exc.strerror or exc}", path=target) from None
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
    output_folder(directory, path)
    tmp = temporary_beside(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
