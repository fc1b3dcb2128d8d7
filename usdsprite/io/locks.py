"""The per-sequence writer lock: farm chunks of one render share a sequence, a writer with
other settings is refused."""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path

from usdsprite.errors import OutputError


@contextmanager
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
    import fcntl  # POSIX only: imported where it is used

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
    try:
        other = json.loads(theirs)
    except ValueError:
        return "unreadable lock record"
    keys = sorted(k for k in set(other) | set(mine) if other.get(k) != mine.get(k))
    return "; ".join(f"{k}: {str(other.get(k))[:60]} there, {str(mine.get(k))[:60]} here"
                     for k in keys[:3]) or "the same record"
