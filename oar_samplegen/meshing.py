"""Turn a furnished room into one scan's labelled triangle mesh, as a 3D scanner's reconstruction would give it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oar_samplegen.catalog import label_mapping
from oar_samplegen.rooms import Obj
from oar_samplegen.shapes import parts_mesh
from oar_samplegen.surfaces import roughen

NOISE_STD = 0.002  # metres of reconstruction noise on every vertex
ORDER_CELL = 0.5  # vertices are ordered by coarse spatial cell, interleaving objects as real meshes do


@dataclass(frozen=True)
class ScanMesh:
    """vertices: (N, 3) float64 room frame; object_ids: (N,) (0 = unlabelled); faces: (M, 3);
    segments: (N,) over-segmentation ids; labels: objectId -> raw label (objects with vertices only); parts: (N,)
    one id per meshed part (a primitive of an object), which oar_samplegen.visibility orients normals by."""

    vertices: np.ndarray
    object_ids: np.ndarray
    faces: np.ndarray
    segments: np.ndarray
    labels: dict
    parts: np.ndarray


def mesh_scene(objects: list[Obj], unlabelled: list[tuple], spacing: float, rng: np.random.Generator,
               surface_rng: np.random.Generator | None = None) -> ScanMesh:
    """All objects' parts meshed at ``spacing``, posed in the room frame; unlabelled: room-frame parts of objectId 0.
    surface_rng: floors, walls and ceilings roughened from it (generator 3, oar_samplegen.surfaces); None: planes."""
    verts, faces, segs, ids, base = [], [], [], [], 0
    pieces = [(o.oid, o.parts, o) for o in objects] + [(0, [p], None) for p in unlabelled]
    for oid, parts, obj in pieces:
        v, f, s = parts_mesh(parts, spacing)
        if obj is not None:
            v = obj.to_room(v)
        verts.append(v)
        faces.append(f + base)
        segs.append(s + (len(ids) << 40))  # pieces apart, parts and tiles apart inside
        ids.append(np.full(len(v), oid, np.int64))
        base += len(v)
    v, object_ids = np.concatenate(verts), np.concatenate(ids)
    if surface_rng is not None:
        v = roughen(v, object_ids, {o.oid: o.label for o in objects}, surface_rng)
    v = v + rng.normal(0.0, NOISE_STD, v.shape)
    faces_all, seg_keys = np.concatenate(faces), np.concatenate(segs)
    order = _spatial_order(v)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    _, segments = np.unique(seg_keys[order], return_inverse=True)
    labels = {o.oid: o.label for o in objects}
    return ScanMesh(v[order], object_ids[order], inverse[faces_all], segments.astype(np.int64), labels,
                    seg_keys[order] >> 20)  # a segment key's part bits (shapes.parts_mesh)


def _spatial_order(v: np.ndarray) -> np.ndarray:
    """Permutation sorting vertices by coarse cell (x, then y, then z), stable inside a cell."""
    cell = np.floor(v / ORDER_CELL).astype(np.int64)
    return np.lexsort((np.arange(len(v)), cell[:, 2], cell[:, 1], cell[:, 0]))


def vertex_labels(object_ids: np.ndarray, labels: dict) -> tuple[np.ndarray, ...]:
    """(N,) objectIds -> globalId, NYU40, Eigen13, RIO27 (N,) each, from the real mapping CSV; 0 where unlabelled."""
    table = label_mapping()
    lut = np.zeros((int(object_ids.max(initial=0)) + 1, 4), np.int64)
    for oid, label in labels.items():
        lut[oid] = table[label]
    per_vertex = lut[object_ids]
    return tuple(per_vertex[:, j] for j in range(4))


def instance_colors(object_ids: np.ndarray) -> np.ndarray:
    """(N,) objectIds -> (N, 3) uint8 instance colours (golden-ratio hues, black for unlabelled)."""
    ids = np.unique(object_ids)
    hue = (ids * 0.618033988749895) % 1.0
    k = (np.array([5.0, 3.0, 1.0])[None, :] + hue[:, None] * 6.0) % 6.0
    rgb = 1.0 - 0.75 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)  # HSV with s = 0.75, v = 1
    lut = np.zeros((int(ids.max(initial=0)) + 1, 3), np.uint8)
    lut[ids] = np.round(rgb * 255).astype(np.uint8)
    lut[0] = 0
    return lut[object_ids]
