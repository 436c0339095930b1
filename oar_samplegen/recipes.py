"""Shape recipes: an object's size -> its parts (see shapes.py) and the surfaces other objects can rest on.

Local frame: origin at the bottom centre of the footprint, x in [-w/2, w/2], y in [-d/2, d/2] with the back at
+y (the side that goes against a wall), z in [0, h]. A Surface is where children go: ``top`` (standing on),
``seat`` (lying on: mattress, sofa seat) or ``inner`` (standing in / lying in: a shelf board or compartment).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Surface:
    """Rectangle [x0, x1] x [y0, y1] at height z in the local frame; clear: free height above it."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float
    clear: float
    kind: str


def _box(cx, cy, z0, sx, sy, sz, rot=None):
    """A box part by its bottom centre (cx, cy, z0) and size."""
    return ("box", (cx, cy, z0 + sz / 2), (sx, sy, sz), rot)


def _top(w, d, h, kind="top", margin=0.03, clear=1.0):
    return Surface(-w / 2 + margin, w / 2 - margin, -d / 2 + margin, d / 2 - margin, h, clear, kind)


def _legs(w, d, z1, t, inset=0.03):
    xs, ys = w / 2 - inset - t / 2, d / 2 - inset - t / 2
    return [_box(sx * xs, sy * ys, 0, t, t, z1) for sx in (-1, 1) for sy in (-1, 1)]


def box(w, d, h, rng):
    return [_box(0, 0, 0, w, d, h)], [_top(w, d, h)]


def slab(w, d, h, rng):
    return [_box(0, 0, 0, w, d, h)], [_top(w, d, h, kind="seat")]


def cabinet(w, d, h, rng):
    plinth, top_t = 0.06, 0.025
    parts = [_box(0, 0.01, 0, w - 0.04, d - 0.04, plinth), _box(0, 0, plinth, w - 0.01, d - 0.01, h - plinth - top_t),
             _box(0, -0.005, h - top_t, w, d + 0.01, top_t)]
    n_doors = 1 if w < 0.6 else 2
    for k in range(n_doors):
        cx = -w / 2 + (k + 0.5) * w / n_doors
        parts.append(_box(cx + (0.3 if k else -0.3) * w / n_doors, -d / 2 - 0.02, h * 0.55, 0.02, 0.02, 0.1))
    inner = Surface(-w / 2 + 0.04, w / 2 - 0.04, -d / 2 + 0.04, d / 2 - 0.04, plinth + 0.02, 0.4 * h, "inner")
    return parts, [_top(w, d, h), inner]


def shelf(w, d, h, rng):
    t = 0.02
    n_boards = max(2, int(h / 0.38))
    parts = [_box(-w / 2 + t / 2, 0, 0, t, d, h), _box(w / 2 - t / 2, 0, 0, t, d, h),
             _box(0, d / 2 - t / 2, 0, w - 2 * t, t, h)]
    surfaces, gap = [], h / n_boards
    for k in range(n_boards + 1):
        z = min(k * gap, h - t)
        parts.append(_box(0, 0, z, w - 2 * t, d, t))
        if k < n_boards:
            surfaces.append(Surface(-w / 2 + 0.04, w / 2 - 0.04, -d / 2 + 0.02, d / 2 - 0.04, z + t, gap - t - 0.02,
                                    "inner"))
    surfaces.append(_top(w, d, h))
    return parts, surfaces


def wardrobe(w, d, h, rng):
    parts = [_box(0, 0, 0, w, d, h), _box(0, -d / 2 - 0.01, 0.05, 0.01, 0.02, h - 0.1)]
    parts += [_box(sx * 0.08, -d / 2 - 0.02, h * 0.5, 0.02, 0.02, 0.3) for sx in (-1, 1)]
    inner = Surface(-w / 2 + 0.05, w / 2 - 0.05, -d / 2 + 0.05, d / 2 - 0.05, 0.05, 0.5, "inner")
    return parts, [_top(w, d, h, clear=0.5), inner]


def table(w, d, h, rng):
    top_t = 0.03 + 0.02 * rng.random()
    if rng.random() < 0.25 and abs(w - d) < 0.3 * max(w, d):  # round pedestal table
        parts = [("cyl", (0, 0, h - top_t), w / 2, d / 2, top_t), ("cyl", (0, 0, 0.02), 0.04, 0.04, h - top_t - 0.02),
                 ("cyl", (0, 0, 0), 0.25 * w, 0.25 * d, 0.02)]
        return parts, [Surface(-0.33 * w, 0.33 * w, -0.33 * d, 0.33 * d, h, 1.0, "top")]
    return [_box(0, 0, h - top_t, w, d, top_t), *_legs(w, d, h - top_t, 0.05)], [_top(w, d, h)]


def desk(w, d, h, rng):
    t = 0.025
    parts = [_box(0, 0, h - t, w, d, t), _box(-w / 2 + t / 2, 0, 0, t, d - 0.04, h - t),
             _box(w / 2 - t / 2, 0, 0, t, d - 0.04, h - t),
             _box(0, d / 2 - 0.06, h * 0.45, w - 2 * t, 0.02, h * 0.5)]
    if rng.random() < 0.5:
        parts.append(_box(w / 2 - 0.25, 0, h - t - 0.45, 0.4, d - 0.06, 0.45))
    return parts, [_top(w, d, h)]


def counter(w, d, h, rng):
    parts, _ = cabinet(w, d, h - 0.04, rng)
    parts.append(_box(0, -0.02, h - 0.04, w + 0.02, d + 0.04, 0.04))
    return parts, [_top(w, d, h)]


def chair(w, d, h, rng):
    seat_h, t = 0.44 + 0.04 * rng.random(), 0.035
    parts = [_box(0, 0, seat_h - 0.04, w, d, 0.04), *_legs(w, d, seat_h - 0.04, t, inset=0.01)]
    parts.append(_box(0, d / 2 - 0.02, seat_h, w, 0.03, h - seat_h))
    return parts, [_top(w, d - 0.05, seat_h, kind="seat", clear=0.4)]


def armchair(w, d, h, rng):
    arm, seat_h = 0.12, 0.42
    parts = [_box(0, 0, 0.05, w, d, seat_h - 0.05), _box(0, d / 2 - 0.1, seat_h, w - 2 * arm, 0.2, h - seat_h),
             _box(-w / 2 + arm / 2, 0, seat_h, arm, d, 0.2), _box(w / 2 - arm / 2, 0, seat_h, arm, d, 0.2),
             *_legs(w, d, 0.05, 0.04)]
    return parts, [Surface(-w / 2 + arm, w / 2 - arm, -d / 2 + 0.05, d / 2 - 0.2, seat_h, 0.5, "seat")]


def sofa(w, d, h, rng):
    arm, seat_h = 0.18, 0.42
    n = 2 if w < 1.9 else 3
    parts = [_box(0, 0, 0.06, w, d, seat_h - 0.18),
             _box(0, d / 2 - 0.11, seat_h - 0.12, w - 2 * arm, 0.22, h - seat_h + 0.12),
             _box(-w / 2 + arm / 2, 0, 0.06, arm, d, 0.55), _box(w / 2 - arm / 2, 0, 0.06, arm, d, 0.55), *_legs(w, d,
                  0.06, 0.05)]
    cw = (w - 2 * arm) / n
    parts += [_box(-w / 2 + arm + (k + 0.5) * cw, -0.11, seat_h - 0.12, cw - 0.01, d - 0.22, 0.12) for k in range(n)]
    return parts, [Surface(-w / 2 + arm, w / 2 - arm, -d / 2 + 0.05, d / 2 - 0.24, seat_h, 0.5, "seat")]


def bed(w, d, h, rng):
    frame_h = h - 0.2
    parts = [_box(0, 0, 0.1, w, d, frame_h - 0.1), *_legs(w, d, 0.1, 0.06),
             _box(0, -0.01, frame_h, w - 0.06, d - 0.08, 0.2),
             _box(0, d / 2 - 0.03, 0, w + 0.04, 0.06, h + 0.45 + 0.2 * rng.random())]
    return parts, [Surface(-w / 2 + 0.05, w / 2 - 0.05, -d / 2 + 0.1, d / 2 - 0.1, h, 0.6, "seat")]


def bench(w, d, h, rng):
    return [_box(0, 0, h - 0.05, w, d, 0.05), *_legs(w, d, h - 0.05, 0.05)], [_top(w, d, h, kind="seat")]


def stool(w, d, h, rng):
    if rng.random() < 0.5:
        return [("cyl", (0, 0, 0), w / 2, d / 2, h)], [_top(0.7 * w, 0.7 * d, h, kind="seat")]
    return [_box(0, 0, h - 0.04, w, d, 0.04), *_legs(w, d, h - 0.04, 0.03)], [_top(w, d, h, kind="seat")]


def lamp(w, d, h, rng):
    shade_h = min(0.35, 0.3 * h)
    parts = [("cyl", (0, 0, 0), w * 0.35, d * 0.35, 0.03), ("cyl", (0, 0, 0.03), 0.015, 0.015, h - shade_h - 0.03),
             ("frustum", (0, 0, h - shade_h), w / 2, w * 0.32, shade_h)]
    return parts, []


def plant(w, d, h, rng):
    pot_h = min(0.35, 0.3 * h)
    parts = [("frustum", (0, 0, 0), w * 0.28, w * 0.35, pot_h), ("cyl", (0, 0, 0), w * 0.28, d * 0.28, 0.01),
             ("ell", (0, 0, pot_h + (h - pot_h) / 2), (w / 2, d / 2, (h - pot_h) / 2))]
    return parts, []


def bucket(w, d, h, rng):
    return [("frustum", (0, 0, 0), w * 0.42, w / 2, h), ("cyl", (0, 0, 0), w * 0.42, d * 0.42, 0.01)], []


def bottle(w, d, h, rng):
    body = 0.7 * h
    return [("cyl", (0, 0, 0), w / 2, d / 2, body), ("frustum", (0, 0, body), w / 2, w / 5, h - body)], []


def cup(w, d, h, rng):
    return [("frustum", (0, 0, 0), w * 0.4, w / 2, h), ("cyl", (0, 0, 0), w * 0.4, d * 0.4, 0.005)], []


def vase(w, d, h, rng):
    return [("frustum", (0, 0, 0), w * 0.3, w / 2, 0.6 * h), ("frustum", (0, 0, 0.6 * h), w / 2, w * 0.25, 0.4 * h)], []


def plate(w, d, h, rng):
    return [("cyl", (0, 0, 0), w / 2, d / 2, h)], []


def bowl(w, d, h, rng):
    return [("frustum", (0, 0, 0), w * 0.3, w / 2, h), ("cyl", (0, 0, 0), w * 0.3, d * 0.3, 0.01)], []


def sphere(w, d, h, rng):
    return [("ell", (0, 0, h / 2), (w / 2, d / 2, h / 2))], []


def blob(w, d, h, rng):
    return [("ell", (0, 0, h / 2), (w / 2, d / 2, h / 2))], []


def pillow(w, d, h, rng):
    return [("ell", (0, 0, h / 2), (w / 2, d / 2, h / 2)), _box(0, 0, h * 0.2, w * 0.8, d * 0.7, h * 0.6)], []


def cluster(w, d, h, rng):
    """A few boxes and lumps inside the footprint (item, object, clutter, decoration)."""
    parts = []
    for _ in range(int(rng.integers(2, 5))):
        sx, sy, sz = w * rng.uniform(0.3, 0.55), d * rng.uniform(0.3, 0.55), h * rng.uniform(0.4, 1.0)
        cx, cy = rng.uniform(-w / 2 + sx / 2, w / 2 - sx / 2), rng.uniform(-d / 2 + sy / 2, d / 2 - sy / 2)
        lump = ("ell", (cx, cy, sz / 2), (sx / 2, sy / 2, sz / 2))
        parts.append(_box(cx, cy, 0, sx, sy, sz) if rng.random() < 0.6 else lump)
    return parts, []


def stack(w, d, h, rng):
    n = max(2, int(h / 0.04))
    t = h / n
    return [_box(rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), k * t, w * rng.uniform(0.85, 1.0),
                 d * rng.uniform(0.85, 1.0), t)
            for k in range(n)], [_top(0.8 * w, 0.8 * d, h)]


def row(w, d, h, rng):
    n = max(3, int(w / 0.04))
    t = w / n
    return [_box(-w / 2 + (k + 0.5) * t, 0, 0, t * 0.95, d * rng.uniform(0.8, 1.0), h * rng.uniform(0.75, 1.0))
            for k in range(n)], []


def pair(w, d, h, rng):
    return [("ell", (sx * w / 4, 0, h / 2), (w / 4 - 0.005, d / 2, h / 2)) for sx in (-1, 1)], []


def panel(w, d, h, rng):
    return [_box(0, 0, 0, w, d, h)], []


def disc(w, d, h, rng):
    """Round flat thing facing -y (clock, wall light): horizontal slices of a circle of diameter w = h."""
    n = 8
    zs = (np.arange(n) + 0.5) / n
    return [_box(0, 0, k * h / n, w * np.sqrt(1 - (2 * z - 1) ** 2), d, h / n) for k, z in enumerate(zs)], []


def ceiling_light(w, d, h, rng):
    """Flat round fitting under the ceiling; origin at its top."""
    return [("cyl", (0, 0, -0.06), w / 2, w / 2, 0.06)], []


def pendant(w, d, h, rng):
    """Hanging lamp: cord and shade below the ceiling; origin at its top."""
    drop = min(0.9, h)
    return [("cyl", (0, 0, -drop), 0.008, 0.008, drop), ("frustum", (0, 0, -drop - 0.25), w / 2, w * 0.15, 0.25)], []


def curtain(w, d, h, rng):
    n = max(3, int(w / 0.15))
    fw = w / n
    return [_box(-w / 2 + (k + 0.5) * fw, (d / 4) * (1 if k % 2 else -1), 0, fw * 1.05, d / 2, h) for k in range(n)], []


def blinds(w, d, h, rng):
    n = max(4, int(h / 0.08))
    return [_box(0, 0, k * h / n, w, d, h / n * 0.6) for k in range(n)], []


def door(w, d, h, rng):
    return [_box(0, 0, 0, w, d, h), _box(w / 2 - 0.08, -d / 2 - 0.03, 1.0, 0.12, 0.03, 0.03)], []


def doorframe(w, d, h, rng):
    t = 0.06
    return [_box(-w / 2 + t / 2, 0, 0, t, d, h), _box(w / 2 - t / 2, 0, 0, t, d, h),
            _box(0, 0, h - t, w - 2 * t, d, t)], []


def window(w, d, h, rng):
    t = 0.05
    parts = [_box(-w / 2 + t / 2, 0, 0, t, d, h), _box(w / 2 - t / 2, 0, 0, t, d, h), _box(0, 0, 0, w - 2 * t, d, t),
             _box(0, 0, h - t, w - 2 * t, d, t), ("plane", (-w / 2 + t, 0, t), (w - 2 * t, 0, 0), (0, 0, h - 2 * t))]
    if w > 1.1:
        parts.append(_box(0, 0, t, t * 0.8, d * 0.8, h - 2 * t))
    return parts, []


def radiator(w, d, h, rng):
    n = max(4, int(w / 0.06))
    fw = w / n
    return [_box(-w / 2 + (k + 0.5) * fw, 0, 0, fw * 0.5, d, h) for k in range(n)], [_top(w, d, h, margin=0.0)]


def appliance(w, d, h, rng):
    parts = [_box(0, 0, 0, w, d, h), _box(0, -d / 2 - 0.01, h * 0.3, w * 0.8, 0.02, h * 0.6)]
    return parts, [_top(w, d, h)]


def toilet(w, d, h, rng):
    bowl_h = 0.4
    parts = [("cyl", (0, -0.08, 0), w / 2 * 0.8, d * 0.35, bowl_h), ("cyl", (0, -0.08, bowl_h), w / 2, d * 0.38, 0.03),
             _box(0, d / 2 - 0.1, bowl_h - 0.05, w, 0.2, h - bowl_h + 0.05)]
    return parts, [Surface(-w / 2 + 0.02, w / 2 - 0.02, d / 2 - 0.18, d / 2 - 0.02, h, 0.5, "top")]


def sink(w, d, h, rng):
    t = 0.02
    parts = [_box(0, 0, 0, w, d, t), _box(-w / 2 + t / 2, 0, t, t, d, h - t), _box(w / 2 - t / 2, 0, t, t, d, h - t),
             _box(0, -d / 2 + t / 2, t, w - 2 * t, t, h - t), _box(0, d / 2 - t / 2, t, w - 2 * t, t, h - t),
             ("cyl", (0, d / 2 - 0.05, h), 0.02, 0.02, 0.15)]
    return parts, []


def tub(w, d, h, rng):
    t = 0.06
    parts = [_box(0, 0, 0, w, d, t), _box(-w / 2 + t / 2, 0, t, t, d, h - t), _box(w / 2 - t / 2, 0, t, t, d, h - t),
             _box(0, -d / 2 + t / 2, t, w - 2 * t, t, h - t), _box(0, d / 2 - t / 2, t, w - 2 * t, t, h - t)]
    return parts, []


def shower(w, d, h, rng):
    parts = [_box(0, 0, 0, w, d, 0.05), ("plane", (-w / 2, -d / 2, 0.05), (w, 0, 0), (0, 0, h - 0.05)),
             ("plane", (-w / 2, d / 2, 0.05), (0, -d, 0), (0, 0, h - 0.05)), ("cyl", (0, d / 2 - 0.05, h - 0.2), 0.06,
              0.06, 0.03)]
    return parts, []


def stair(w, d, h, rng):
    n = max(4, int(h / 0.18))
    return [_box(0, -d / 2 + (k + 0.5) * d / n, 0, w, d / n, (k + 1) * h / n) for k in range(n)], []


def ladder(w, d, h, rng):
    parts = [_box(sx * (w / 2 - 0.02), 0, 0, 0.04, d, h) for sx in (-1, 1)]
    parts += [_box(0, 0, z, w - 0.08, d * 0.6, 0.03) for z in np.arange(0.25, h - 0.1, 0.28)]
    return parts, []


def fireplace(w, d, h, rng):
    parts = [_box(-w / 2 + 0.15, 0, 0, 0.3, d, h - 0.08), _box(w / 2 - 0.15, 0, 0, 0.3, d, h - 0.08),
             _box(0, 0, h - 0.38, w - 0.6, d, 0.3), _box(0, -0.03, h - 0.08, w + 0.1, d + 0.06, 0.08), _box(0,
                  d / 2 - 0.03, 0, w - 0.6, 0.06, h - 0.38)]
    return parts, [_top(w, d, h)]


def hood(w, d, h, rng):
    return [_box(0, 0, 0, w, d, 0.12), ("frustum", (0, d * 0.15, 0.12), w * 0.3, w * 0.12, h - 0.12)], []


def laptop(w, d, h, rng):
    c, s = np.cos(np.radians(15)), np.sin(np.radians(15))
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return [_box(0, 0, 0, w, d, 0.02),
            ("box", (0, d / 2 - 0.01 + s * h / 2, 0.02 + c * h / 2 - 0.01), (w, 0.01, h - 0.02), rot)], []


def monitor(w, d, h, rng):
    return [_box(0, 0, 0, 0.22, d, 0.02), _box(0, 0.03, 0.02, 0.05, 0.03, 0.12), _box(0, 0, 0.1, w, 0.03, h - 0.1)], []


def tv(w, d, h, rng):
    return [_box(0, 0, 0, w, d, h), _box(0, -d / 2 - 0.002, 0.04, w - 0.05, 0.004, h - 0.08)], []


def pipe(w, d, h, rng):
    return [("cyl", (0, 0, 0), w / 2, d / 2, h)], []


RECIPES = {
    "box": box, "slab": slab, "cabinet": cabinet, "shelf": shelf, "wardrobe": wardrobe, "table": table,
    "desk": desk, "counter": counter, "chair": chair, "armchair": armchair, "sofa": sofa, "bed": bed,
    "bench": bench, "stool": stool, "lamp": lamp, "plant": plant, "bucket": bucket, "bottle": bottle, "cup": cup,
    "vase": vase, "plate": plate, "bowl": bowl, "sphere": sphere, "blob": blob, "pillow": pillow,
    "cluster": cluster, "stack": stack, "row": row, "pair": pair, "panel": panel, "disc": disc,
    "ceiling_light": ceiling_light, "pendant": pendant, "curtain": curtain, "blinds": blinds, "door": door,
    "doorframe": doorframe, "window": window, "radiator": radiator, "appliance": appliance, "toilet": toilet,
    "sink": sink, "tub": tub, "shower": shower, "stair": stair, "ladder": ladder, "fireplace": fireplace,
    "hood": hood, "laptop": laptop, "monitor": monitor, "tv": tv, "pipe": pipe,
}


def build(shape: str, size: np.ndarray, rng: np.random.Generator) -> tuple[list[tuple], list[Surface]]:
    """size: (3,) width, depth, height -> (parts, surfaces) of the named recipe."""
    if shape not in RECIPES:
        raise KeyError(f"shape recipe {shape!r}: expected one of {sorted(RECIPES)}")
    return RECIPES[shape](float(size[0]), float(size[1]), float(size[2]), rng)
