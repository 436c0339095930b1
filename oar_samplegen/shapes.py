"""Triangle meshes of the primitive parts objects are built from, at a given vertex spacing.

A part is a plain tuple in its object's local frame (x right, y back, z up, metres):
``("box", center (3,), size (3,), R (3, 3) | None)``, ``("cyl", bottom_center (3,), rx, ry, h)`` (capped, upright),
``("frustum", bottom_center (3,), r_bottom, r_top, h)`` (open, upright), ``("ell", center (3,), radii (3,))``,
``("plane", origin (3,), u (3,), v (3,))`` (one-sided rectangle origin + a u + b v, a, b in [0, 1]).
Vertices are spread evenly over each part's surface, so the vertex mean of an object approximates its
area-weighted centroid and area-weighted surface sampling sees every part.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

SEGMENT_TILE = 0.6  # metres: over-segmentation patches, like mesh.refined.0.010000.segs.v2.json


def _steps(length: float, spacing: float, minimum: int = 2) -> int:
    return max(minimum, int(round(length / spacing)) + 1)


@lru_cache(maxsize=4096)
def _grid_topology(nu: int, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameters a, b (nu * nv,) in [0, 1] and faces (m, 3) of an nu x nv vertex grid (cached: rooms repeat sizes)."""
    a = np.repeat(np.linspace(0, 1, nu), nv)
    b = np.tile(np.linspace(0, 1, nv), nu)
    idx = np.arange(nu * nv).reshape(nu, nv)
    q0, q1, q2, q3 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)])
    for arr in (a, b, faces):
        arr.flags.writeable = False
    return a, b, faces


def grid(origin: np.ndarray, u: np.ndarray, v: np.ndarray, spacing: float):
    """Rectangle origin + a u + b v -> vertices (n, 3), faces (m, 3) with normal u x v, tiles (n,) patch index."""
    lu, lv = float(np.sqrt(u @ u)), float(np.sqrt(v @ v))
    a, b, faces = _grid_topology(_steps(lu, spacing), _steps(lv, spacing))
    verts = origin + a[:, None] * u + b[:, None] * v
    tiles = np.floor(a * (lu / SEGMENT_TILE)) * 64 + np.floor(b * (lv / SEGMENT_TILE))
    return verts, faces, tiles.astype(np.int64)


def _ring_band(rings: np.ndarray, closed: bool = True) -> np.ndarray:
    """Faces joining consecutive rings of n points each; rings: (r, n) vertex indices."""
    a, b = rings[:-1], rings[1:]
    an, bn = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    if not closed:
        a, b, an, bn = a[:, :-1], b[:, :-1], an[:, :-1], bn[:, :-1]
    f1 = np.stack([a.ravel(), an.ravel(), bn.ravel()], 1)
    f2 = np.stack([a.ravel(), bn.ravel(), b.ravel()], 1)
    return np.concatenate([f1, f2])


def _ring_count(perimeter: float, spacing: float) -> int:
    return max(6, int(round(perimeter / spacing)))


def frustum(bottom: np.ndarray, r0: float, r1: float, h: float, spacing: float, ry_scale: float = 1.0):
    """Open upright (elliptic) frustum side: vertices (nz * n, 3) ring by ring, faces (m, 3), tiles (n,)."""
    n = _ring_count(np.pi * (r0 + r1), spacing)
    nz = _steps(np.hypot(h, r1 - r0), spacing)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0, 1, nz)
    r = (r0 + (r1 - r0) * z)[:, None]
    zz = np.broadcast_to(z[:, None] * h, (nz, n))
    verts = np.stack([r * np.cos(t), r * ry_scale * np.sin(t), zz], -1).reshape(-1, 3) + bottom
    faces = _ring_band(np.arange(nz * n).reshape(nz, n))
    tiles = (np.floor(z * h / SEGMENT_TILE)[:, None] * 64 + np.floor(t / (np.pi / 2))[None, :]).ravel()
    return verts, faces, tiles.astype(np.int64)


def _cap(ring: np.ndarray, centre: np.ndarray, rx: float, ry: float, n_rings: int, base: int, up: bool):
    """Close a ring of vertex indices (n,) lying at height centre[2] with n_rings - 1 inner rings and a centre vertex.

    Returns the new vertices (k, 3) (numbered from base) and the faces (m, 3)."""
    n = len(ring)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    s = np.linspace(0, 1, n_rings + 1)[1:-1, None]  # inner ring radii as fractions, innermost first
    inner = np.stack([s * rx * np.cos(t), s * ry * np.sin(t), np.zeros((n_rings - 1, n))], -1).reshape(-1, 3)
    verts = np.concatenate([[[0.0, 0.0, 0.0]], inner]) + centre
    rings = np.concatenate([base + 1 + np.arange((n_rings - 1) * n).reshape(n_rings - 1, n), ring[None]])
    fan = np.stack([np.full(n, base), rings[0], np.roll(rings[0], -1)], 1)
    faces = np.concatenate([fan, _ring_band(rings)[:, ::-1]])
    return verts, (faces if up else faces[:, ::-1])


def ellipsoid(center: np.ndarray, radii: np.ndarray, spacing: float):
    """UV ellipsoid: vertices (n, 3), faces (m, 3), tiles (n,)."""
    n = _ring_count(np.pi * (radii[0] + radii[1]), spacing)
    nl = _steps(np.pi * radii[2], spacing, minimum=4)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    phi = np.linspace(0, np.pi, nl)[1:-1, None]
    ring = np.stack([np.sin(phi) * np.cos(t), np.sin(phi) * np.sin(t), np.broadcast_to(-np.cos(phi), (nl - 2, n))], -1)
    ring = ring.reshape(-1, 3)
    verts = np.concatenate([[[0, 0, -1]], ring, [[0, 0, 1]]]) * radii + center
    rings = 1 + np.arange((nl - 2) * n).reshape(nl - 2, n)
    top = len(verts) - 1
    bottom_fan = np.stack([np.zeros(n, np.int64), np.roll(rings[0], -1), rings[0]], 1)
    top_fan = np.stack([np.full(n, top), rings[-1], np.roll(rings[-1], -1)], 1)
    faces = np.concatenate([bottom_fan, _ring_band(rings), top_fan])
    tiles = np.concatenate([[0], (rings * 0 + np.floor(t / (np.pi / 2))).ravel(), [0]])
    return verts, faces, tiles.astype(np.int64)


@lru_cache(maxsize=4096)
def _box_topology(nx: int, ny: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """The lattice points on the surface of an nx x ny x nz grid, shared by adjacent sides:
    parameters (n, 3) in [0, 1] and outward faces (m, 3)."""
    dims = np.array([nx, ny, nz])
    g = np.indices((nx, ny, nz)).reshape(3, -1).T
    on = (g == 0).any(1) | (g == dims - 1).any(1)
    idx = np.full(nx * ny * nz, -1, np.int64)
    idx[on] = np.arange(int(on.sum()))
    idx = idx.reshape(nx, ny, nz)
    faces = []
    for axis, cross_sign in ((0, 1), (1, -1), (2, 1)):  # sign of e_a x e_b along the axis for the remaining (a, b)
        for end, outward in ((0, -1), (-1, 1)):
            sl = np.take(idx, end, axis=axis)
            q0, q1, q2, q3 = sl[:-1, :-1].ravel(), sl[1:, :-1].ravel(), sl[1:, 1:].ravel(), sl[:-1, 1:].ravel()
            tri = np.concatenate([np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)])
            faces.append(tri if cross_sign == outward else tri[:, ::-1])
    params = g[on] / np.maximum(dims - 1, 1)
    params.flags.writeable = False
    out = np.concatenate(faces)
    out.flags.writeable = False
    return params, out


def box(center: np.ndarray, size: np.ndarray, spacing: float, rot: np.ndarray | None = None):
    """Closed box whose six sides share their edge vertices; rot (3, 3) turns it about its centre."""
    size = np.asarray(size, dtype=np.float64)
    params, faces = _box_topology(*(_steps(float(L), spacing) for L in size))
    local = (params - 0.5) * size
    t = np.floor((params * size) / SEGMENT_TILE).astype(np.int64)
    tiles = t[:, 0] * 4096 + t[:, 1] * 64 + t[:, 2]
    if rot is not None:
        local = local @ np.asarray(rot).T
    return local + center, faces, tiles


def cylinder(bottom: np.ndarray, rx: float, ry: float, h: float, spacing: float):
    """Capped upright elliptic cylinder; the caps share the side's first and last rings."""
    verts, faces, tiles = frustum(bottom, rx, rx, h, spacing, ry_scale=ry / rx)
    n = _ring_count(2 * np.pi * rx, spacing)
    rings = np.arange(len(verts)).reshape(-1, n)
    n_rings = _steps(max(rx, ry), spacing) - 1
    vb, fb = _cap(rings[0], np.asarray(bottom, float), rx, ry, n_rings, len(verts), up=False)
    vt, ft = _cap(rings[-1], np.asarray(bottom, float) + [0, 0, h], rx, ry, n_rings, len(verts) + len(vb), up=True)
    cap_tiles = np.full(len(vb) + len(vt), 1 << 12)
    return np.concatenate([verts, vb, vt]), np.concatenate([faces, fb, ft]), np.concatenate([tiles, cap_tiles])


def _concat(parts, tile_stride: int):
    """Join (verts, faces, tiles) meshes; faces re-indexed, tiles kept apart per piece."""
    verts, faces, tiles, base = [], [], [], 0
    for k, (v, f, t) in enumerate(parts):
        verts.append(v)
        faces.append(f + base)
        tiles.append(t + k * tile_stride)
        base += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(tiles)


def part_mesh(part: tuple, spacing: float):
    """One part tuple (see module docstring) -> vertices (n, 3), faces (m, 3), tiles (n,)."""
    kind = part[0]
    if kind == "box":
        return box(np.asarray(part[1], float), np.asarray(part[2], float), spacing, part[3] if len(part) > 3 else None)
    if kind == "cyl":
        return cylinder(np.asarray(part[1], float), part[2], part[3], part[4], spacing)
    if kind == "frustum":
        return frustum(np.asarray(part[1], float), part[2], part[3], part[4], spacing)
    if kind == "ell":
        return ellipsoid(np.asarray(part[1], float), np.asarray(part[2], float), spacing)
    if kind == "plane":
        return grid(np.asarray(part[1], float), np.asarray(part[2], float), np.asarray(part[3], float), spacing)
    raise ValueError(f"part kind {kind!r}: expected box, cyl, frustum, ell or plane")


def parts_mesh(parts: list[tuple], spacing: float):
    """All parts of one object -> vertices (n, 3), faces (m, 3), segment keys (n,) unique per part and tile."""
    return _concat([part_mesh(p, spacing) for p in parts], tile_stride=1 << 20)


def part_area(part: tuple) -> float:
    """Surface area of a part in m^2 (used to size vertex budgets and to weight centroids)."""
    kind = part[0]
    if kind == "box":
        x, y, z = part[2]
        return 2 * (x * y + y * z + x * z)
    if kind == "cyl":
        rx, ry, h = part[2], part[3], part[4]
        return np.pi * (rx + ry) * h + 2 * np.pi * rx * ry
    if kind == "frustum":
        return np.pi * (part[2] + part[3]) * np.hypot(part[4], part[3] - part[2])
    if kind == "ell":
        a, b, c = part[2]
        p = 1.6075
        return 4 * np.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p)
    return float(np.linalg.norm(np.cross(part[2], part[3])))


def part_bounds(part: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo (3,), hi (3,)) of one part in its local frame."""
    kind = part[0]
    if kind == "box":
        h = np.asarray(part[2], float) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        if len(part) > 3 and part[3] is not None:
            corners = corners @ np.asarray(part[3]).T
        return corners.min(0) + part[1], corners.max(0) + part[1]
    if kind in ("cyl", "frustum"):
        b = np.asarray(part[1], float)
        rx = part[2] if kind == "cyl" else max(part[2], part[3])
        ry = part[3] if kind == "cyl" else rx
        h = part[4]
        return b - [rx, ry, 0], b + [rx, ry, h]
    if kind == "ell":
        return np.asarray(part[1], float) - part[2], np.asarray(part[1], float) + part[2]
    o, u, v = (np.asarray(p, float) for p in part[1:4])
    pts = np.stack([o, o + u, o + v, o + u + v])
    return pts.min(0), pts.max(0)


def parts_bounds(parts: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo (3,), hi (3,)) of all parts."""
    b = [part_bounds(p) for p in parts]
    return np.min([lo for lo, _ in b], axis=0), np.max([hi for _, hi in b], axis=0)
