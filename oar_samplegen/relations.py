"""A scan's relationships, derived from its placed objects and their mesh vertices.

Support rows come from how each object was placed (its parent and predicate). Proximity, directional and
comparative rows are computed from geometry, the way the 3DSSG annotation has them (checked on the real
validation file, see docs/sample-statistics.md): directional and ``close by`` only between siblings (objects on
the same parent), comparisons only between objects of the same label, all in both directions.

Directional predicates follow the reference frame's axes: left <=> subject x < object x, right <=> x >,
front <=> subject y < object y, behind <=> y >. An axis is used only when its offset dominates the other axis
(DIR_RATIO_*: the real data has left/right on 88 % of directional pairs and front/behind on 52 %) and exceeds a
margin that grows with the objects' extent, so that centroids of re-sampled surface points keep the sign.
``turned_directional`` applies the same rule to an observer turned by θ (oar_data/rule_labels.py): which pairs
may carry a directional label does not depend on θ, only the displacements it compares do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oar_data.frames import cos_sin
from oar_data.types import DIRECTIONAL
from oar_samplegen.catalog import CLASSES, info
from oar_samplegen.rooms import Obj

STRUCTURE = ("floor", "wall", "ceiling")
DIR_RATIO_X = 0.19  # left/right needs |dx| >= 0.19 |dy|
DIR_RATIO_Y = 0.8  # front/behind needs |dy| >= 0.8 |dx|
DIR_MAX_DIST = 2.1  # metres between sibling centroids beyond which no directional row is written
DIR_MARGIN = 0.03  # metres, plus DIR_MARGIN_EXTENT x the two objects' mean extent (larger of x, y)
DIR_MARGIN_EXTENT = 0.2
DIR_MAX_OVERLAP = 0.25  # siblings whose footprints overlap more than this (tucked, stacked) get no directional row
CLOSE_GAP = 0.25  # metres between bounding boxes for "close by"
HIGHER_DZ = 0.2  # metres between centroid heights for "higher than" / "lower than"
BIGGER_RATIO = 2.0  # box volume ratio for "bigger than" / "smaller than"
SAME_SYMMETRY_P = 0.7  # share of identical symmetric pieces annotated "same symmetry as" instead of "same as"
LEAN_P = 0.35  # share of touching soft siblings (pillows, cushions) annotated "leaning against"
LEAN_GAP = 0.12
COVER_PIECES = ("sofa", "couch", "armchair", "sofa chair", "bed", "table", "coffee table", "couch table")


@dataclass(frozen=True)
class ObjGeometry:
    """centroid, area_centroid: (3,) reference frame; lo, hi, room_centroid: (3,) room frame, from the vertices."""

    centroid: np.ndarray
    area_centroid: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    room_centroid: np.ndarray

    @property
    def volume(self) -> float:
        return float(np.prod(np.maximum(self.hi - self.lo, 0.01)))


def object_geometry(ref_vertices: np.ndarray, room_vertices: np.ndarray, faces: np.ndarray,
                    object_ids: np.ndarray, oids: list[int]) -> dict[int, ObjGeometry]:
    """ref_vertices, room_vertices: (N, 3) the same vertices in two frames; faces: (M, 3) -> per objectId geometry."""
    n_ids = int(object_ids.max(initial=0)) + 1
    count = np.bincount(object_ids, minlength=n_ids)
    mean = lambda pts, w, owner: np.stack(  # noqa: E731  per-object weighted means, (n_ids, 3)
        [np.bincount(owner, w * pts[:, k], minlength=n_ids) for k in range(3)], 1) / np.maximum(
        np.bincount(owner, w, minlength=n_ids), 1e-12)[:, None]
    ones = np.ones(len(object_ids))
    centroid, room_centroid = mean(ref_vertices, ones, object_ids), mean(room_vertices, ones, object_ids)
    tri = ref_vertices[faces]
    area = _triangle_areas(tri)
    area_centroid = mean(tri.mean(axis=1), area, object_ids[faces[:, 0]])
    order = np.argsort(object_ids, kind="stable")
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    present = np.flatnonzero(count)
    lo = np.minimum.reduceat(room_vertices[order], starts[present], axis=0)
    hi = np.maximum.reduceat(room_vertices[order], starts[present], axis=0)
    row = {int(oid): k for k, oid in enumerate(present)}
    return {oid: ObjGeometry(centroid[oid], area_centroid[oid], lo[row[oid]], hi[row[oid]], room_centroid[oid])
            for oid in oids if oid in row}


def _triangle_areas(tri: np.ndarray) -> np.ndarray:
    """tri: (M, 3, 3) -> (M,) areas (explicit cross product: np.cross is slow on long arrays)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cx = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cy = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def _footprint_overlap(a: ObjGeometry, b: ObjGeometry) -> float:
    """Shared xy area of the two boxes over the smaller footprint (a chair tucked under a table: large)."""
    lo, hi = np.maximum(a.lo[:2], b.lo[:2]), np.minimum(a.hi[:2], b.hi[:2])
    inter = float(np.prod(np.maximum(hi - lo, 0.0)))
    small = min(np.prod(np.maximum(a.hi[:2] - a.lo[:2], 1e-3)), np.prod(np.maximum(b.hi[:2] - b.lo[:2], 1e-3)))
    return inter / small


def _gap(a: ObjGeometry, b: ObjGeometry) -> float:
    """Distance between two axis-aligned boxes (0 when they touch or overlap)."""
    d = np.maximum(0.0, np.maximum(a.lo - b.hi, b.lo - a.hi))
    return float(np.linalg.norm(d))


def directional(a: ObjGeometry, b: ObjGeometry, theta: float = 0.0) -> list[str]:
    """Directional predicates of subject a relative to object b (possibly none, possibly two), seen in frame θ
    (degrees; the scene rotated actively by +θ about +z)."""
    return [DIRECTIONAL[j] for j in np.flatnonzero(directional_labels(a, b, (theta,))[0])]


def directional_labels(a: ObjGeometry, b: ObjGeometry, angles) -> np.ndarray:
    """(len(angles), 4) uint8 in DIRECTIONAL order: the rule for subject a and object b in each frame θ. The
    displacements turn with θ (oar_data.frames' arithmetic, exact at the cardinal frames); the margin depends on the
    objects' extent only."""
    cs = np.array([cos_sin(t) for t in angles], np.float64)
    c, s = cs[:, :1], cs[:, 1:]
    d = np.stack([a.centroid - b.centroid, a.area_centroid - b.area_centroid])  # rows: vertex, area centroids
    turned = (c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1])  # x', y': (A, 2) each
    ext = ((a.hi - a.lo) + (b.hi - b.lo)) / 2
    margin = DIR_MARGIN + DIR_MARGIN_EXTENT * max(ext[0], ext[1])
    out = np.zeros((len(cs), len(DIRECTIONAL)), np.uint8)
    for axis, other, ratio, col in ((0, 1, DIR_RATIO_X, 0), (1, 0, DIR_RATIO_Y, 2)):
        own = turned[axis]
        agree = np.sign(own[:, 0]) == np.sign(own[:, 1])
        big = np.minimum(np.abs(own[:, 0]), np.abs(own[:, 1])) > margin
        dominant = np.abs(own[:, 0]) >= ratio * np.abs(turned[other][:, 0])
        hit = agree & big & dominant
        out[:, col], out[:, col + 1] = hit & (own[:, 0] < 0), hit & (own[:, 0] > 0)
    return out


def directional_pair(a: Obj, b: Obj, ga: ObjGeometry, gb: ObjGeometry) -> bool:
    """Whether the pair may carry directional rows at all: siblings, near, footprints not stacked or tucked."""
    if a.parent != b.parent or a.parent is None:
        return False
    near = np.linalg.norm((ga.centroid - gb.centroid)[:2]) <= DIR_MAX_DIST
    return bool(near and _footprint_overlap(ga, gb) < DIR_MAX_OVERLAP)


def turned_directional(objects: list[Obj], geom: dict[int, ObjGeometry],
                       angles: tuple[int, ...]) -> list[tuple[int, int, np.ndarray]]:
    """(subject, object, (len(angles), 4) uint8 in DIRECTIONAL order) for every ordered pair of the scan's
    160-class objects that the rule labels at one of ``angles`` at least (the pairs ``scan_relationships`` may
    give directional rows, both directions)."""
    items = [o for o in objects if o.label in CLASSES and o.oid in geom and o.label not in STRUCTURE]
    rows = []
    for i, a in enumerate(items):
        for b in items[i + 1:]:
            if not directional_pair(a, b, geom[a.oid], geom[b.oid]):
                continue
            for s, o in ((a, b), (b, a)):
                lab = directional_labels(geom[s.oid], geom[o.oid], angles)
                if lab.any():
                    rows.append((s.oid, o.oid, lab))
    return rows


def scan_relationships(objects: list[Obj], geom: dict[int, ObjGeometry],
                       rng: np.random.Generator) -> list[tuple[int, int, str]]:
    """All (subject, object, predicate) rows of one scan among its 160-class objects that have vertices."""
    objs = [o for o in objects if o.label in CLASSES and o.oid in geom]
    present = {o.oid for o in objs}
    rows = _support_rows(objs, present)
    items = [o for o in objs if o.label not in STRUCTURE]
    for i, a in enumerate(items):
        for b in items[i + 1:]:
            rows += _pair_rows(a, b, geom, rng)
    return rows


def _support_rows(objs: list[Obj], present: set[int]) -> list[tuple[int, int, str]]:
    rows = []
    for o in objs:
        for parent, pred in ([(o.parent, o.pred)] if o.parent is not None else []) + list(o.extra):
            if parent in present and parent != o.oid:
                rows.append((o.oid, parent, pred))
    return rows


def _pair_rows(a: Obj, b: Obj, geom: dict[int, ObjGeometry], rng: np.random.Generator) -> list[tuple[int, int, str]]:
    """Rows between two non-structural objects, both directions."""
    ga, gb = geom[a.oid], geom[b.oid]
    rows = []
    if a.parent == b.parent and a.parent is not None:
        if directional_pair(a, b, ga, gb):
            rows += [(a.oid, b.oid, p) for p in directional(ga, gb)] + [(b.oid, a.oid, p) for p in directional(gb, ga)]
        gap = _gap(ga, gb)
        if gap < CLOSE_GAP:
            rows += [(a.oid, b.oid, "close by"), (b.oid, a.oid, "close by")]
        soft = info(a.label).category == "soft" and info(b.label).category == "soft" and a.place == b.place == "seat"
        if soft and gap < LEAN_GAP and rng.random() < LEAN_P:
            rows.append((a.oid, b.oid, "leaning against"))
    if a.label == b.label:
        rows += _comparisons(a, b, ga, gb, rng)
    rows += _cover(a, b, ga, gb) + _cover(b, a, gb, ga)
    return rows


def _comparisons(a: Obj, b: Obj, ga: ObjGeometry, gb: ObjGeometry,
                 rng: np.random.Generator) -> list[tuple[int, int, str]]:
    rows = []
    if a.model == b.model:
        symmetric = info(a.label).symmetric and rng.random() < SAME_SYMMETRY_P
        # The real files call identical furniture "same as" (chairs, cabinets) but hardly ever identical pillows.
        same = "same symmetry as" if symmetric else ("same as" if info(a.label).category == "furniture" else None)
        if same:
            rows += [(a.oid, b.oid, same), (b.oid, a.oid, same)]
    dz = ga.centroid[2] - gb.centroid[2]
    if abs(dz) > HIGHER_DZ:
        hi, lo = (a, b) if dz > 0 else (b, a)
        rows += [(hi.oid, lo.oid, "higher than"), (lo.oid, hi.oid, "lower than")]
    ratio = ga.volume / gb.volume
    if a.model != b.model and max(ratio, 1 / ratio) > BIGGER_RATIO:
        big, small = (a, b) if ratio > 1 else (b, a)
        rows += [(big.oid, small.oid, "bigger than"), (small.oid, big.oid, "smaller than")]
    return rows


def _cover(a: Obj, b: Obj, ga: ObjGeometry, gb: ObjGeometry) -> list[tuple[int, int, str]]:
    """A sofa, bed or table standing over a carpet covers it."""
    if a.label not in COVER_PIECES or b.label != "carpet":
        return []
    lo, hi = np.maximum(ga.lo[:2], gb.lo[:2]), np.minimum(ga.hi[:2], gb.hi[:2])
    inter = np.prod(np.maximum(hi - lo, 0.0))
    return [(a.oid, b.oid, "cover")] if inter > 0.3 * np.prod(ga.hi[:2] - ga.lo[:2]) else []
