"""The folders oar writes: one writer at a time, and never a write through a link inside them.

``owned_folder(out, command)`` makes ``out`` (and the parents it lacks), takes its lock and, for the block, marks it
as held: every write under a held folder (``oar_data.atomic``) refuses a path that is a symbolic link or lies below
one, from the folder down. The folder itself may be a link, since the user named it; nothing inside it may.

The lock is ``<out>/.lock``, taken with fcntl.flock without waiting and holding the command, pid, host and start
time, so that a second writer is told who holds it. The kernel releases it when the process ends, kill -9
included; the holder removes the file when done, so a finished folder holds only its outputs. A run that finds
the file gone or replaced after locking it locks the new one instead (it lost a race with the one removing it).
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import stat
import time
from contextlib import contextmanager
from pathlib import Path

from oar_data.atomic import held, make_dirs, remove_empty, writable_error
from oar_data.errors import FolderError

LOCK = ".lock"
# O_NONBLOCK: a FIFO put in the lock's place opens at once (and is then refused) instead of waiting for a writer.
_OPEN_FLAGS = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)


def is_our_lock(path: Path) -> bool:
    """A lock file oar writes: a plain file, empty (its writer had not written yet) or a JSON object with a pid."""
    if path.is_symlink() or not path.is_file():
        return False
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        holder = json.loads(text) if text else {"pid": None}
    except (ValueError, RecursionError):
        return False
    return isinstance(holder, dict) and "pid" in holder


def _holder(path: Path) -> str:
    try:
        h = json.loads(path.read_text(encoding="utf-8"))
        return f"`{h.get('command', 'oar')}`, pid {h['pid']} on {h['host']}, since {h['since']}"
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        return "another process (it has not written its pid yet)"


def _open_lock(path: Path) -> int:
    """The lock file's descriptor: a regular file, never through a link (refused: FolderError)."""
    try:
        fd = os.open(path, _OPEN_FLAGS, 0o644)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise FolderError(path, "a symbolic link", "the lock file oar creates itself (oar never writes through "
                              "a link): remove the link, then rerun") from None
        raise writable_error(path, e) from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise FolderError(path, "not a regular file", "the lock file oar creates itself: remove it, then rerun")
    return fd


def _same_file(fd: int, path: Path) -> bool:
    try:
        now = os.lstat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino)


@contextmanager
def folder_lock(out: Path, command: str = "oar"):
    """Hold ``<out>/.lock`` for the block (see the module's docstring); removed again when the block ends. Held by
    another process: FolderError naming the holder."""
    path = Path(out) / LOCK
    while True:
        fd = _open_lock(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderError(path, f"held by {_holder(path)}",
                              f"no other oar command writing this folder ({command} writes here only alone): that "
                              "run must finish first (or be stopped); then rerun") from None
        if _same_file(fd, path):
            break
        os.close(fd)  # the holder removed it between our open and our lock: lock the file now there
    try:
        try:
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps({"command": command, "pid": os.getpid(), "host": socket.gethostname(),
                                     "since": time.strftime("%Y-%m-%d %H:%M:%S %z")}).encode())
        except OSError as e:
            raise writable_error(path, e) from None
        yield
    finally:
        try:
            os.unlink(path)  # while still holding it: a run that opened it before finds it gone and retries
        except OSError:
            pass
        os.close(fd)  # releases the lock


@contextmanager
def owned_folder(out: str | os.PathLike, command: str):
    """For the block: ``out`` exists (made with its missing parents), is locked by this process (``folder_lock``)
    and is held (no write through a link under it). On failure the folders this made are removed again if empty,
    so a refused or failed command leaves no empty folder behind. Yields ``out`` as a Path."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FolderError(out, "not a folder", f"a folder for the outputs of {command} (choose another one)")
    made = make_dirs([*reversed(out.parents), out])
    try:
        with folder_lock(out, command), held(out):
            yield out
    except BaseException:
        remove_empty(made)
        raise
