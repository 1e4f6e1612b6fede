"""Files written so that a crash, a kill or a full disk never leaves a torn one in place."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def fsync_directory(directory: Path) -> None:
    """Make a rename or a new file in ``directory`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, data: str | bytes | Callable[[Path], None]) -> Path:
    """Write ``path`` through a temporary file: fsync it, rename it in place, fsync the directory.

    ``data`` is the text, the bytes, or a function that writes the temporary file given its path
    (``torch.save``, ``np.savez``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        if callable(data):
            data(tmp)
        elif isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_directory(path.parent)
    return path


LOCK_FILE = "run.lock"


class DirectoryLocked(RuntimeError):
    """Another process holds the directory's lock."""


def lock_directory(directory: Path) -> int:
    """Take ``directory/run.lock`` for as long as this process lives (an advisory ``flock``, released
    by the kernel when the process ends, however it ends); refused while another process holds it."""
    import fcntl

    path = Path(directory) / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise DirectoryLocked(f"{directory}: another coordinator is writing this run ({path} is locked); "
                              "wait for it to end or stop it first") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd
