"""Write 3RScan v2 ``labels.instances*.v2.ply`` files, the sample generator's meshes: the layout that
oar_data.ply reads (VERTEX_LAYOUT and what it derives), ASCII or binary little-endian, written atomically."""
from __future__ import annotations

import os

import numpy as np

from oar_data.atomic import atomic_path
from oar_data.ply import LABEL_DTYPES, LABEL_MAX, LABEL_NAMES, N_COLUMNS, N_XYZ, VERTEX_DTYPE, VERTEX_LAYOUT

# 9 significant digits round-trip float32.
_VERTEX_FMT = " ".join("%.9g" if t == "float" else "%d" for t, _ in VERTEX_LAYOUT) + "\n"


def write_ply(path: str | os.PathLike, vertices: np.ndarray, colors: np.ndarray, object_ids: np.ndarray,
              global_ids: np.ndarray, nyu40: np.ndarray, eigen13: np.ndarray, rio27: np.ndarray,
              faces: np.ndarray | None, binary: bool = False) -> None:
    """Write the docs/formats.md layout atomically (oar_data.atomic, a temporary name of its own per writer).

    vertices: (N, 3) finite; colors: (N, 3) in 0..255; object_ids, global_ids: (N,) in 0..65535;
    nyu40, eigen13, rio27: (N,) in 0..255; faces: (M, 3) indices in 0..N-1, or None for no faces.
    ASCII floats use 9 significant digits, which round-trip float32 exactly.
    """
    xyz = np.asarray(vertices, dtype=np.float32)
    n = _check_shape("vertices", xyz, 2)
    if not np.isfinite(xyz).all():
        raise ValueError("vertices: expected finite coordinates")
    rgb = np.asarray(colors)
    if rgb.shape != (n, 3):
        raise ValueError(f"colors: expected shape ({n}, 3), got {rgb.shape}")
    columns = [rgb[:, 0], rgb[:, 1], rgb[:, 2], *map(np.asarray, (object_ids, global_ids, nyu40, eigen13, rio27))]
    labels = [_checked_label(name, col, n, hi, dtype)
              for name, col, hi, dtype in zip(LABEL_NAMES, columns, LABEL_MAX, LABEL_DTYPES)]
    tri = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces)
    _check_shape("faces", tri, 2)
    if tri.size and (tri.dtype.kind not in "iu" or tri.min() < 0 or tri.max() >= n):
        raise ValueError(f"faces: expected integer vertex indices in 0..{n - 1}")
    header = _header_text(n, len(tri), "binary_little_endian" if binary else "ascii").encode("ascii")
    body = _binary_body(xyz, labels, tri) if binary else _ascii_body(xyz, labels, tri)
    _atomic_write(os.fspath(path), header + body)


def _check_shape(name: str, a: np.ndarray, ndim: int) -> int:
    if a.ndim != ndim or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {a.shape}")
    return a.shape[0]


def _checked_label(name: str, col: np.ndarray, n: int, hi: int, dtype: type) -> np.ndarray:
    if col.shape != (n,) or col.dtype.kind not in "iub":
        raise ValueError(f"{name}: expected ({n},) integers, got {col.shape} {col.dtype}")
    if n and (col.min() < 0 or col.max() > hi):
        raise ValueError(f"{name}: expected values in 0..{hi}")
    return col.astype(dtype)


def _header_text(n: int, m: int, fmt: str) -> str:
    props = "".join(f"property {t} {name}\n" for t, name in VERTEX_LAYOUT)
    return (f"ply\nformat {fmt} 1.0\nelement vertex {n}\n{props}"
            f"element face {m}\nproperty list uchar uint vertex_indices\nend_header\n")


def _ascii_body(xyz: np.ndarray, labels: list[np.ndarray], faces: np.ndarray) -> bytes:
    """One ``%`` over the whole text: formatting row by row in Python is many times slower."""
    rows = np.empty((len(xyz), N_COLUMNS), dtype=object)  # Python floats and ints, so %.9g and %d both apply
    rows[:, :N_XYZ] = xyz.astype(np.float64)
    for j, col in enumerate(labels):
        rows[:, N_XYZ + j] = col.astype(np.int64)
    tri = np.empty((len(faces), 4), dtype=np.int64)
    tri[:, 0], tri[:, 1:] = 3, faces
    text = (_VERTEX_FMT * len(xyz)) % tuple(rows.ravel().tolist())
    text += ("%d %d %d %d\n" * len(tri)) % tuple(tri.ravel().tolist())
    return text.encode("ascii")


def _binary_body(xyz: np.ndarray, labels: list[np.ndarray], faces: np.ndarray) -> bytes:
    rec = np.empty(len(xyz), VERTEX_DTYPE)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    for name, col in zip(LABEL_NAMES, labels):
        rec[name] = col
    tri = np.empty(len(faces), np.dtype([("n", "u1"), ("v", "<u4", (3,))]))
    tri["n"], tri["v"] = 3, faces
    return rec.tobytes() + tri.tobytes()


def _atomic_write(path: str, payload: bytes) -> None:
    """Readers never see a half-written file; concurrent writers of one path leave one whole file."""
    with atomic_path(path, unique=True) as tmp:
        with open(tmp, "xb") as fh:  # 'x' honours the umask, unlike mkstemp's 0600
            fh.write(payload)
