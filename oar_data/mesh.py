"""Meshes and point clouds with per-vertex instances, for scans that are not 3RScan folders: any file trimesh
reads, its instance ids (one per vertex) and a JSON of given classes per instance.

trimesh reads with ``process=False`` so the vertices keep the file's order, the order the instance ids follow.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.errors import (
    InstanceError,
    JSONFormatError,
    MeshError,
    MissingFileError,
    NonFiniteError,
    UnknownClassError,
    resource_error,
)
from oar_data.ids import is_scan_id
from oar_data.ply import check_coordinates
from oar_data.ssg import INT32_MAX


@dataclass(frozen=True)
class MeshScan:
    """A mesh or point cloud with per-vertex instances: vertices (N, 3) float32, faces (M, 3) int64 (M may be 0),
    object_ids (N,) int64 (<= 0: no object). What sample_scan_objects reads of a PlyScan."""

    path: str
    vertices: np.ndarray
    faces: np.ndarray
    object_ids: np.ndarray


def mesh_scan_id(path: Path) -> str:
    """The scan name of a mesh file: its stem, with characters outside a scan id's alphabet replaced by '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem)[:128] or "scan"
    return name if is_scan_id(name) else ("s" + name)[:128]


def has_object_id(path: Path) -> bool:
    """A PLY whose header declares the 3RScan ``objectId`` vertex property."""
    with open(path, "rb") as f:
        head = f.read(4096)
    return head.startswith(b"ply") and b"end_header" in head and b" objectId" in head.split(b"end_header")[0]


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Any mesh or point cloud trimesh reads -> vertices (N, 3) float32 in its file order (process=False, so
    vertices are neither merged nor reordered), faces (M, 3) int64 (M = 0 for a point cloud)."""
    import trimesh

    try:
        geom = trimesh.load(path, process=False, maintain_order=True)
    except Exception as e:  # trimesh raises many kinds for a file it cannot read
        if resource_error(path, e, "reading") is not None:  # out of open files or memory: not the mesh's fault
            raise resource_error(path, e, "reading") from None
        raise MeshError(path, f"unreadable ({type(e).__name__}: {str(e)[:100]})",
                        "a mesh or point cloud trimesh reads (PLY, OBJ, GLB, OFF, STL, ...)") from None
    if isinstance(geom, trimesh.Scene):
        geom = geom.to_geometry() if geom.geometry else None
    # trimesh's float64 as read: checked before the cast to float32, where 1e39 would become inf.
    vertices = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        what = "no geometry" if geom is None else f"a {type(geom).__name__} without vertices"
        raise MeshError(path, what, "a mesh or point cloud with vertices")
    if not np.all(np.isfinite(vertices)):
        raise NonFiniteError(path, f"vertex {int(np.flatnonzero(~np.isfinite(vertices).all(1))[0])}",
                             "finite coordinates")
    check_coordinates(path, vertices)  # the bound of every vertex reader (oar_data.ply): 1e20 is finite, not a shape
    faces = np.asarray(getattr(geom, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return vertices.astype(np.float32), faces


def read_instances(path: str | os.PathLike, mesh: Path, n_vertices: int) -> np.ndarray:
    """--instances: one integer id per vertex (.npy of integers, or text: whitespace-separated) -> (N,) int64.

    Ids <= 0 mark vertices of no object (3RScan writes 0)."""
    path = Path(path)
    what = f"one integer instance id per vertex of {mesh} ({n_vertices} vertices), .npy or text"
    if not path.is_file():
        raise MissingFileError(path, "--instances", what)
    if path.suffix.lower() == ".npy":
        try:
            ids = np.load(path, allow_pickle=False)
        except Exception as e:
            raise InstanceError(path, f"unreadable .npy ({type(e).__name__})", what) from None
        if ids.dtype == bool or not np.issubdtype(ids.dtype, np.integer):
            raise InstanceError(path, f"dtype {ids.dtype}", what)
    else:
        tokens = path.read_bytes().split()
        try:
            ids = np.array([int(t) for t in tokens], dtype=np.int64)
        except ValueError:
            bad = next(t for t in tokens if not re.fullmatch(rb"[+-]?\d+", t))
            raise InstanceError(path, f"value {bad[:20].decode(errors='replace')!r}", what) from None
        except OverflowError:
            bad = next(t for t in tokens if abs(int(t)) > INT32_MAX)
            raise InstanceError(path, f"value {bad[:20].decode()}... out of range", f"{what}, each at most "
                                f"{INT32_MAX}") from None
    if ids.ndim != 1 or len(ids) != n_vertices:
        raise InstanceError(path, f"{ids.size} ids of shape {ids.shape}", what)
    if len(ids) and int(ids.max()) > INT32_MAX:  # object ids are int32 wherever they are stored
        raise InstanceError(path, f"id {int(ids.max())}", f"{what}, each at most {INT32_MAX}")
    return ids.astype(np.int64)


def read_labels(path: str | os.PathLike, classes: tuple[str, ...]) -> dict[int, str | None]:
    """--labels: a JSON object instance id -> class name (one of ``classes``) or null (unknown: the model's
    prediction is used and marked). A name outside ``classes`` is an UnknownClassError (most likely a typo)."""
    import difflib

    from oar_data.ssg import OBJECT_ID, load_json

    path = Path(path)
    data = load_json(path)
    if not isinstance(data, dict):
        raise JSONFormatError(path, "top level", 'an object {"<instance id>": "<class name>" or null, ...}')
    out: dict[int, str | None] = {}
    for key, name in data.items():
        if not OBJECT_ID.fullmatch(key) or key == "0":
            raise JSONFormatError(path, f"key {key!r}", "an instance id: a decimal integer >= 1")
        if name is not None and not isinstance(name, str):
            raise JSONFormatError(path, f'"{key}" = {name!r:.40}', "a class name string or null")
        if name is not None and name not in classes:
            close = difflib.get_close_matches(name, classes, n=1)
            hint = f" (closest: {close[0]!r})" if close else ""
            raise UnknownClassError(path, f'"{key}" = {name!r}', f"one of the checkpoint's {len(classes)} classes "
                                    f"(classes.txt){hint}, or null for a class the model should predict")
        out[int(key)] = name
    return out
