"""Read a ScanNet v2 scene folder (docs/formats.md, "ScanNet v2"): the annotation mesh, its over-segmentation, the
aggregated instances and the axis alignment, into per-vertex instance ids in the scene's aligned frame.

ScanNet's ``objectId`` counts from 0 while oar's instance id 0 means "no object", so instance id = objectId + 1
(the convention of ScanNet's own benchmark exports). Every reader error names the file, the entry and what was
expected; a folder with only part of the layout names the first missing file.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.errors import InstanceError, JSONFormatError, MissingFileError, NonFiniteError, PLYFormatError
from oar_data.jsonio import load_json, read_utf8
from oar_data.ply import COORD_EXPECTED, MAX_COORD, check_coordinates

# The four files of a scene, by role; "{s}" is the scene id (the folder's name, e.g. scene0000_00).
FILES = {"mesh": "{s}_vh_clean_2.ply", "segs": "{s}_vh_clean_2.0.010000.segs.json",
         "aggregation": "{s}.aggregation.json", "meta": "{s}.txt"}
REQUIRED = ("mesh", "segs", "aggregation")  # the .txt is optional: without it the scene stays in its own frame
# Suffixes that identify a scene's files whatever the folder is called (a renamed folder still reads).
_SUFFIXES = {role: name.replace("{s}", "") for role, name in FILES.items() if role in REQUIRED}
_PLY_TYPES = {"char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4", "uint": "<u4",
              "float": "<f4", "double": "<f8", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
              "int32": "<i4", "uint32": "<u4", "float32": "<f4", "float64": "<f8"}


@dataclass(frozen=True)
class ScanNetScene:
    """One scene in memory. vertices (N, 3) float32 in the aligned frame; colors (N, 3) uint8, the recorded RGB;
    faces (M, 3) int64; object_ids (N,) int64 (0: no object); labels: instance id -> raw ScanNet category;
    alignment: the (4, 4) axisAlignment applied (None: none given). ``path`` names the mesh file."""

    path: str
    vertices: np.ndarray
    colors: np.ndarray
    faces: np.ndarray
    object_ids: np.ndarray
    labels: dict[int, str]
    alignment: np.ndarray | None


def scene_id(folder: Path) -> str | None:
    """The scene id of a ScanNet folder: the folder's name when any of its files carry it, else the one prefix its
    files share (a renamed folder); None when the folder holds no ScanNet file."""
    if any((folder / FILES[r].format(s=folder.name)).is_file() for r in REQUIRED):
        return folder.name
    prefixes = {p.name[:-len(suffix)] for suffix in _SUFFIXES.values() for p in folder.glob(f"*{suffix}")
                if p.is_file() and len(p.name) > len(suffix)}
    return prefixes.pop() if len(prefixes) == 1 else None


def scene_paths(folder: Path, scene: str) -> dict[str, Path]:
    return {role: folder / name.format(s=scene) for role, name in FILES.items()}


def check_layout(folder: Path, scene: str) -> dict[str, Path]:
    """The scene's paths; the first missing required file is a MissingFileError naming it."""
    paths = scene_paths(folder, scene)
    for role in REQUIRED:
        if not paths[role].is_file():
            have = ", ".join(FILES[r].format(s=scene) for r in REQUIRED if paths[r].is_file())
            raise MissingFileError(paths[role], f"ScanNet {role} file",
                                   f"{paths[role].name} beside {have} (a ScanNet v2 scene folder holds "
                                   f"{', '.join(FILES[r].format(s=scene) for r in REQUIRED)})")
    return paths


def read_scene(folder: Path, scene: str) -> ScanNetScene:
    """The scene's vertices (aligned when the .txt gives axisAlignment), colours, faces, instances and labels."""
    paths = check_layout(folder, scene)
    groups = read_aggregation(paths["aggregation"])  # small files first: a bad one fails before the mesh is read
    alignment = read_alignment(paths["meta"]) if paths["meta"].is_file() else None
    vertices, colors, faces = read_mesh_ply(paths["mesh"])
    segments = read_segments(paths["segs"], len(vertices))
    object_ids = instance_ids(paths["aggregation"], segments, groups)
    if alignment is not None:
        v = vertices.astype(np.float64) @ alignment[:3, :3].T + alignment[:3, 3]
        # Each within range alone, a vertex and the translation may add up beyond it: the .txt is to blame.
        check_coordinates(paths["meta"], v, JSONFormatError, f"axisAlignment (applied to {paths['mesh'].name})")
        vertices = v.astype(np.float32)
    return ScanNetScene(str(paths["mesh"]), vertices, colors, faces, object_ids,
                        {oid: label for oid, label, _ in groups}, alignment)


# ----------------------------------------------------------------------------------------------- the JSON files
def read_aggregation(path: Path) -> list[tuple[int, str, list[int]]]:
    """[(instance id = objectId + 1, raw label, segment ids)] of ``segGroups``, in file order."""
    data = load_json(path)
    groups = data.get("segGroups") if isinstance(data, dict) else None
    if not isinstance(groups, list):
        raise JSONFormatError(path, "segGroups", 'a list of {"objectId", "label", "segments"} objects')
    out, seen = [], set()
    for k, g in enumerate(groups):
        where = f"segGroups[{k}]"
        if not isinstance(g, dict):
            raise JSONFormatError(path, where, 'an object {"objectId": int, "label": str, "segments": [int]}')
        oid, label, segs = g.get("objectId", g.get("id")), g.get("label"), g.get("segments")
        if not _is_index(oid) or oid >= 2**31 - 1:
            raise JSONFormatError(path, f"{where}.objectId = {oid!r:.40}", "an integer >= 0")
        if oid in seen:
            raise JSONFormatError(path, f"{where}.objectId = {oid}", "object ids that occur once")
        if not isinstance(label, str):
            raise JSONFormatError(path, f"{where}.label = {label!r:.40}", "the raw category, a string")
        if not isinstance(segs, list) or not all(_is_index(s) for s in segs):
            raise JSONFormatError(path, f"{where}.segments", "a list of segment ids (integers >= 0)")
        seen.add(oid)
        out.append((oid + 1, label, segs))
    return out


def read_segments(path: Path, n_vertices: int) -> np.ndarray:
    """``segIndices``: (N,) int64, one segment id per vertex of the mesh."""
    data = load_json(path)
    seg = data.get("segIndices") if isinstance(data, dict) else None
    what = f"segIndices: one segment id (an integer >= 0) per vertex of the mesh ({n_vertices} vertices)"
    if not isinstance(seg, list):
        raise JSONFormatError(path, "segIndices", what)
    try:
        arr = np.asarray(seg) if seg else np.zeros(0, np.int64)
    except (ValueError, OverflowError):  # ragged or huge entries
        arr = np.zeros(0, object)
    if arr.ndim != 1 or arr.dtype.kind not in "iu" or (len(arr) and int(arr.min()) < 0):  # bool, float, str
        raise JSONFormatError(path, "segIndices", what)
    arr = arr.astype(np.int64)
    if len(arr) != n_vertices:
        raise JSONFormatError(path, f"segIndices of {len(arr)} entries", what)
    return arr


def instance_ids(path: Path, segments: np.ndarray, groups: list[tuple[int, str, list[int]]]) -> np.ndarray:
    """(N,) instance id per vertex: a vertex takes the group holding its segment (0: none). A segment named by
    two groups goes to the first (an annotation overlap some real scenes have; the later group loses it)."""
    top = int(segments.max()) + 1 if len(segments) else 0
    by_segment = np.zeros(max(top, 1), np.int64)
    for oid, _, segs in reversed(groups):  # reversed: the first group writes last and so keeps a shared segment
        s = np.asarray([x for x in segs if x < top], np.int64)
        by_segment[s] = oid
    ids = by_segment[segments] if len(segments) else np.zeros(0, np.int64)
    if groups and not (ids > 0).any():
        raise InstanceError(path, "segGroups", "segments that occur in segIndices of the segs.json (no vertex "
                            "belongs to any object: the two files are of different scenes?)")
    return ids


def _is_index(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


# ----------------------------------------------------------------------------------------------- the .txt
def read_alignment(path: Path) -> np.ndarray | None:
    """``axisAlignment = m00 m01 ... m33`` (16 numbers, row-major: p' = M @ [x, y, z, 1]) of ``<scene>.txt`` as
    (4, 4) float64, checked rigid; None when the file has no such line."""
    from oar_data.scan import rigid_error

    text = read_utf8(path, JSONFormatError, "the scene's metadata: lines 'key = value'")
    for n, line in enumerate(text.splitlines(), 1):
        key, _, value = line.partition("=")
        if key.strip() != "axisAlignment":
            continue
        try:
            numbers = [float(x) for x in value.split()]
        except ValueError:
            numbers = []
        item = f"line {n} axisAlignment"
        if len(numbers) != 16 or not np.all(np.isfinite(numbers)):
            raise JSONFormatError(path, item, "16 finite numbers (a 4x4 matrix, row-major)")
        m = np.array(numbers, np.float64).reshape(4, 4)
        why = rigid_error(m)
        if why is not None:
            raise JSONFormatError(path, f"{item} ({why})", "a rigid transform: rotation (det +1), finite "
                                  "translation, last row 0 0 0 1 (16 numbers, row-major)")
        if np.abs(m[:3, 3]).max() >= MAX_COORD:  # rigid, but it moves the scene where float32 loses its shape
            raise JSONFormatError(path, f"{item}: translation {m[:3, 3].tolist()} m",
                                  f"a translation that keeps the scene's {COORD_EXPECTED}")
        return m
    return None


# ----------------------------------------------------------------------------------------------- the mesh
def read_mesh_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ScanNet ``_vh_clean_2.ply`` -> vertices (N, 3) float32, colors (N, 3) uint8, faces (M, 3) int64.

    Binary little-endian (ScanNet's) or ASCII; vertex x y z and red green blue among any other scalar properties,
    faces a list of 3 indices (uchar count). Colours default to grey when the file has none."""
    data = _read_bytes(path)
    fmt, elements, start = _header(path, data)
    names = [e[0] for e in elements]
    if not names or names[0] != "vertex" or names[1:] not in ([], ["face"]):
        raise PLYFormatError(path, f"elements {names}", "element vertex, then optionally element face")
    vprops = elements[0][2]
    if any(p[0] == "list" for p in vprops) or not {"x", "y", "z"} <= {p[-1] for p in vprops}:
        raise PLYFormatError(path, "vertex properties", "scalar properties including x, y and z")
    vdtype = np.dtype([(p[-1], _ply_type(path, p[0])) for p in vprops])
    n, m = elements[0][1], elements[1][1] if len(elements) == 2 else 0
    if fmt == "ascii":
        vert, faces = _ascii_body(path, data[start:], vdtype, n, m)
    else:
        vert, faces = _binary_body(path, data, start, vdtype, n, m, elements)
    # float64 first: a double property of 1e39 is named by the bound below, not turned into inf by the cast.
    xyz = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    if not np.all(np.isfinite(xyz)):
        raise NonFiniteError(path, f"vertex {int(np.flatnonzero(~np.isfinite(xyz).all(1))[0])}",
                             "finite coordinates")
    check_coordinates(path, xyz)  # the bound of every vertex reader (oar_data.ply)
    xyz = xyz.astype(np.float32)
    names = vert.dtype.names
    colors = (np.stack([vert[c] for c in ("red", "green", "blue")], axis=1).clip(0, 255).astype(np.uint8)
              if {"red", "green", "blue"} <= set(names) else np.full((n, 3), 160, np.uint8))
    if len(faces) and (faces.min() < 0 or faces.max() >= n):
        raise PLYFormatError(path, "face vertex_indices", f"indices into the {n} vertices")
    return xyz, colors, faces


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise MissingFileError(path, f"file ({e.strerror})", "the scene's annotation mesh (PLY)") from None


def _ply_type(path: Path, name: str) -> str:
    if name not in _PLY_TYPES:
        raise PLYFormatError(path, f"property type {name!r}", f"one of {', '.join(sorted(_PLY_TYPES))}")
    return _PLY_TYPES[name]


def _header(path: Path, data: bytes) -> tuple[str, list, int]:
    """(format, [[name, count, [property words]]], offset of the body)."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise PLYFormatError(path, f"first bytes {data[:16]!r}", "a PLY file: 'ply' ... 'end_header'")
    start = data.find(b"\n", end) + 1
    fmt, elements = None, []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3 and words[1] in ("ascii", "binary_little_endian"):
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and re.fullmatch(r"\d+", words[2]):
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements and len(words) >= 3:
            elements[-1][2].append(tuple(words[1:]))
        else:
            raise PLYFormatError(path, f"header line {line!r}", "format ascii 1.0 or binary_little_endian 1.0, "
                                 "element and property lines")
    if fmt is None or start <= 0:
        raise PLYFormatError(path, "format line", "format ascii 1.0 or binary_little_endian 1.0")
    return fmt, elements, start


def _face_layout(path: Path, props: list[tuple]) -> tuple[str, str]:
    """(count type, index type) of ``property list <count> <index> vertex_indices``."""
    if len(props) != 1 or props[0][0] != "list" or len(props[0]) != 4 or props[0][3] not in ("vertex_indices",
                                                                                             "vertex_index"):
        raise PLYFormatError(path, f"face properties {props}", "'property list uchar int vertex_indices'")
    return _ply_type(path, props[0][1]), _ply_type(path, props[0][2])


def _binary_body(path: Path, data: bytes, start: int, vdtype: np.dtype, n: int, m: int, elements: list):
    need = start + n * vdtype.itemsize
    if len(data) < need:
        raise PLYFormatError(path, f"{len(data) - start} bytes of vertex data", f"{n} vertices of "
                             f"{vdtype.itemsize} bytes")
    vert = np.frombuffer(data, vdtype, n, start)
    if m == 0:
        return vert, np.zeros((0, 3), np.int64)
    count_t, index_t = _face_layout(path, elements[1][2])
    fdtype = np.dtype([("n", count_t), ("v", index_t, (3,))])  # triangles: every row the same size
    body = len(data) - need
    if body < m * fdtype.itemsize:
        raise PLYFormatError(path, f"{body} bytes of face data", f"{m} triangles of {fdtype.itemsize} bytes")
    faces = np.frombuffer(data, fdtype, m, need)
    if not (faces["n"] == 3).all():
        raise PLYFormatError(path, f"face {int(np.flatnonzero(faces['n'] != 3)[0])}", "triangles (3 indices)")
    return vert, faces["v"].astype(np.int64)


def _ascii_body(path: Path, body: bytes, vdtype: np.dtype, n: int, m: int):
    lines = body.split(b"\n")
    rows = [ln.split() for ln in lines[:n]]
    if len(rows) < n or any(len(r) != len(vdtype.names) for r in rows):
        raise PLYFormatError(path, "vertex rows", f"{n} rows of {len(vdtype.names)} numbers")
    try:
        table = np.array(rows, dtype=np.float64)
        faces = np.array([ln.split() for ln in lines[n:n + m]], dtype=np.int64).reshape(m, -1) if m else \
            np.zeros((0, 4), np.int64)
    except ValueError:
        raise PLYFormatError(path, "body", "numbers only") from None
    if faces.shape[1] != 4 or (m and not (faces[:, 0] == 3).all()):
        raise PLYFormatError(path, "face rows", f"{m} rows '3 i j k'")
    vert = np.zeros(n, vdtype)
    for j, name in enumerate(vdtype.names):
        vert[name] = table[:, j] if n else []
    return vert, faces[:, 1:]
