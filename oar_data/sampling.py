"""Seeded point sampling of object instances: area-weighted on faces, vertices otherwise."""
from __future__ import annotations

import zlib

import numpy as np


def object_rng(seed: int, scan_id: str, instance: int) -> np.random.Generator:
    """One generator per (seed, scan, object): the draw does not depend on job count or order."""
    return np.random.default_rng([seed, zlib.crc32(scan_id.encode()), instance])


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """vertices: (N, 3), faces: (M, 3) -> (M,) float64 triangle areas, |(b - a) × (c - a)| / 2.

    Computed per coordinate column with ``take`` (faster than gathering (M, 3, 3) triangles, a temporary it never
    builds; the same bits)."""
    x, y, z = (np.ascontiguousarray(vertices[:, k], dtype=np.float64) for k in range(3))
    i, j, k = (np.ascontiguousarray(faces[:, c]) for c in range(3))
    ax, ay, az = x.take(i), y.take(i), z.take(i)
    ux, uy, uz = x.take(j) - ax, y.take(j) - ay, z.take(j) - az
    vx, vy, vz = x.take(k) - ax, y.take(k) - ay, z.take(k) - az
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def faces_by_object(object_ids: np.ndarray, faces: np.ndarray, vertices: np.ndarray | None = None,
                    wanted=None) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
    """Faces whose three vertices belong to the same object, grouped: objectId -> ((M_i, 3) faces, (M_i,) areas).

    Areas are computed for all kept faces in one pass when ``vertices`` is given (None otherwise). ``wanted``
    (objectIds), when given, keeps only those objects: the same arrays for them, no work for the others
    (unlabelled geometry, objects outside the sub-graphs)."""
    if len(faces) == 0:
        return {}
    ids = object_ids[faces]
    same = (ids[:, 0] == ids[:, 1]) & (ids[:, 1] == ids[:, 2])
    if wanted is not None:
        same &= np.isin(ids[:, 0], np.fromiter(wanted, np.int64))
    keep = np.flatnonzero(same)
    owner = ids[keep, 0]
    order = np.argsort(owner, kind="stable")
    f, owner = faces.take(keep[order], axis=0), owner[order]
    area = face_areas(vertices, f) if vertices is not None else None
    uniq, start = np.unique(owner, return_index=True)
    bounds = np.append(start, len(owner))
    return {int(u): (f[bounds[k]:bounds[k + 1]], None if area is None else area[bounds[k]:bounds[k + 1]])
            for k, u in enumerate(uniq)}


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator,
                   area: np.ndarray | None = None) -> np.ndarray | None:
    """vertices: (N, 3), faces: (M, 3), area: (M,) or None (computed) -> (n, 3) float32 area-weighted points, or
    None if the total area is zero. Only the n picked triangles are gathered."""
    if area is None:
        area = face_areas(vertices, faces)
    total = area.sum()
    if not np.isfinite(total) or total <= 0:
        return None
    pick = np.searchsorted(np.cumsum(area) / total, rng.random(n), side="right").clip(0, len(faces) - 1)
    u, v = rng.random(n), rng.random(n)
    su = np.sqrt(u)  # uniform barycentric coordinates
    a, b, c = 1 - su, su * (1 - v), su * v
    t = vertices[faces[pick]].astype(np.float64)
    return (a[:, None] * t[:, 0] + b[:, None] * t[:, 1] + c[:, None] * t[:, 2]).astype(np.float32)


def sample_vertices(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """points: (V, 3), V ≥ 1 -> (n, 3): without replacement when V ≥ n, else all of them plus repeats."""
    if len(points) >= n:
        return points[np.sort(rng.choice(len(points), n, replace=False))].astype(np.float32)
    extra = rng.choice(len(points), n - len(points), replace=True)
    return np.concatenate([points, points[extra]]).astype(np.float32)


def sample_object(vertices: np.ndarray, obj_vertex_idx: np.ndarray, obj_faces: np.ndarray | None, n: int,
                  rng: np.random.Generator, obj_areas: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) points of one object: surface sampling where it has faces of non-zero area, its vertices otherwise."""
    if obj_faces is not None and len(obj_faces):
        pts = sample_surface(vertices, obj_faces, n, rng, obj_areas)
        if pts is not None:
            return pts
    return sample_vertices(vertices[obj_vertex_idx], n, rng)
