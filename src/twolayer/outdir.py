"""Output folders and files: checked before any work, one writer per folder, no half files.

* :func:`check_folder` and :func:`check_file` refuse, before anything runs, an output path
  that cannot be written because an existing file stands where a folder has to be (``-o
  notes.txt/run``) or a folder where a file has to be.
* :func:`lock_folder` makes a process the only writer of a folder for as long as the
  ``with`` block runs: it holds an exclusive ``flock`` on ``FOLDER/.twolayer.lock``, which
  names its PID. A second writer is refused with that PID. The kernel drops the lock when its
  holder dies, however it dies, so a lock file left by a dead process is simply taken over.
  On entry it also removes the temporary files that a killed writer left behind.
* :func:`atomic_output` writes a file through a temporary one renamed over it on success, so
  an interrupted stage leaves the previous file (or none) rather than half a file.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

from twolayer.errors import InputError

__all__ = [
    "LOCK_NAME",
    "atomic_output",
    "check_file",
    "check_folder",
    "lock_folder",
    "remove_stale_temporaries",
]

LOCK_NAME = ".twolayer.lock"
"""The lock file inside a locked folder; it holds the writer's PID."""

_PARTIAL = ".partial-"
_TEMPORARY = (
    re.compile(r"^\..+\.partial-[a-z0-9_]+(\.[^.]+)?$"),
    re.compile(r"^\.[A-Za-z_]+\.[a-z0-9_]{8}\.(npz|POMDP|alpha|pg|json|png|gif)$"),
)
"""What :func:`atomic_output` names its temporary files, ``.STEM.partial-XXXXXXXX.SUFFIX``,
and what versions up to 0.1.0 named them, ``.STEM.XXXXXXXX.SUFFIX``."""


def _blocker(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` (``path`` excluded) that is not a folder."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def check_folder(path: str | Path) -> Path:
    """``path`` as an output folder, or an :class:`InputError` naming what is in the way.

    The folder itself need not exist; it must not be a file, nor lie under one.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder} is a file, not a folder: choose another output folder")
    blocker = _blocker(folder)
    if blocker is not None:
        raise InputError(f"cannot create the folder {folder}: {blocker} is a file")
    return folder


def check_file(path: str | Path) -> Path:
    """``path`` as an output file, or an :class:`InputError` naming what is in the way.

    The file need not exist; it must not be a folder, and its folder must not lie under a
    file.
    """
    file = Path(path)
    if file.is_dir():
        raise InputError(f"{file} is a folder: name the file to write")
    blocker = _blocker(file)
    if blocker is not None:
        raise InputError(f"cannot write {file}: {blocker} is a file, not a folder")
    return file


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temporary files of :func:`atomic_output` in ``folder`` (those a killed
    writer left). Call it only as the folder's one writer. Returns what was removed."""
    removed = []
    for entry in Path(folder).iterdir():
        if any(p.match(entry.name) for p in _TEMPORARY) and entry.is_file():
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
                removed.append(entry)
    return removed


def _holder(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 64).decode("ascii", "replace").strip()
    return text if text.isdigit() else "unknown"


_HELD: dict[Path, int] = {}
"""Folders this process holds, with how many ``with`` blocks hold each."""


@contextlib.contextmanager
def lock_folder(path: str | Path) -> Iterator[Path]:
    """Be the one writer of the folder ``path`` (created if needed) inside the block.

    Re-entrant: inside a block that holds the folder, this process may enter it again.

    Raises:
        InputError: the path cannot be a folder, or another process holds the folder (the
            message names its PID).

    A folder that this call created and that is still empty at the end is removed again, so
    that a run refused or failed before its first file leaves nothing behind.
    """
    import fcntl

    folder = check_folder(path)
    key = folder.resolve()
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield folder
        finally:
            _HELD[key] -= 1
        return
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the folder {folder}: {exc.strerror}") from None
    lock = folder / LOCK_NAME
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _holder(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise InputError(f"cannot lock {lock}: {exc.strerror}") from None
            raise InputError(
                f"{folder} is being written by another twolayer process (PID {holder}; "
                f"lock file {lock}): wait for it or choose another output folder"
            ) from None
        # The previous holder may have removed the file between our open and our lock:
        # then we hold a lock on a deleted file and must start again.
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    _HELD[key] = 1
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        remove_stale_temporaries(folder)
        yield folder
    finally:
        del _HELD[key]
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``.

    An interrupted stage leaves the previous file (or none) rather than half a file. The
    temporary file keeps ``path``'s suffix, so that writers that choose a format by suffix
    (``.gz``, ``.npz``) still do; a temporary left by a killed process is removed by the
    next :func:`lock_folder` of its folder.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.stem}{_PARTIAL}", suffix=path.suffix, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
