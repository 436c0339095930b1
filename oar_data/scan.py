"""A scan's labelled vertices in its reference scan's frame, whichever PLY the user has."""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from oar_data.errors import MissingFileError
from oar_data.ply import read_ply
from oar_data.types import PlyScan

ALIGNED = "labels.instances.align.annotated.v2.ply"
UNALIGNED = "labels.instances.annotated.v2.ply"


def apply_transform(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """points: (N, 3), transform: (4, 4) -> (N, 3) float32, ``p' = T @ [p, 1]``."""
    p = points.astype(np.float64) @ transform[:3, :3].T + transform[:3, 3]
    return p.astype(np.float32)


def load_scan(rscan_dir: str | os.PathLike, scan_id: str, transforms: dict[str, np.ndarray | None]) -> PlyScan:
    """The aligned PLY if present; otherwise the unaligned one moved by its 3RScan.json transform."""
    folder = Path(rscan_dir) / scan_id
    if (folder / ALIGNED).is_file():
        return read_ply(folder / ALIGNED)
    if not (folder / UNALIGNED).is_file():
        raise MissingFileError(folder / ALIGNED, f"scan {scan_id}", f"{ALIGNED} or {UNALIGNED} in {folder}")
    scan = read_ply(folder / UNALIGNED)
    if scan_id not in transforms:
        raise MissingFileError(Path(rscan_dir) / "3RScan.json", f"scan {scan_id}",
                               "an entry (reference or rescan with transform) for a scan that has only the unaligned PLY")
    t = transforms[scan_id]
    if t is None:
        raise MissingFileError(Path(rscan_dir) / "3RScan.json", f"rescan {scan_id} transform",
                               "a transform for a rescan that has only the unaligned PLY")
    return replace(scan, vertices=apply_transform(scan.vertices, t))
