"""Cut a scan into overlapping sub-graphs of 5-9 objects, as the 3DSSG relationships files are.

Each sub-graph is a spatial neighbourhood: a seed object not yet covered, its nearest neighbours, the floor,
0-2 walls (those the members rest on first, then the nearest) and sometimes the ceiling. Seeds are drawn until
every object is covered; the last neighbourhoods borrow already covered objects, hence the overlap.
"""
from __future__ import annotations

import numpy as np

from oar_samplegen.relations import STRUCTURE, ObjGeometry
from oar_samplegen.rooms import Obj

MAX_OBJECTS = 9
MIN_OBJECTS = 5
WALLS_P = (0.2, 0.45, 0.35)  # 0, 1 or 2 walls per sub-graph (real: 1.18 walls per sub-graph on average)
CEILING_P = 0.35
FILL_P = 0.5  # a last, short neighbourhood borrows covered objects up to 9 with this probability
SUPPORT = ("supported by", "attached to", "standing on", "lying on", "hanging on", "connected to", "part of",
           "belonging to", "build in", "standing in", "cover", "lying in", "hanging in", "leaning against")


def sample_subgraphs(objects: list[Obj], geom: dict[int, ObjGeometry], rng: np.random.Generator) -> list[list[int]]:
    """objectIds of each sub-graph, in file order; [] for a scan with fewer than 5 objects."""
    nodes = [o for o in objects if o.oid in geom]
    if len(nodes) < MIN_OBJECTS:
        return []
    floor = [o.oid for o in nodes if o.label == "floor"]
    walls = [o for o in nodes if o.label == "wall"]
    ceiling = [o.oid for o in nodes if o.label == "ceiling"]
    items = [o for o in nodes if o.label not in STRUCTURE]
    centre = {o.oid: geom[o.oid].room_centroid[:2] for o in items}
    covered: set[int] = set()
    out = []
    while len(covered) < len(items):
        n_walls = int(rng.choice(3, p=WALLS_P))
        n_ceil = int(bool(ceiling) and rng.random() < CEILING_P)
        quota = MAX_OBJECTS - len(floor) - min(n_walls, len(walls)) - n_ceil
        members = _neighbourhood(items, centre, covered, quota, rng)
        covered.update(members)
        chosen = _walls(members, walls, objects, geom, n_walls)
        group = members + floor + chosen + (ceiling if n_ceil else [])
        if len(group) < MIN_OBJECTS:
            group = _pad(group, items + walls, centre, MIN_OBJECTS)
        out.append([group[k] for k in rng.permutation(len(group))])
    return out


def _neighbourhood(items: list[Obj], centre: dict, covered: set, quota: int, rng: np.random.Generator) -> list[int]:
    """A seed among uncovered items and its nearest uncovered neighbours; a short one may borrow covered items."""
    free = [o.oid for o in items if o.oid not in covered]
    seed = free[int(rng.integers(len(free)))]
    dist = lambda oid: float(np.linalg.norm(centre[oid] - centre[seed]))  # noqa: E731
    members = [seed] + sorted((o for o in free if o != seed), key=dist)[:quota - 1]
    if len(members) < quota:
        # The last neighbourhood of a scan: full size with FILL_P, otherwise a few objects short of it.
        want = quota if rng.random() < FILL_P else quota - int(rng.integers(1, 4))
        borrowed = sorted((o.oid for o in items if o.oid in covered and o.oid not in members), key=dist)
        members += borrowed[:max(0, want - len(members))]
    return members


def _walls(members: list[int], walls: list[Obj], objects: list[Obj], geom: dict, n: int) -> list[int]:
    """Up to n walls: the ones members hang on or stand against first, then the nearest to the members."""
    if n == 0 or not walls:
        return []
    by_id = {o.oid: o for o in objects}
    wall_ids = {w.oid for w in walls}
    parents = []
    for oid in members:
        for parent in [by_id[oid].parent] + [p for p, _ in by_id[oid].extra]:
            if parent in wall_ids and parent not in parents:
                parents.append(parent)
    pts = np.array([geom[m].room_centroid for m in members])

    def distance(w: Obj) -> float:
        g = geom[w.oid]
        return float(np.min(np.linalg.norm(np.maximum(0, np.maximum(g.lo - pts, pts - g.hi))[:, :2], axis=1)))

    rest = sorted((w for w in walls if w.oid not in parents), key=distance)
    return (parents + [w.oid for w in rest])[:n]


def _pad(group: list[int], pool: list[Obj], centre: dict, size: int) -> list[int]:
    extra = [o.oid for o in pool if o.oid not in group]
    return group + extra[:size - len(group)]


def subgraph_rows(rows: list[tuple[int, int, str]], members: list[int], rel_index: dict[str, int]) -> list[list]:
    """Rows [subject, object, rel_idx, name] among members: support rows first, then by subject, object, index."""
    keep = set(members)
    sel = [(s, o, rel_index[p], p) for s, o, p in rows if s in keep and o in keep]
    sel.sort(key=lambda r: (r[3] not in SUPPORT, r[0], r[1], r[2]))
    return [list(r) for r in sel]
