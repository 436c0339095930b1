"""Errors of the pipelines' own files (the data errors are oar_data.errors); same message form, same base."""
from __future__ import annotations

from oar_data.errors import OARError


class CheckpointError(OARError):
    """A checkpoint file that torch cannot read safely, that `oar train` did not write, or that does not fit the
    shards or the run it is used with."""


class ExportFileError(OARError):
    """A graphs.h5 of `oar export-graphs` that is of another format version or lacks the frame asked for."""
