"""Atomic writes: every file or folder oar writes appears under its final name only when complete.

``atomic_path(path)`` yields a temporary path beside ``path`` (``<name>.tmp``); the caller writes there. On success
the temporary is renamed onto ``path``; on any failure it is removed and the error re-raised, and a full disk
becomes a ``DiskFullError`` that names the path. A kill -9 can leave a ``.tmp``; the next write of the same path
replaces it.

Inside a folder a command holds (``held``, taken by oar_data.folders.owned_folder) no write goes through a link:
a target, its temporary or a folder between the held one and it that is a symbolic link raises FolderError
before anything is opened. A folder that cannot be written (read-only, no permission) is a FolderError too, and
a machine that runs out of something while oar writes (disk space, the file size limit, open files, memory) a
ResourceError naming the resource and the path (``oar_data.errors.resource_error``). A signal that stops the
command (Ctrl-C, SIGTERM: oar_data.signals) unwinds through the same ``except BaseException``, so its temporary
goes too. JSON is written strictly (``dumps``): NaN and infinities, which JSON does not have, are refused.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path

from oar_data.errors import DiskFullError, FolderError, NonFiniteError, ResourceError, resource_error


def temp_name(path: str | os.PathLike, unique: bool = False) -> Path:
    """``<name>.tmp`` beside ``path``; with ``unique``, ``.<name>.<random>.tmp`` (for writers that may run at once)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp" if unique else path.name + ".tmp")


def remove(path: Path) -> None:
    """Remove a file or folder if it exists."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


# Descriptors kept in reserve while a folder is held: at the open-file limit (`ulimit -n`) removing a temporary
# folder fails too (listing it takes a descriptor), so ``_discard`` frees these first and tries again.
_SPARE: list[int] = []


def _reserve() -> None:
    while len(_SPARE) < 2:
        try:
            _SPARE.append(os.open(os.devnull, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0)))
        except OSError:
            return


def _release_reserve() -> None:
    while _SPARE:
        os.close(_SPARE.pop())


def _discard(path: Path) -> None:
    """``remove`` while unwinding an error: a temporary that cannot be removed (a read-only folder, where it was
    never made) must not replace the error being reported. One left by the open-file limit is removed with the
    reserved descriptors."""
    for last in (False, True):
        try:
            remove(path)
        except OSError:
            pass
        if last or not (path.exists() or path.is_symlink()) or not _SPARE:
            break
        _release_reserve()
    if _HELD:
        _reserve()


def is_disk_full(e: BaseException) -> bool:
    return isinstance(resource_error("", e), DiskFullError)


_NOT_WRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)
_HELD: list[str] = []  # absolute paths of the folders this process holds (oar_data.folders.owned_folder)


@contextmanager
def held(root: str | os.PathLike):
    """For the block, ``root`` is a folder this process writes: ``check_target`` refuses links under it."""
    _HELD.append(os.path.abspath(root))
    _reserve()
    try:
        yield
    finally:
        _HELD.remove(os.path.abspath(root))
        if not _HELD:
            _release_reserve()


def check_target(path: str | os.PathLike) -> None:
    """FolderError if ``path``, or a folder between a held folder and it, is a symbolic link (oar would write
    outside the folder it was given). Paths outside every held folder are the caller's to judge."""
    target = os.path.abspath(path)
    for root in _HELD:
        if os.path.commonpath([root, target]) != root:
            continue
        here = Path(root)
        for part in Path(os.path.relpath(target, root)).parts:
            here = here / part
            if here.is_symlink():
                raise FolderError(here, "a symbolic link", f"a plain file or folder inside {root}, which oar writes "
                                  "(it never writes through a link, which may lead outside): remove the link, "
                                  "then rerun")


def check_file_targets(paths) -> None:
    """Before a command's work: each of ``paths``, the files it will write, passes ``check_target`` and is not a
    folder (FolderError naming it), so that the results are not lost at the end."""
    for path in paths:
        check_target(path)
        if Path(path).is_dir() and not Path(path).is_symlink():
            raise FolderError(path, "a folder", "a file (or nothing) under this name, which oar writes: move the "
                              "folder away, then rerun")


def writable_error(path: str | os.PathLike, e: OSError) -> OSError:
    """The error to raise for an OSError writing ``path``: a ResourceError when the machine ran out of something
    (DiskFullError for a full disk, FileSizeLimitError, OpenFileLimitError, OutOfMemoryError), FolderError for a
    folder that is read-only or not ours to write, else ``e`` itself."""
    mapped = resource_error(path, e)
    if mapped is not None:
        return mapped
    if isinstance(e, OSError) and e.errno in _NOT_WRITABLE:
        return FolderError(path, f"not writable ({e.strerror})",
                           "a folder oar may write in: make it writable, or choose another one")
    return e


def dumps(obj, path: str | os.PathLike = "<json>", **kwargs) -> str:
    """json.dumps that refuses NaN and infinities (``allow_nan=False``): every JSON oar writes is strict JSON. A
    non-finite number raises NonFiniteError naming ``path``, the file it was meant for."""
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError as e:
        raise NonFiniteError(path, f"a number that is NaN or infinite ({e})",
                             "finite numbers only (JSON has no NaN); nothing was written") from None


@contextmanager
def atomic_path(path: str | os.PathLike, unique: bool = False):
    """Yield ``<path>.tmp`` to write (a file or a folder); rename it onto ``path`` when the block succeeds.

    A folder target that exists is replaced as a whole. On failure nothing is left under either name
    (the old ``path``, if any, stays as it was). ``unique``: a temporary name of its own, so that several
    processes writing the same path at once each write whole files (the last rename wins).
    """
    path = Path(path)
    tmp = temp_name(path, unique)
    check_target(path)
    check_target(tmp)
    try:
        remove(tmp)  # a kill -9's leftover; inside the try: in a read-only folder this fails, named below
        yield tmp
        if tmp.is_dir() and path.is_dir():
            shutil.rmtree(path)
        else:
            check_file_targets([path])
        os.replace(tmp, path)
    except BaseException as e:
        # Told before the temporary goes: a write cut short at the file size limit is seen in the partial file.
        mapped = resource_error(path, e, partial=tmp)
        _discard(tmp)
        if mapped is not None and mapped is not e:
            raise mapped from e
        if isinstance(e, OSError) and not isinstance(e, (ResourceError, FolderError)):
            mapped = writable_error(path, e)
            if mapped is not e:
                raise mapped from e
        raise


@contextmanager
def names_full_disk(path: str | os.PathLike):
    """A machine out of a resource inside the block (a full disk, the file size limit, open files, memory) becomes
    the ResourceError naming ``path``: for writers that keep several temporaries open at once (all renamed
    together at the end), where the innermost ``atomic_path`` is not always the file being written."""
    try:
        yield
    except ResourceError as e:
        if e.path.startswith(os.fspath(path) + ".tmp"):  # a temporary of ``path`` itself: name the file meant
            raise type(e)(path, e.item, e.expected) from e
        raise
    except BaseException as e:
        mapped = resource_error(path, e, partial=temp_name(path))
        if mapped is not None:
            raise mapped from e
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """``path.write_text`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: str | os.PathLike, obj, **kwargs) -> None:
    """``obj`` as strict JSON (``dumps``) at ``path``, atomically."""
    write_text(path, dumps(obj, path, **kwargs))


def append_line(path: str | os.PathLike, line: str) -> None:
    """Append ``line`` and a newline (a log; not atomic, but a full disk is a DiskFullError naming the file). The
    log is opened without following a link (a link there is a FolderError)."""
    check_target(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise FolderError(path, "a symbolic link", "the log oar appends to, a plain file (oar never writes "
                              "through a link): remove the link, then rerun") from None
        raise writable_error(path, e) from e
    try:
        with open(fd, "a", encoding="utf-8") as f:
            f.write(line + "\n")
    except OSError as e:
        mapped = resource_error(path, e, "appending")
        raise (mapped or writable_error(path, e)) from e


def make_dirs(folders: list[Path]) -> list[Path]:
    """Create ``folders`` (in order, parents first) where missing; returns those this made, outermost first, so that
    a failed run can remove exactly them again (``remove_empty``)."""
    made = [d for d in folders if not d.exists()]
    for d in folders:
        check_target(d)
    for k, d in enumerate(made):
        try:
            d.mkdir(exist_ok=True)
        except OSError as e:
            remove_empty(made[:k])
            raise writable_error(d, e) from e
    return made


def remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (innermost first) that are empty; one holding anything is kept."""
    for d in reversed(folders):
        try:
            d.rmdir()
        except OSError:  # not empty (someone else's files), or gone
            pass
