"""A room and the placement of objects in it.

Room frame: floor at z = 0, x in [0, W], y in [0, D], walls on the four sides (side 0 at y = 0, 1 at x = W,
2 at y = D, 3 at x = 0). Objects keep their parts in their local frame (recipes.py) plus a pose (yaw about z,
position of the local origin); every object records its support parent and predicate as it is placed, which
is where the support relationships come from.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oar_data.frames import rotation_z
from oar_samplegen import recipes
from oar_samplegen.catalog import info, support_predicate
from oar_samplegen.shapes import parts_bounds
from oar_samplegen.wall_fragments import MIN_PIECE, cut, cut_rate

WALL_PREDS = ("attached to", "leaning against", "connected to", "build in", "hanging on")
CLEARANCE = 0.03  # metres kept free between footprints on the floor, along walls and on surfaces




def linear(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """matrix: (3, 3), points: (N, 3) -> (N, 3) ``points @ matrix.T`` without BLAS (slow under thread contention)."""
    return points[:, :1] * matrix[:, 0] + points[:, 1:2] * matrix[:, 1] + points[:, 2:3] * matrix[:, 2]


@dataclass
class Obj:
    """One instance. lo, hi: (3,) local bounds; pos: (3,) room position of the local origin."""

    oid: int
    label: str
    parts: list
    surfaces: list
    lo: np.ndarray
    hi: np.ndarray
    yaw: float = 0.0
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    parent: int | None = None
    pred: str | None = None
    extra: list = field(default_factory=list)  # further (parent oid, predicate) support rows
    place: str = ""
    model: int = 0  # equal (label, model): the same piece of furniture ("same as")
    side: int | None = None
    movable: bool = False

    def to_room(self, local: np.ndarray) -> np.ndarray:
        """local: (N, 3) -> (N, 3) room frame."""
        return linear(rotation_z(self.yaw, radians=True), local) + self.pos

    def room_rect(self, pad: float = 0.0) -> np.ndarray:
        """xy bounds in the room frame: (4,) x0, y0, x1, y1."""
        c = np.array([[x, y, 0.0] for x in (self.lo[0], self.hi[0]) for y in (self.lo[1], self.hi[1])])
        p = self.to_room(c)[:, :2]
        return np.concatenate([p.min(0) - pad, p.max(0) + pad])

    def z_range(self) -> tuple[float, float]:
        return float(self.pos[2] + self.lo[2]), float(self.pos[2] + self.hi[2])


@dataclass(frozen=True)
class Side:
    """A room side: origin (2,), direction (2,) along the wall, inward normal (2,), length."""

    origin: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    length: float

    @property
    def yaw(self) -> float:
        """Yaw that turns an object's back (+y) to this wall."""
        return float(np.arctan2(self.normal[0], -self.normal[1]))


def rects_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def subtract(face: tuple, hole: tuple) -> list[tuple]:
    """(u0, u1, z0, z1) rectangle minus another -> the rectangles left (beside it, then below and above it)."""
    u0, u1, z0, z1 = face
    a, b, c, d = max(hole[0], u0), min(hole[1], u1), max(hole[2], z0), min(hole[3], z1)
    if a >= b or c >= d:
        return [face]
    out = [(u0, a, z0, z1), (b, u1, z0, z1), (a, b, z0, c), (a, b, d, z1)]
    return [r for r in out if r[1] - r[0] > 1e-6 and r[3] - r[2] > 1e-6]


def area(faces: list[tuple]) -> float:
    return sum((r[1] - r[0]) * (r[3] - r[2]) for r in faces)


class Scene:
    """Builder of one room: structure first, then objects placed one by one without collisions."""

    def __init__(self, rng: np.random.Generator, width: float, depth: float, height: float, ceiling: bool,
                 wall_rng: np.random.Generator | None = None):
        """wall_rng: walls cut into the pieces of a real segmentation from it (generator 4,
        oar_samplegen.wall_fragments); None: one or two pieces per side."""
        self.rng, self.W, self.D, self.H = rng, width, depth, height
        self.wall_rng = wall_rng
        self.wall_cut_rate = cut_rate(wall_rng) if wall_rng is not None else 0.0
        self.objects: list[Obj] = []
        self.floor_blocked: list[np.ndarray] = []  # xy rects (4,) nothing else may stand on
        self.wall_blocked: dict[int, list[tuple]] = {k: [] for k in range(4)}  # (u0, u1, z0, z1)
        self.surface_used: dict[tuple[int, int], list[np.ndarray]] = {}
        self.sides = self._sides()
        self.segments: dict[int, list[tuple[float, float, int]]] = {}
        self.low_pieces: dict[int, list[tuple[float, float, float, int]]] = {}  # (u0, u1, top, oid) below openings
        self.wall_faces: dict[int, list[tuple]] = {}  # oid -> (u0, u1, z0, z1) rectangles, once a piece was cut out
        self.floor = self._structure("floor", [("plane", (0, 0, 0), (width, 0, 0), (0, depth, 0))])
        for k, side in enumerate(self.sides):
            self._walls(k, side)
        self.ceiling = None
        if ceiling:
            self.ceiling = self._structure("ceiling", [("plane", (0, 0, height), (0, depth, 0), (width, 0, 0))])
            walls = [o for o in self.objects if o.label == "wall"]
            self.ceiling.extra = [(w.oid, "attached to") for w in walls]
        self._next_model = 1
        self.room_type, self.richness = "", 1.0

    # ------------------------------------------------------------ structure

    def _sides(self) -> list[Side]:
        W, D = self.W, self.D
        spec = [((0, 0), (1, 0), W), ((W, 0), (0, 1), D), ((W, D), (-1, 0), W), ((0, D), (0, -1), D)]
        return [Side(np.array(o, float), np.array(t, float), np.array([-t[1], t[0]], float), L) for o, t, L in spec]

    def _structure(self, label: str, parts: list) -> Obj:
        lo, hi = parts_bounds(parts)
        obj = Obj(len(self.objects) + 1, label, parts, [], lo, hi, place="structure")
        self.objects.append(obj)
        return obj

    def _walls(self, k: int, side: Side) -> None:
        """One or two wall instances per side (real scans often split a long wall); more with wall_rng."""
        cuts = [0.0, side.length]
        if side.length > 3.0 and self.rng.random() < 0.5:
            cuts.insert(1, float(self.rng.uniform(0.35, 0.65) * side.length))
        if self.wall_rng is not None:
            cuts = cut(cuts, self.wall_cut_rate, self.wall_rng)
        self.segments[k] = []
        for u0, u1 in zip(cuts[:-1], cuts[1:]):
            o = np.append(side.origin + side.direction * u0, 0.0)
            along = np.append(side.direction * (u1 - u0), 0.0)
            wall = self._structure("wall", [("plane", o, (0, 0, self.H), along)])
            wall.parent, wall.pred, wall.side = self.floor.oid, "attached to", k
            self.segments[k].append((u0, u1, wall.oid))

    def wall_at(self, k: int, u: float, z: float | None = None) -> int:
        """oid of the wall instance of side k at position u along it (and height z: a piece below a window)."""
        if z is not None:
            for u0, u1, top, oid in self.low_pieces.get(k, ()):
                if u0 <= u <= u1 and z < top:
                    return oid
        for u0, u1, oid in self.segments[k]:
            if u0 <= u <= u1:
                return oid
        return self.segments[k][-1][2]

    def cut_below(self, k: int, a: float, b: float, top: float) -> None:
        """The wall of side k below an opening, [a, b] along it and up to ``top``, becomes a wall instance of its
        own (generator 4, oar_samplegen.wall_fragments); each piece it overlaps keeps the rest of its face."""
        side = self.sides[k]
        point = lambda u, z: np.append(side.origin + side.direction * u, z)  # noqa: E731
        plane = lambda u0, u1, z0, z1: ("plane", point(u0, z0), (0, 0, z1 - z0), point(u1, 0) - point(u0, 0))  # noqa: E731
        for u0, u1, oid in self.segments[k]:
            lo, hi = max(a, u0), min(b, u1)
            if hi - lo < MIN_PIECE:
                continue
            wall = self.objects[oid - 1]
            rects = self.wall_faces.get(oid, [(u0, u1, 0.0, self.H)])
            left = [r for face in rects for r in subtract(face, (lo, hi, 0.0, top))]
            if area(rects) - area(left) < (hi - lo) * top - 1e-9:  # not whole any more (the same opening again)
                continue
            self.wall_faces[oid] = left
            wall.parts = [plane(*r) for r in left]
            wall.lo, wall.hi = parts_bounds(wall.parts)
            piece = self._structure("wall", [plane(lo, hi, 0.0, top)])
            piece.parent, piece.pred, piece.side = self.floor.oid, "attached to", k
            self.low_pieces.setdefault(k, []).append((lo, hi, top, piece.oid))

    # ------------------------------------------------------------ objects

    def make(self, label: str, size=None, model: int | None = None, shape: str | None = None) -> Obj:
        """A new unplaced object of ``label``; size: (3,) or drawn from the catalog ranges."""
        c = info(label)
        if size is None:
            size = np.array([self.rng.uniform(*c.w), self.rng.uniform(*c.d), self.rng.uniform(*c.h)])
        parts, surfaces = recipes.build(shape or c.shape, np.asarray(size, float), self.rng)
        lo, hi = parts_bounds(parts)
        if model is None:
            model, self._next_model = self._next_model, self._next_model + 1
        return Obj(0, label, parts, surfaces, lo, hi, model=model)

    def copy_of(self, obj: Obj) -> Obj:
        """Another instance of the same piece (same parts, same model)."""
        return Obj(0, obj.label, obj.parts, obj.surfaces, obj.lo, obj.hi, model=obj.model)

    def _add(self, obj: Obj, place: str, parent: int, pred: str, movable: bool) -> Obj:
        obj.oid, obj.place, obj.parent, obj.pred, obj.movable = len(self.objects) + 1, place, parent, pred, movable
        self.objects.append(obj)
        return obj

    def _inside(self, rect: np.ndarray) -> bool:
        return rect[0] >= -1e-6 and rect[1] >= -1e-6 and rect[2] <= self.W + 1e-6 and rect[3] <= self.D + 1e-6

    def add_at(self, obj: Obj, place: str, parent: int, pred: str) -> Obj:
        """Add an object already posed by the caller (a door in its frame, a counter on its cabinets)."""
        return self._add(obj, place, parent, pred, movable=False)

    def _free_on_floor(self, rect: np.ndarray) -> bool:
        """rect: (4,) unpadded xy bounds; free if inside the room and CLEARANCE away from every blocked rect."""
        padded = rect + [-CLEARANCE, -CLEARANCE, CLEARANCE, CLEARANCE]
        return self._inside(rect) and not any(rects_overlap(padded, b) for b in self.floor_blocked)

    def _free_on_wall(self, k: int, u0: float, u1: float, z0: float, z1: float) -> bool:
        if u0 < 0 or u1 > self.sides[k].length:
            return False
        return not any(u0 < b[1] and b[0] < u1 and z0 < b[3] and b[2] < z1 for b in self.wall_blocked[k])

    def against_wall(self, obj: Obj, side: int | None = None, u: float | None = None, gap: float = 0.01,
                     front: float = 0.0, tries: int = 40, pred: str | None = None) -> bool:
        """Stand obj on the floor with its back to a wall; front: floor kept free in front of it."""
        for _ in range(tries):
            k = int(self.rng.integers(4)) if side is None else side
            s = self.sides[k]
            w = obj.hi[0] - obj.lo[0]
            if u is None and w + 2 * CLEARANCE > s.length:  # wider than this wall
                continue
            uu = float(self.rng.uniform(w / 2 + CLEARANCE, s.length - w / 2 - CLEARANCE)) if u is None else u
            obj.yaw = s.yaw
            obj.pos = np.append(s.origin + s.direction * uu + s.normal * (gap + obj.hi[1]), 0.0)
            rect = obj.room_rect()
            z0, z1 = obj.z_range()
            if self._free_on_floor(rect) and self._free_on_wall(k, uu - w / 2, uu + w / 2, z0, z1):
                self.floor_blocked.append(rect)
                self.wall_blocked[k].append((uu - w / 2, uu + w / 2, z0, z1))
                obj.side = k
                if front > 0:
                    self.reserve_front(obj, front)
                p = pred or support_predicate(obj.label, "wallfloor", self.rng.random())
                parent = self.wall_at(k, uu, 0.0) if p in WALL_PREDS else self.floor.oid
                self._add(obj, "wallfloor", parent, p, movable=False)
                return True
        return False

    def reserve_front(self, obj: Obj, depth: float) -> None:
        """Keep the floor in front of a wall-standing object free (a door's swing, room to sit on a bed)."""
        s = self.sides[obj.side]
        w = obj.hi[0] - obj.lo[0]
        c = obj.pos[:2] + s.normal * ((obj.hi[1] - obj.lo[1]) / 2 + depth / 2)
        half = np.abs(s.direction) * w / 2 + np.abs(s.normal) * depth / 2
        self.floor_blocked.append(np.concatenate([c - half, c + half]))

    def on_floor(self, obj: Obj, near: Obj | None = None, dist: tuple = (0.05, 0.5), yaw: float | None = None,
                 tries: int = 40, block: bool = True, movable: bool = True, margin: float = 0.3) -> bool:
        """Stand obj freely on the floor: anywhere (margin from the walls) or within ``dist`` of ``near``."""
        for _ in range(tries):
            obj.yaw = (float(self.rng.integers(4)) * np.pi / 2 + self.rng.normal(0, 0.15)) if yaw is None else yaw
            if near is None:
                mx, my = min(margin, self.W / 2 - 0.01), min(margin, self.D / 2 - 0.01)
                obj.pos = np.array([self.rng.uniform(mx, self.W - mx), self.rng.uniform(my, self.D - my), 0.0])
            else:
                r = near.room_rect()
                ext = (r[2:] - r[:2]) / 2 + self.rng.uniform(*dist) + (obj.hi[:2] - obj.lo[:2]).max() / 2
                a = self.rng.uniform(0, 2 * np.pi)
                obj.pos = np.array([*(r[:2] + r[2:]) / 2 + ext * [np.cos(a), np.sin(a)], 0.0])
            if self.place_floor_at(obj, obj.pos, obj.yaw, block=block, movable=movable):
                return True
        return False

    def place_floor_at(self, obj: Obj, pos, yaw: float, block: bool = True, movable: bool = True) -> bool:
        """Stand obj on the floor at an exact pose if it is free."""
        obj.pos, obj.yaw = np.array([pos[0], pos[1], 0.0]), yaw
        rect = obj.room_rect()
        if not (self._free_on_floor(rect) if block else self._inside(rect)):
            return False
        if block:
            self.floor_blocked.append(rect)
        self._add(obj, "floor", self.floor.oid, support_predicate(obj.label, "floor", self.rng.random()), movable)
        return True

    def on_wall(self, obj: Obj, side: int | None = None, u: float | None = None, z: float | None = None,
                tries: int = 40, pred: str | None = None) -> bool:
        """Hang obj on a wall, back against it, bottom at height z."""
        c = info(obj.label)
        for _ in range(tries):
            k = int(self.rng.integers(4)) if side is None else side
            s = self.sides[k]
            w = obj.hi[0] - obj.lo[0]
            if w + 2 * CLEARANCE > s.length:
                continue
            uu = float(self.rng.uniform(w / 2 + CLEARANCE, s.length - w / 2 - CLEARANCE)) if u is None else u
            zz = float(self.rng.uniform(*c.wall_z)) if z is None else z
            obj.yaw = s.yaw
            obj.pos = np.append(s.origin + s.direction * uu + s.normal * (0.005 + obj.hi[1]), zz)
            z0, z1 = obj.z_range()
            if z1 > self.H - 0.02 or not self._free_on_wall(k, uu - w / 2, uu + w / 2, z0, z1):
                continue
            rect = obj.room_rect()
            low = z0 < 0.9  # low wall items (heaters, pipes, curtains) also take floor space
            if low and not self._free_on_floor(rect):
                continue
            if low:
                self.floor_blocked.append(rect)
            self.wall_blocked[k].append((uu - w / 2, uu + w / 2, z0, z1))
            obj.side = k
            p = pred or support_predicate(obj.label, "wall", self.rng.random())
            on_floor = p == "standing on" and z0 < 0.2  # a heater on its feet stands on the floor
            self._add(obj, "wall", self.floor.oid if on_floor else self.wall_at(k, uu, z0), p, movable=False)
            return True
        return False

    def on_host(self, obj: Obj, hosts: list[Obj], kinds: tuple = ("top",), back: bool = False,
                tries: int = 30, pred: str | None = None, turn: bool = True) -> bool:
        """Put obj on a surface of one of ``hosts`` (kinds: top, seat, inner); back: keep it near the host's back."""
        options = [(h, i, s) for h in hosts for i, s in enumerate(h.surfaces) if s.kind in kinds]
        height = obj.hi[2] - obj.lo[2]
        options = [o for o in options if o[2].clear >= height]
        if not options:
            return False
        for _ in range(tries):
            host, i, s = options[int(self.rng.integers(len(options)))]
            rel = (float(self.rng.integers(4)) * np.pi / 2 + self.rng.normal(0, 0.1)) if turn else 0.0
            ext = np.abs(rotation_z(rel, radians=True)[:2, :2]) @ ((obj.hi[:2] - obj.lo[:2]) / 2)
            if np.any(2 * ext > [s.x1 - s.x0, s.y1 - s.y0]):
                continue
            x = self.rng.uniform(s.x0 + ext[0], s.x1 - ext[0])
            y0 = max(s.y0 + ext[1], s.y1 - ext[1] - 0.1) if back else s.y0 + ext[1]
            y = self.rng.uniform(y0, s.y1 - ext[1])
            rect = np.array([x - ext[0], y - ext[1], x + ext[0], y + ext[1]])
            used = self.surface_used.setdefault((host.oid, i), [])
            if any(rects_overlap(rect + [-CLEARANCE, -CLEARANCE, CLEARANCE, CLEARANCE], b) for b in used):
                continue
            used.append(rect)
            obj.yaw = host.yaw + rel
            obj.pos = host.to_room(np.array([[x, y, s.z]]))[0]
            place = {"top": "surface", "seat": "seat", "inner": "inner"}[s.kind]
            self._add(obj, place, host.oid, pred or support_predicate(obj.label, place, self.rng.random()),
                      movable=True)
            return True
        return False

    def on_ceiling(self, obj: Obj, tries: int = 20) -> bool:
        """Fix obj under the ceiling (its local origin at its top)."""
        if self.ceiling is None:
            return False
        for _ in range(tries):
            obj.yaw = 0.0
            obj.pos = np.array([self.rng.uniform(0.5, self.W - 0.5), self.rng.uniform(0.5, self.D - 0.5), self.H])
            r = obj.room_rect()
            if not any(rects_overlap(r, o.room_rect()) for o in self.objects if o.place == "ceiling"):
                self._add(obj, "ceiling", self.ceiling.oid,
                          support_predicate(obj.label, "ceiling", self.rng.random()), False)
                return True
        return False

    def by_label(self, *labels: str) -> list[Obj]:
        return [o for o in self.objects if o.label in labels]
