"""Room programs: what a bedroom, living room, kitchen, bathroom or office holds and how it is arranged.

Each program places furniture groups (groups.py), then every room gets openings, wall items, things on
surfaces and a few objects whose raw label is outside the 160 classes.
"""
from __future__ import annotations

import numpy as np

from oar_samplegen.catalog import EXTRA_LABELS
from oar_samplegen.groups import (
    SMALL_TOP,
    along,
    bed_group,
    count,
    desk_group,
    floor_cluster,
    kitchen_run,
    openings,
    pick,
    picture_row,
    scaled,
    sofa_group,
    sprinkle,
    storage,
    table_with_chairs,
    tv_corner,
    wall_shelves,
)
from oar_samplegen.rooms import Obj, Scene

ROOM_TYPES = ("living room", "bedroom", "kitchen", "bathroom", "office")
ROOM_WEIGHTS = (0.3, 0.25, 0.17, 0.13, 0.15)
ROOM_SIZES = {  # (width range, depth range) in metres
    "living room": ((4.0, 6.5), (3.5, 5.5)), "bedroom": ((3.2, 5.0), (3.0, 4.5)), "kitchen": ((3.0, 5.0), (2.6, 4.2)),
    "bathroom": ((2.0, 3.2), (1.8, 2.8)), "office": ((3.5, 6.0), (3.0, 5.0)),
}
TABLE_TOP = ("fruit plate", "plate", "cup", "bottle", "vase", "menu", "napkins")
FLOOR_THINGS = ("plant", "box", "trash can", "bag", "basket", "backpack", "suitcase", "lamp", "stool", "bucket", "pack",
                "clutter", "shoes", "ottoman", "laundry basket", "ball", "chair", "item", "object")
CLUSTERED = ("box", "plant", "item", "object", "bag", "basket", "stool", "chair", "pack", "trash can", "bucket",
             "shoes", "clothes")


def kitchen(scene: Scene) -> None:
    """A kitchen run, a fridge, often a table with chairs, bins, some storage."""
    kitchen_run(scene)
    if scene.rng.random() < 0.8:
        scene.against_wall(scene.make("refrigerator"))
    if scene.rng.random() < 0.75:
        table = table_with_chairs(scene, pick(scene.rng, ("dining table", "table")),
                                  pick(scene.rng, ("chair", "dining chair")), count(scene.rng, 2, 6))
        if table is not None:
            sprinkle(scene, [table], count(scene.rng, 0, 3), TABLE_TOP)
    for label in ("trash can", "trashcan", "garbage bin", "bin", "recycle bin"):
        if scene.rng.random() < 0.25:
            scene.on_floor(scene.make(label))
    storage(scene, ("shelf", "cupboard", "cabinet"), count(scene.rng, 0, 1))


def bathroom(scene: Scene) -> None:
    """Toilet, bath cabinet with a sink and mirror, bathtub or shower, towels, appliances."""
    rng = scene.rng
    toilet = scene.make("toilet")
    if scene.against_wall(toilet):
        k, u = toilet.side, along(scene, toilet)
        scene.on_wall(scene.make(pick(rng, ("toilet paper dispenser", "toilet paper"))), side=k, u=u + 0.45)
        if rng.random() < 0.6:
            scene.on_floor(scene.make("toilet brush"), near=toilet, dist=(0.03, 0.15))
        scene.reserve_front(toilet, 0.4)
    if rng.random() < 0.5:
        scene.against_wall(scene.make("bathtub"))
    elif rng.random() < 0.6:
        scene.against_wall(scene.make("shower"))
    cab = scene.make("bath cabinet")
    if scene.against_wall(cab, front=0.4):
        top = cab.surfaces[0]
        size = (min(0.55, top.x1 - top.x0 - 0.04), top.y1 - top.y0 - 0.04, 0.17)
        scene.on_host(scene.make(pick(rng, ("sink", "basin"), p=(0.8, 0.2)), size=size), [cab], turn=False)
        if rng.random() < 0.7:
            scene.on_wall(scene.make("mirror"), side=cab.side, u=along(scene, cab), z=cab.z_range()[1] + 0.3)
        sprinkle(scene, [cab], count(rng, 0, 2), ("soap dish", "cleanser", "tube", "bottle", "cup"))
    for _ in range(count(rng, 0, 2)):
        scene.on_wall(scene.make("towel"))
    for label, p in (("washing machine", 0.35), ("laundry basket", 0.3), ("trash can", 0.5), ("bidet", 0.1),
                     ("scale", 0.2)):
        if rng.random() < p:
            obj = scene.make(label)
            if label in ("washing machine", "bidet"):
                scene.against_wall(obj)
            else:
                scene.on_floor(obj)
    if rng.random() < 0.4:
        scene.on_wall(scene.make(pick(rng, ("extractor fan", "hand dryer", "pipe", "socket"))))
    storage(scene, ("shelf", "cabinet"), count(rng, 0, 1))


def living_room(scene: Scene) -> None:
    """Sofa corner, plants, tv, storage, sometimes a dining table or a fireplace."""
    sofa_group(scene)
    for _ in range(count(scene.rng, 0, 2)):
        scene.against_wall(scene.make("plant"), gap=0.05)
    tv_corner(scene)
    storage(scene, ("shelf", "bookshelf", "cabinet", "commode", "showcase"), count(scene.rng, 1, 3))
    if scene.rng.random() < 0.5:
        table_with_chairs(scene, "dining table", pick(scene.rng, ("chair", "dining chair")), count(scene.rng, 2, 6))
    if scene.rng.random() < 0.15:
        scene.against_wall(scene.make("fireplace"))


def bedroom(scene: Scene) -> None:
    """Bed group, wardrobe or storage, sometimes a desk, a chair with clothes."""
    bed_group(scene)
    storage(scene, ("wardrobe", "closet", "commode", "shelf", "cabinet"), count(scene.rng, 1, 2))
    if scene.rng.random() < 0.5:
        desk_group(scene)
    if scene.rng.random() < 0.5:
        chair = scene.make("chair")
        if scene.on_floor(chair) and scene.rng.random() < 0.5:
            scene.on_host(scene.make("clothes"), [chair], ("seat",))


def office(scene: Scene) -> None:
    """One to three desks with chairs, spare chairs, plants, storage, a board."""
    for _ in range(count(scene.rng, 1, 3)):
        desk_group(scene)
    chair = scene.make("chair")
    for _ in range(count(scene.rng, 0, 3)):
        scene.on_floor(scene.copy_of(chair))
    for _ in range(count(scene.rng, 0, 2)):
        scene.on_floor(scene.make("plant"))
    storage(scene, ("shelf", "bookshelf", "cabinet", "cupboard", "rack"), count(scene.rng, 1, 2))
    if scene.rng.random() < 0.5:
        scene.on_wall(scene.make(pick(scene.rng, ("board", "whiteboard", "screen"))))


def furnish(rng: np.random.Generator, room_type: str | None = None,
            wall_rng: np.random.Generator | None = None) -> Scene:
    """A furnished room of a random (or the given) type; wall_rng: its walls in pieces (rooms.Scene)."""
    room_type = room_type or ROOM_TYPES[int(rng.choice(len(ROOM_TYPES), p=ROOM_WEIGHTS))]
    (w0, w1), (d0, d1) = ROOM_SIZES[room_type]
    scene = Scene(rng, rng.uniform(w0, w1), rng.uniform(d0, d1), rng.uniform(2.4, 2.9), ceiling=rng.random() < 0.85,
                  wall_rng=wall_rng)
    scene.room_type = room_type
    # How cluttered the room is: real scans range from a bare bathroom (~14 objects) to a full living room (~50).
    scene.richness = float(rng.choice([0.3, 0.8, 1.4], p=[0.35, 0.4, 0.25]))
    openings(scene)
    PROGRAMS[room_type](scene)
    decorate(scene)
    return scene


PROGRAMS = {"living room": living_room, "bedroom": bedroom, "kitchen": kitchen, "bathroom": bathroom, "office": office}


def decorate(scene: Scene) -> None:
    """What any room gets: wall and floor things, maybe a table and a ceiling light, 1-3 labels outside the 160."""
    rng = scene.rng
    _wall_things(scene)
    _floor_things(scene)
    if rng.random() < 0.35:
        table = scene.make("table")
        if scene.on_floor(table, movable=False):
            sprinkle(scene, [table], count(rng, 0, 3), SMALL_TOP)
    if rng.random() < 0.45:
        label = pick(rng, ("light", "lamp"), p=(0.6, 0.4))
        obj = scene.make(label, shape="ceiling_light" if label == "light" else "pendant",
                         size=(rng.uniform(0.3, 0.45), 0.3, 0.9))
        scene.on_ceiling(obj)
    hosts = [o for o in scene.objects if o.surfaces and o.place in ("wallfloor", "floor")]
    if hosts:
        sprinkle(scene, hosts, scaled(scene, 0, 4), SMALL_TOP)
    for _ in range(count(rng, 1, 3)):
        _place_extra(scene, pick(rng, tuple(EXTRA_LABELS)), hosts)


def _wall_things(scene: Scene) -> None:
    """Pictures (alone or in rows), wall shelves, clocks, mirrors, wall lamps, clothes on hooks."""
    rng = scene.rng
    hangers = ("picture", "clock", "mirror", "light", "frame", "board", "lamp", "clothes", "shelf")
    for _ in range(scaled(scene, 0, 4)):
        label = pick(rng, hangers, p=(0.3, 0.06, 0.05, 0.08, 0.05, 0.03, 0.15, 0.08, 0.2))
        if label == "picture" and rng.random() < 0.5:
            picture_row(scene)
        elif label == "shelf":
            wall_shelves(scene)
        elif label == "lamp":
            scene.on_wall(scene.make("lamp", shape="disc", size=(0.25, 0.15, 0.25)), pred="hanging on")
        else:
            scene.on_wall(scene.make(label), pred="hanging on" if label in ("frame", "clothes") else None)


def _floor_things(scene: Scene) -> None:
    """Loose things on the floor, some against a wall, some piled or grouped."""
    rng = scene.rng
    for _ in range(scaled(scene, 1, 4)):
        label = pick(rng, FLOOR_THINGS)
        obj = scene.make(label)
        if label in ("plant", "lamp", "box", "suitcase", "backpack", "bag") and rng.random() < 0.5:
            placed = scene.against_wall(obj, gap=0.05, pred="leaning against" if label == "bag" else None)
        else:
            placed = scene.on_floor(obj)
        if placed and label == "box" and rng.random() < 0.4:  # boxes pile up
            scene.on_host(scene.make("box", size=(obj.hi - obj.lo) * rng.uniform(0.5, 0.9)), [obj])
    for _ in range(scaled(scene, 0, 2)):
        floor_cluster(scene, pick(rng, CLUSTERED))


def _place_extra(scene: Scene, label: str, hosts: list[Obj]) -> bool:
    """An object with a raw label outside the 160 classes, at its catalog placement."""
    obj = scene.make(label)
    place = EXTRA_LABELS[label].place
    if place == "wall":
        return scene.on_wall(obj)
    if place == "surface":
        return bool(hosts) and scene.on_host(obj, hosts)
    return scene.on_floor(obj)
