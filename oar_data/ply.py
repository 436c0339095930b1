"""Read 3RScan v2 ``labels.instances*.v2.ply`` (``ascii 1.0`` and ``binary_little_endian 1.0``).

The vertex layout is fixed (docs/formats.md): x y z float, red green blue uchar, objectId globalId ushort,
NYU40 Eigen13 RIO27 uchar; faces are optional triangles (``property list uchar uint|int vertex_indices``).
VERTEX_LAYOUT says it once; the column counts, label ranges and dtypes below are derived from it, and the
sample generator's writer (oar_samplegen/ply_writer.py) uses them too. ASCII is parsed with pandas' C reader
(faster than trimesh: bench/data.py ply, docs/performance.md), with ``np.fromstring`` as the general-whitespace
fallback and a per-row pass only to word an error.
"""
from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass

import numpy as np
import pandas as pd

from oar_data.descriptors import EPS
from oar_data.errors import MissingFileError, NonFiniteError, PLYFormatError, PLYTruncatedError
from oar_data.types import PlyScan

# Finite is not enough: float32, the dtype of a scan's vertices and of the shards' points, spaces its values
# 2^(e-23) apart in [2^e, 2^(e+1)). Beyond MAX_COORD that spacing exceeds the sampling scale, the 1 mm that the
# descriptors still tell apart (descriptors.EPS), and an object's points snap onto a grid coarser than the object
# (at 1e20 m every x of an object is one value): its shape is lost without any error. 2^14 = 16384 m; real scans
# lie within tens of metres, so a coordinate beyond it is a file in other units, or a far transform.
MAX_COORD = 2.0 ** (math.floor(math.log2(EPS)) + 24)
COORD_EXPECTED = (f"coordinates within ±{MAX_COORD:g} m: beyond, the float32 spacing of the stored points exceeds "
                  f"the sampling scale ({EPS * 1e3:g} mm) and an object's points collapse (a file in other units "
                  "than metres, or a transform far out of range?)")

VERTEX_LAYOUT = (
    ("float", "x"), ("float", "y"), ("float", "z"),
    ("uchar", "red"), ("uchar", "green"), ("uchar", "blue"),
    ("ushort", "objectId"), ("ushort", "globalId"),
    ("uchar", "NYU40"), ("uchar", "Eigen13"), ("uchar", "RIO27"),
)
_LAYOUT_TEXT = ", ".join(f"{t} {n}" for t, n in VERTEX_LAYOUT)
N_COLUMNS = len(VERTEX_LAYOUT)
N_XYZ = sum(t == "float" for t, _ in VERTEX_LAYOUT)  # the leading float columns; the others are labels
LABEL_NAMES = tuple(n for _, n in VERTEX_LAYOUT[N_XYZ:])
NUMPY_TYPES = {"float": "<f4", "uchar": "u1", "ushort": "<u2", "uint": "<u4", "int": "<i4"}
LABEL_DTYPES = tuple(np.dtype(NUMPY_TYPES[t]).type for t, _ in VERTEX_LAYOUT[N_XYZ:])
LABEL_MAX = tuple(int(np.iinfo(d).max) for d in LABEL_DTYPES)
VERTEX_DTYPE = np.dtype([(n, NUMPY_TYPES[t]) for t, n in VERTEX_LAYOUT])
# PLY allows both the classic and the sized type names; community tools write either.
_TYPE_ALIASES = {"float32": "float", "uint8": "uchar", "uint16": "ushort", "uint32": "uint", "int32": "int"}
_FORMATS = ("ascii", "binary_little_endian")
_FACE_TEXT = "'property list uchar uint vertex_indices' (or 'uchar int')"
_PANDAS_DTYPES = {j: np.float64 if t == "float" else np.int64 for j, (t, _) in enumerate(VERTEX_LAYOUT)}
_NEWLINE = ord("\n")


@dataclass(frozen=True)
class _Header:
    """What the header says: ``fmt`` in _FORMATS, ``face_index`` 'uint' or 'int', ``data_start`` byte offset."""

    fmt: str
    n_vertices: int
    n_faces: int
    face_index: str
    data_start: int


def read_ply(path: str | os.PathLike, data: bytes | None = None) -> PlyScan:
    """Read one ``labels.instances[.align].annotated.v2.ply``; faces: (M, 3) int64, M may be 0.

    data: the file's bytes where the caller has read them already (`oar turn-dataset` checks the very bytes it
    then turns: one read, and nothing can change in between); read from ``path`` when None. Errors name ``path``.
    """
    path = os.fspath(path)
    data = _read_bytes(path) if data is None else data
    header = _parse_header(path, data)
    if header.fmt == "ascii":
        xyz, labels, faces = _read_ascii(path, data, header)
    else:
        xyz, labels, faces = _read_binary(path, data, header)
    with np.errstate(over="ignore"):  # beyond float32 range becomes inf, reported just below
        vertices = np.ascontiguousarray(xyz, dtype=np.float32)
    _check_finite(path, vertices)
    check_coordinates(path, vertices)
    _check_faces(path, faces, header.n_vertices)
    return PlyScan(path, vertices, np.stack(labels[:3], axis=1), *labels[3:], faces)


def _read_bytes(path: str) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise MissingFileError(path, "file", "a PLY file at this path") from None


# ---------------------------------------------------------------- header


def _parse_header(path: str, data: bytes) -> _Header:
    """Walk the header lines up to ``end_header``; checks the magic, format and both element layouts."""
    lines, data_start = _header_lines(path, data)
    fmt, elements = None, []  # elements: [name, count, [property tuples]]
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = _parse_format(path, line, words, fmt, elements)
        elif words[0] == "element":
            elements.append(_parse_element(path, line, words, fmt))
        elif words[0] == "property" and elements:
            elements[-1][2].append(tuple(_TYPE_ALIASES.get(w, w) for w in words[1:]))
        else:
            raise PLYFormatError(path, f"header line {line!r}", "comment, obj_info, format, element or property")
    names = [e[0] for e in elements]
    if names not in (["vertex"], ["vertex", "face"]):
        raise PLYFormatError(path, f"elements {names}", "element vertex, then optionally element face")
    _check_vertex_layout(path, elements[0][2])
    face_index = _face_index_type(path, elements[1][2]) if len(elements) == 2 else "uint"
    n_faces = elements[1][1] if len(elements) == 2 else 0
    return _Header(fmt, elements[0][1], n_faces, face_index, data_start)


def _header_lines(path: str, data: bytes) -> tuple[list[str], int]:
    """Header lines (\\r stripped) and the offset of the first byte after ``end_header``."""
    if not data.startswith(b"ply") or data[3:4] not in (b"\n", b"\r"):
        raise PLYFormatError(path, f"first bytes {data[:16]!r}", "a PLY file starting with the line 'ply'")
    lines, pos = [], 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise PLYFormatError(path, "header", "a line 'end_header'")
        line = data[pos:end].rstrip(b"\r").decode("ascii", errors="replace")
        pos = end + 1
        if line.strip() == "end_header":
            return lines, pos
        lines.append(line)


def _parse_format(path: str, line: str, words: list[str], fmt: str | None, elements: list) -> str:
    if fmt is not None or elements or len(words) != 3 or words[1] not in _FORMATS or words[2] != "1.0":
        raise PLYFormatError(path, f"header line {line!r}", "one 'format ascii 1.0' or "
                             "'format binary_little_endian 1.0' line before the elements")
    return words[1]


def _parse_element(path: str, line: str, words: list[str], fmt: str | None) -> list:
    if fmt is None:
        raise PLYFormatError(path, f"header line {line!r}", "a 'format' line before the first element")
    if len(words) != 3 or not words[2].isdigit():
        raise PLYFormatError(path, f"header line {line!r}", "'element <name> <count>'")
    return [words[1], int(words[2]), []]


def _check_vertex_layout(path: str, props: list[tuple[str, ...]]) -> None:
    """The 3RScan v2 vertex properties, exactly and in order."""
    for k in range(max(len(props), len(VERTEX_LAYOUT))):
        found = " ".join(props[k]) if k < len(props) else "nothing"
        want = " ".join(VERTEX_LAYOUT[k]) if k < len(VERTEX_LAYOUT) else "no more properties"
        if found != want:
            raise PLYFormatError(path, f"vertex property {k}: found {found!r}",
                                 f"{want!r} (3RScan v2 layout: {_LAYOUT_TEXT})")


def _face_index_type(path: str, props: list[tuple[str, ...]]) -> str:
    """'uint' or 'int' from ``property list uchar uint|int vertex_indices``."""
    ok = (len(props) == 1 and len(props[0]) == 4 and props[0][:2] == ("list", "uchar")
          and props[0][2] in ("uint", "int") and props[0][3] in ("vertex_indices", "vertex_index"))
    if not ok:
        found = "; ".join(" ".join(p) for p in props) or "nothing"
        raise PLYFormatError(path, f"face properties: found {found!r}", _FACE_TEXT)
    return props[0][2]


# ---------------------------------------------------------------- ascii


def _read_ascii(path: str, data: bytes, h: _Header) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """xyz (N, 3) float, the label columns typed, faces (M, 3) int64."""
    start = h.data_start
    if len(data) > start and not data.endswith(b"\n"):
        data += b"\n"  # a missing final newline must not hide the last row
    body = np.frombuffer(data, dtype=np.uint8, offset=start)  # a view: slicing bytes would copy the whole body
    split = _after_row(path, body, h.n_vertices)
    xyz, labels = _ascii_vertices(path, data[start:start + split], h.n_vertices, at_end=split == len(body))
    faces = _ascii_faces(path, data[start + split:], h.n_faces)
    return xyz, _typed_labels(path, labels), faces


def _after_row(path: str, body: np.ndarray, n: int) -> int:
    """Offset just past the n-th newline of ``body`` (uint8), 0 for n = 0; PLYTruncatedError when there are fewer.

    Listing every newline would build an index of the whole body; instead guess the vertex block's end from the
    mean length of its first rows, count the newlines up to there (one vectorised compare) and find the n-th one in
    a small window either side of the guess."""
    if n == 0:
        return 0
    head = np.flatnonzero(body[:1 << 16] == _NEWLINE)
    if len(head) >= n:
        return int(head[n - 1]) + 1
    row = (int(head[-1]) + 1) / len(head) if len(head) else 1 << 16  # mean row length in bytes
    end = min(len(body), int(n * row * 1.02) + 1)
    found = np.count_nonzero(body[:end] == _NEWLINE)
    while found < n and end < len(body):
        more = min(len(body), end + max(int((n - found) * row * 1.1), 1 << 16))
        found += np.count_nonzero(body[end:more] == _NEWLINE)
        end = more
    if found < n:
        raise PLYTruncatedError(path, f"vertex rows: found {found}", f"{n} (element vertex {n})")
    back = found - n + 1  # the n-th newline is the back-th last one before ``end``
    width = int(back * row * 2) + 4096
    while True:
        lo = max(0, end - width)
        at = np.flatnonzero(body[lo:end] == _NEWLINE)
        if len(at) >= back:
            return lo + int(at[len(at) - back]) + 1
        width *= 4


def _ascii_vertices(path: str, text: bytes, n: int, at_end: bool) -> tuple[np.ndarray, list[np.ndarray] | np.ndarray]:
    """xyz (n, 3) and the labels as parsed numbers (not yet range-checked): one int64 column per label from the
    fast path, or an (n, labels) float64 array from the general one."""
    if n == 0:
        return np.zeros((0, N_XYZ)), np.zeros((0, len(LABEL_NAMES)))
    fast = _vertices_pandas(text, n)
    if fast is not None:
        return fast
    values = _fromstring(text, np.float64)  # any whitespace, nan/inf spelled out
    if values is None or values.size != N_COLUMNS * n:
        _explain_rows(path, text, "vertex", n, N_COLUMNS, at_end)
    values = values.reshape(n, N_COLUMNS)
    return values[:, :N_XYZ], values[:, N_XYZ:]


def _vertices_pandas(text: bytes, n: int) -> tuple[np.ndarray, list[np.ndarray]] | None:
    """The fast path for single-space-separated rows; None when the rows need the general parser."""
    try:
        # Typed columns: no inference pass; a token that is not a plain number of its column's kind raises.
        df = pd.read_csv(io.BytesIO(text), sep=" ", header=None, engine="c", na_filter=False,
                         low_memory=False, dtype=_PANDAS_DTYPES)  # one chunk: no mixed-dtype columns
    except (ValueError, TypeError, OverflowError, pd.errors.EmptyDataError):
        return None
    kinds = [dt.kind for dt in df.dtypes]
    # A short row or a stray space shifts or drops a column: let fromstring decide.
    if df.shape != (n, N_COLUMNS) or any(k != "f" for k in kinds[:N_XYZ]) or any(k != "i" for k in kinds[N_XYZ:]):
        return None
    return df.iloc[:, :N_XYZ].to_numpy(np.float64), [df[j].to_numpy() for j in range(N_XYZ, N_COLUMNS)]


def _ascii_faces(path: str, text: bytes, m: int) -> np.ndarray:
    """Faces (m, 3) int64 from rows '3 i j k'; the text is everything after the vertex rows."""
    values = _fromstring(text, np.int64)
    if values is not None and values.size == 4 * m and (m == 0 or (values[::4] == 3).all()):
        return values.reshape(m, 4)[:, 1:].copy()
    _explain_rows(path, text, "face", m, 4, at_end=True)


def _fromstring(text: bytes, dtype: type) -> np.ndarray | None:
    """Whitespace-separated numbers, or None for unparsable text."""
    if text.isspace() or not text:
        return np.zeros(0, dtype)  # np.fromstring returns one bogus element for blank text
    try:
        return np.fromstring(text, dtype=dtype, sep=" ")
    except ValueError:
        return None


def _explain_rows(path: str, text: bytes, element: str, n_rows: int, n_values: int, at_end: bool):
    """Slow pass over rows that failed the vectorised parse: raise an error naming the first bad row."""
    rows = text.split(b"\n")[:-1] if text.endswith(b"\n") else text.split(b"\n")
    parse = int if element == "face" else float
    for i, row in enumerate(rows[:n_rows]):
        tokens = row.split()
        for tok in tokens:
            if not _parses(tok, parse):
                raise PLYFormatError(path, f"{element} row {i}: value {tok.decode(errors='replace')!r}",
                                     "an integer" if parse is int else "a number")
        if element == "face" and tokens and int(tokens[0]) != 3:
            raise PLYFormatError(path, f"face {i}: {int(tokens[0])} vertex indices", "3 (triangles only)")
        if len(tokens) != n_values:
            cut = at_end and i == len(rows) - 1 and len(tokens) < n_values
            cls = PLYTruncatedError if cut else PLYFormatError
            raise cls(path, f"{element} row {i}: found {len(tokens)} values", f"{n_values}")
    if len(rows) < n_rows:
        raise PLYTruncatedError(path, f"{element} rows: found {len(rows)}", f"{n_rows} (element {element} {n_rows})")
    if any(row.strip() for row in rows[n_rows:]):
        raise PLYFormatError(path, f"data after the {n_rows} {element} rows", "end of file (header counts)")
    raise PLYFormatError(path, f"{element} rows", f"{n_values} whitespace-separated numbers per row")


def _parses(token: bytes, parse: type) -> bool:
    try:
        parse(token)
    except ValueError:
        return False
    return b"_" not in token  # Python accepts '1_0'; PLY readers do not


def _typed_labels(path: str, labels: list[np.ndarray] | np.ndarray) -> list[np.ndarray]:
    """labels: 8 integer columns or (N, 8) numbers -> 8 typed columns; each value must be an integer in its
    type's range."""
    cols = labels if isinstance(labels, list) else [labels[:, j] for j in range(len(LABEL_NAMES))]
    out = []
    for name, hi, dtype, col in zip(LABEL_NAMES, LABEL_MAX, LABEL_DTYPES, cols):
        if col.dtype.kind in "iu" and (not col.size or (col.min() >= 0 and col.max() <= hi)):
            out.append(col.astype(dtype))  # two reductions instead of three compares and a floor
            continue
        bad = ~((col >= 0) & (col <= hi) & (col == np.floor(col)))  # NaN fails every comparison
        if bad.any():
            i = int(np.argmax(bad))
            raise PLYFormatError(path, f"vertex {i} {name} = {col[i]}", f"an integer in 0..{hi}")
        out.append(col.astype(dtype))
    return out


# ---------------------------------------------------------------- binary


def _read_binary(path: str, data: bytes, h: _Header) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Fixed-size records: 22-byte vertices, 13-byte triangles ('uchar' count + 3 indices)."""
    size = VERTEX_DTYPE.itemsize * h.n_vertices
    have = len(data) - h.data_start
    if have < size:
        raise PLYTruncatedError(path, f"vertex data: found {have} bytes",
                                f"{size} bytes ({h.n_vertices} vertices of {VERTEX_DTYPE.itemsize} bytes)")
    rec = np.frombuffer(data, VERTEX_DTYPE, count=h.n_vertices, offset=h.data_start)
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
    labels = [rec[name].copy() for name in LABEL_NAMES]
    return xyz, labels, _binary_faces(path, data, h.data_start + size, h)


def _binary_faces(path: str, data: bytes, start: int, h: _Header) -> np.ndarray:
    dtype = np.dtype([("n", "u1"), ("v", NUMPY_TYPES[h.face_index], (3,))])
    whole = (len(data) - start) // dtype.itemsize
    rec = np.frombuffer(data, dtype, count=min(whole, h.n_faces), offset=start)
    # Records stay aligned up to the first non-triangle, so it is reported at its true index.
    bad = np.flatnonzero(rec["n"] != 3)
    if bad.size:
        raise PLYFormatError(path, f"face {bad[0]}: {rec['n'][bad[0]]} vertex indices", "3 (triangles only)")
    if whole < h.n_faces:
        raise PLYTruncatedError(path, f"face data: found {len(data) - start} bytes",
                                f"{dtype.itemsize * h.n_faces} bytes ({h.n_faces} faces of {dtype.itemsize} bytes)")
    tail = data[start + dtype.itemsize * h.n_faces:]
    if tail.strip():
        raise PLYFormatError(path, f"{len(tail)} bytes after the last face", "end of file (header counts)")
    return rec["v"].astype(np.int64)


# ---------------------------------------------------------------- checks


def _check_finite(path: str, vertices: np.ndarray) -> None:
    if np.isfinite(vertices).all():  # the common case without a per-row reduction
        return
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise NonFiniteError(path, f"vertex {i} coordinates {vertices[i].tolist()}", "finite x y z")


def far_vertex(vertices: np.ndarray) -> int | None:
    """The first vertex (a row of finite coordinates) with a coordinate of magnitude MAX_COORD or more, or None."""
    if not len(vertices) or np.abs(vertices).max() < MAX_COORD:  # the common case: one reduction, no row masks
        return None
    return int(np.argmax((np.abs(vertices) >= MAX_COORD).any(axis=1)))


def check_coordinates(path: str | os.PathLike, vertices: np.ndarray, error: type = NonFiniteError,
                      moved_by: str | None = None) -> None:
    """The coordinate bound of every reader of vertices (3RScan PLY, any mesh, ScanNet): ``error`` (an OARDataError
    class) naming ``path`` and the first of the finite ``vertices`` (N, 3) with a coordinate at ±MAX_COORD or
    beyond. Check before a cast to float32 where the file holds wider floats (1e39 would become inf and lose the
    reason). ``moved_by``: the transform that put the vertices there, named in the item (``path`` is then the file
    holding it), so the error blames the transform and not a mesh whose own coordinates are fine."""
    i = far_vertex(vertices)
    if i is None:
        return
    xyz = np.asarray(vertices[i], np.float64).tolist()
    if moved_by is None:
        raise error(path, f"vertex {i} coordinates {xyz}", COORD_EXPECTED)
    raise error(path, f"{moved_by} moves vertex {i} to {xyz}", f"a transform that keeps the scan's {COORD_EXPECTED}")


def _check_faces(path: str, faces: np.ndarray, n_vertices: int) -> None:
    if not faces.size or (faces.min() >= 0 and faces.max() < n_vertices):  # two reductions, no (M, 3) masks
        return
    bad = ((faces < 0) | (faces >= n_vertices)).any(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise PLYFormatError(path, f"face {i} vertex indices {faces[i].tolist()}",
                             f"indices in 0..{n_vertices - 1} (element vertex {n_vertices})")
