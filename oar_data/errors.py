"""Errors raised at the data boundary. Every message names the file, the item and what was expected."""
from __future__ import annotations

import os


class OARError(Exception):
    """Base class of every error oar reports: ``path`` is the offending file, ``item`` what inside it is wrong.
    The CLI prints these as one line (no traceback). Data errors are below; pipelines/errors.py holds the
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


class DiskFullError(OARDataError, OSError):
    """A write failed because the disk (or the user's quota) is full; the partial file was removed."""


class FolderError(OARDataError):
    """A folder oar writes cannot be used: another oar command holds it, a path in it is a link, or it is not
    writable."""


class MeshError(OARDataError):
    """A mesh or point cloud file that trimesh cannot read, or one without vertices."""


class InstanceError(OARDataError):
    """Per-vertex instance ids missing, unreadable, of the wrong length, or naming no object."""


class UnknownClassError(JSONFormatError):
    """A labels file entry names a class that is not one of the checkpoint's classes."""
