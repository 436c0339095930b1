"""Errors raised at the data boundary. Every message names the file, the item and what was expected."""
from __future__ import annotations

import errno
import os
import re
import resource  # at import: under the open-file limit, importing it later would itself fail
from pathlib import Path


class OARError(Exception):
    """Base class of every error oar reports: ``path`` is the offending file, ``item`` what inside it is wrong.
    The CLI prints these as one line (no traceback). Data errors are below; pipelines/common/errors.py holds the
    errors of the pipelines' own files (checkpoints, exported graphs)."""

    def __init__(self, path: str | os.PathLike, item: str, expected: str):
        self.path = os.fspath(path)
        self.item = item
        self.expected = expected
        super().__init__(f"{self.path}: {item}: expected {expected}")

    def __reduce__(self):
        # Rebuilt from its three parts: an error raised in a worker process (`oar experiment --parallel`, preprocess
        # --jobs) reaches the parent as itself, not as a broken pool.
        return type(self), (self.path, self.item, self.expected)


class OARDataError(OARError):
    """A dataset file, a shard folder or a write of them is not as expected."""


class MissingFileError(OARDataError, FileNotFoundError):
    """A file the dataset layout requires is not there."""


class PLYFormatError(OARDataError):
    """PLY header or property layout is not one we can read."""


class PLYTruncatedError(PLYFormatError):
    """PLY vertex or face data ends before the header's counts."""


class NonFiniteError(OARDataError):
    """NaN or infinite coordinates."""


class JSONFormatError(OARDataError):
    """Malformed JSON, or JSON that does not follow the dataset schema."""


class UnknownObjectError(OARDataError):
    """A relationship names an object id that is not among the sub-graph's objects."""


class RelIndexError(OARDataError):
    """A ``rel_idx`` outside 1..26 or disagreeing with its predicate name."""


class VocabularyError(OARDataError):
    """classes.txt / relationships.txt do not have the expected entries."""


class ShardError(OARDataError):
    """A zarr shard is missing, corrupted (checksum) or of an unknown schema version."""


class ResourceError(OARDataError, OSError):
    """A write, an open or an allocation failed for want of a resource of the machine, not because of a file: the
    path is where it ran out, and what was half-written there was removed (``resource_error`` below)."""


class DiskFullError(ResourceError):
    """A write failed because the disk (or the user's quota) is full; the partial file was removed."""


class FileSizeLimitError(ResourceError):
    """A write failed at the process's file size limit (``ulimit -f``, EFBIG); the partial file was removed."""


class OpenFileLimitError(ResourceError):
    """Opening a file (or starting a worker process) failed at the open-file limit (``ulimit -n``, EMFILE)."""


class OutOfMemoryError(ResourceError):
    """An allocation failed (MemoryError, ENOMEM, a memory limit): the machine or ``ulimit -v`` ran out."""


class FolderError(OARDataError):
    """A folder oar writes cannot be used: another oar command holds it, a path in it is a link, or it is not
    writable."""


class MeshError(OARDataError):
    """A mesh or point cloud file that trimesh cannot read, or one without vertices."""


class InstanceError(OARDataError):
    """Per-vertex instance ids missing, unreadable, of the wrong length, or naming no object."""


class UnknownClassError(JSONFormatError):
    """A labels file entry names a class that is not one of the checkpoint's classes."""


# --------------------------------------------------------------------------------- resources, not files
_ERRNO_IN_TEXT = re.compile(r"errno = (\d+)")  # HDF5: "file write failed: ..., errno = 27, error message = ..."
# Libraries that report an OS error as text (torch's zip writer, HDF5, numpy, torch's allocator): the errno each
# text stands for.
_TEXTS = (("No space left on device", errno.ENOSPC), ("Disk quota exceeded", errno.EDQUOT),
          ("File too large", errno.EFBIG), ("Too many open files", errno.EMFILE),
          ("Cannot allocate memory", errno.ENOMEM), ("can't allocate memory", errno.ENOMEM))
# torch.save's zip writer says only "file write failed" (or "unexpected pos" when the archive is closed short),
# with no errno: a full disk or the file size limit, told apart by the partial file (``_at_size_limit``).
_SHORT_WRITE = ("file write failed", "unexpected pos")


def _errno_of(e: BaseException) -> int | None:
    if isinstance(e, MemoryError):
        return errno.ENOMEM
    if isinstance(e, OSError) and e.errno:
        return e.errno
    if not isinstance(e, (OSError, RuntimeError, ValueError)):
        return None
    text = str(e)
    m = _ERRNO_IN_TEXT.search(text)
    if m:
        return int(m.group(1))
    return next((code for t, code in _TEXTS if t in text), None)


def _size_limit() -> int | None:
    """The soft file size limit in bytes (``ulimit -f``), None when there is none."""
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    return None if soft == resource.RLIM_INFINITY else soft


def _at_size_limit(partial: str | os.PathLike | None) -> bool:
    """Whether a file of ``partial`` (a file, or a folder's files) stopped within 1 MiB of the file size limit: a
    write cut short there hit the limit, not a full disk (writers buffer, so the last write may stop short of it)."""
    limit = _size_limit()
    if limit is None or partial is None:
        return False
    p = Path(partial)
    files = [p] if p.is_file() else [f for f in p.rglob("*") if f.is_file()] if p.is_dir() else []
    return any(f.stat().st_size + 2**20 >= limit for f in files)


def resource_error(path: str | os.PathLike, e: BaseException, doing: str = "writing",
                   partial: str | os.PathLike | None = None) -> ResourceError | None:
    """The ResourceError naming ``path`` for ``e`` when the machine ran out of something (disk space, the file
    size limit, open files, memory), else None: then ``e`` is about the file itself. ``partial``: the half-written
    temporary, still there (it tells a full disk from the size limit where the library gave no errno)."""
    if isinstance(e, OARError):
        return e if isinstance(e, ResourceError) else None
    code = _errno_of(e)
    if code is None and isinstance(e, (OSError, RuntimeError)) and any(t in str(e) for t in _SHORT_WRITE):
        code = errno.EFBIG if _at_size_limit(partial) else errno.ENOSPC
    removed = "; the partial file was removed" if doing == "writing" else ""
    if code in (errno.ENOSPC, errno.EDQUOT):
        return DiskFullError(path, doing, f"free disk space (the disk is full{removed})")
    if code == errno.EFBIG:
        limit = _size_limit()
        at = f", {limit} bytes" if limit is not None else ""
        return FileSizeLimitError(path, doing, f"a file size limit above this file's size (this process's file "
                                  f"size limit{at}, `ulimit -f`, stopped it{removed}): raise it "
                                  "(`ulimit -f unlimited`), then rerun")
    if code in (errno.EMFILE, errno.ENFILE):
        soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
        return OpenFileLimitError(path, doing, f"an open-file limit above {soft} (`ulimit -n`: this command "
                                  "needs more files open at once; the files themselves are fine): raise it "
                                  "(`ulimit -n 4096`), then rerun")
    if code == errno.ENOMEM:
        return OutOfMemoryError(path, doing, "free memory (the process ran out of memory, or of its `ulimit -v`; "
                                "the file itself is fine and nothing half-written was kept): free memory, raise "
                                "the limit or use a smaller batch, then rerun")
    return None
