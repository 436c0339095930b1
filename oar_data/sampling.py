"""Seeded point sampling of object instances: area-weighted on faces, vertices otherwise."""
from __future__ import annotations

import zlib

import numpy as np


def object_rng(seed: int, scan_id: str, instance: int) -> np.random.Generator:
    """One generator per (seed, scan, object): the draw does not depend on job count or order."""
    return np.random.default_rng([seed, zlib.crc32(scan_id.encode()), instance])


def faces_by_object(object_ids: np.ndarray, faces: np.ndarray) -> dict[int, np.ndarray]:
    """Faces whose three vertices belong to the same object, grouped: objectId -> (M_i, 3)."""
    if len(faces) == 0:
        return {}
    ids = object_ids[faces]
    same = (ids[:, 0] == ids[:, 1]) & (ids[:, 1] == ids[:, 2])
    f, owner = faces[same], ids[same, 0]
    order = np.argsort(owner, kind="stable")
    f, owner = f[order], owner[order]
    uniq, start = np.unique(owner, return_index=True)
    bounds = np.append(start, len(owner))
    return {int(u): f[bounds[k]:bounds[k + 1]] for k, u in enumerate(uniq)}


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray | None:
    """vertices: (N, 3), faces: (M, 3) -> (n, 3) float32 area-weighted points, or None if the area is zero."""
    tri = vertices[faces].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not np.isfinite(total) or total <= 0:
        return None
    pick = np.searchsorted(np.cumsum(area) / total, rng.random(n), side="right").clip(0, len(faces) - 1)
    u, v = rng.random(n), rng.random(n)
    su = np.sqrt(u)  # uniform barycentric coordinates
    a, b, c = 1 - su, su * (1 - v), su * v
    t = tri[pick]
    return (a[:, None] * t[:, 0] + b[:, None] * t[:, 1] + c[:, None] * t[:, 2]).astype(np.float32)


def sample_vertices(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """points: (V, 3), V ≥ 1 -> (n, 3): without replacement when V ≥ n, else all of them plus repeats."""
    if len(points) >= n:
        return points[np.sort(rng.choice(len(points), n, replace=False))].astype(np.float32)
    extra = rng.choice(len(points), n - len(points), replace=True)
    return np.concatenate([points, points[extra]]).astype(np.float32)


def sample_object(vertices: np.ndarray, obj_vertex_idx: np.ndarray, obj_faces: np.ndarray | None, n: int,
                  rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points of one object: surface sampling where it has faces of non-zero area, its vertices otherwise."""
    if obj_faces is not None and len(obj_faces):
        pts = sample_surface(vertices, obj_faces, n, rng)
        if pts is not None:
            return pts
    return sample_vertices(vertices[obj_vertex_idx], n, rng)
