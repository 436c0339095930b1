"""Furniture groups and helpers the room programs are made of: a bed with nightstands, a sofa corner, a table
with matching chairs, a kitchen run, storage with things inside, openings, clusters and rows on walls."""
from __future__ import annotations

import numpy as np

from oar_samplegen.catalog import pick_weight
from oar_samplegen.rooms import Obj, Scene

SMALL_TOP = ("vase", "plant", "book", "box", "cup", "bottle", "decoration", "item", "object", "lamp", "bag", "clutter",
             "pile of books", "frame", "plate", "basket", "jar", "telephone", "flowers", "papers", "bowl", "candle")
KITCHEN_TOP = ("kettle", "microwave", "toaster", "coffee machine", "cutting board", "bottle", "jar", "plate", "pot",
               "pan", "kitchen appliance", "bowl")
DESK_TOP = ("table lamp", "papers", "book", "cup", "keyboard", "telephone", "printer", "pile of papers", "laptop",
            "box", "bottle")
SMALL_INNER = ("book", "books", "box", "folder", "frame", "object", "clutter", "basket", "pile of books", "decoration",
               "pillow", "item", "towel", "clothes")


def pick(rng: np.random.Generator, labels: tuple, p=None) -> str:
    """One of labels, with probabilities p or else in proportion to how often the real sub-graphs hold them."""
    if p is None:
        w = np.array([pick_weight(label) for label in labels])
        p = w / w.sum()
    return labels[int(rng.choice(len(labels), p=p))]


def count(rng: np.random.Generator, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1))


def scaled(scene: Scene, lo: int, hi: int) -> int:
    """A count in lo..hi scaled by the room's richness."""
    return int(round(count(scene.rng, lo, hi) * scene.richness))


def sprinkle(scene: Scene, hosts: list[Obj], n: int, labels: tuple, kinds=("top",)) -> None:
    """Up to n objects drawn from labels, each on a surface of one of hosts."""
    for _ in range(n):
        label = pick(scene.rng, labels)
        if label == "lamp":
            obj = scene.make("table lamp")
        elif label == "plant":  # a pot plant, not a floor plant
            obj = scene.make("plant", size=(0.25, 0.25, scene.rng.uniform(0.3, 0.5)))
        else:
            obj = scene.make(label)
        scene.on_host(obj, hosts, kinds)


def openings(scene: Scene) -> None:
    """A door in its frame, 0-2 windows with sills, curtains, blinds and a heater below."""
    rng = scene.rng
    if rng.random() < 0.6:
        frame = scene.make("doorframe")
        if scene.against_wall(frame, front=0.8, gap=0.0, pred="standing on"):
            frame.extra = [(scene.wall_at(frame.side, along(scene, frame)), "attached to")]
            door = scene.make("door", size=(frame.hi[0] - frame.lo[0] - 0.12, 0.045, frame.hi[2] - 0.07))
            door.pos, door.yaw = frame.pos.copy(), frame.yaw
            pred = pick(rng, ("hanging on", "belonging to", "attached to"), p=(0.45, 0.35, 0.2))
            parent = frame.oid if pred == "belonging to" else scene.wall_at(frame.side, along(scene, frame))
            scene.add_at(door, "wallfloor", parent, pred)
    else:
        scene.against_wall(scene.make("door"), front=0.8, pred=pick(rng, ("hanging on", "attached to"), p=(0.7, 0.3)))
    for _ in range(count(rng, 0, 2)):
        win = scene.make("window")
        if not scene.on_wall(win):
            continue
        k, u, z0 = win.side, along(scene, win), win.z_range()[0]
        if scene.wall_rng is not None:  # generator 4: the wall below a window is a piece of its own
            half = (win.hi[0] - win.lo[0]) / 2
            scene.cut_below(k, u - half, u + half, z0)
        if rng.random() < 0.5:
            sill = scene.make("windowsill", size=(win.hi[0] - win.lo[0] + 0.1, rng.uniform(0.18, 0.28), 0.04))
            if scene.on_wall(sill, side=k, u=u, z=z0 - 0.045) and rng.random() < 0.5:
                sprinkle(scene, [sill], count(rng, 1, 2), ("plant", "box", "decoration", "vase", "object"))
        if rng.random() < 0.55:
            cw = rng.uniform(0.4, 0.7)
            for du in (-1, 1):
                cur = scene.make("curtain", size=(cw, 0.1, min(scene.H - 0.15, 2.3)))
                scene.on_wall(cur, side=k, u=u + du * ((win.hi[0] - win.lo[0] + cw) / 2 + 0.04), z=0.05)
        elif rng.random() < 0.3:
            scene.on_wall(scene.make("blinds", size=(win.hi[0] - win.lo[0], 0.04, 0.5)), side=k, u=u, z=z0 + 0.6)
        if rng.random() < 0.6:
            scene.on_wall(scene.make(pick(rng, ("heater", "radiator"))), side=k, u=u, z=0.12)
    if rng.random() < 0.3:
        scene.on_wall(scene.make(pick(rng, ("heater", "radiator"))), z=0.12)


def along(scene: Scene, obj: Obj) -> float:
    """Position of a wall-bound object along its side."""
    s = scene.sides[obj.side]
    return float(np.dot(obj.pos[:2] - s.origin, s.direction))


def table_with_chairs(scene: Scene, table_label: str, chair_label: str, n_chairs: int) -> Obj | None:
    """A free-standing table and n matching chairs facing it."""
    table = scene.make(table_label)
    yaw = float(scene.rng.integers(2)) * np.pi / 2 + scene.rng.normal(0, 0.05)
    if not scene.on_floor(table, yaw=yaw, movable=False, margin=max(table.hi[:2]) + 0.75):
        return None
    table_rect = scene.floor_blocked.pop()  # on_floor blocked the table's rect last; chairs may tuck under it
    chair = scene.make(chair_label)
    w, d = table.hi[0], table.hi[1]  # half extents
    seats = [(-0.5, -1, np.pi), (0.5, 1, 0.0), (0.5, -1, np.pi), (-0.5, 1, 0.0), (-1, 0, np.pi / 2), (1, 0, -np.pi / 2)]
    if w < 0.55:  # narrow table: one chair per long side
        seats = [(0, -1, np.pi), (0, 1, 0.0), (-1, 0, np.pi / 2), (1, 0, -np.pi / 2)]
    for fx, fy, rel in seats[:n_chairs]:
        c = scene.copy_of(chair) if scene.rng.random() < 0.85 else scene.make(chair_label)
        gap = c.hi[1] + scene.rng.uniform(-0.25, 0.1)  # negative: tucked under the table top
        local = (fx * w, fy * (d + gap)) if fy else (fx * (w + gap), 0.0)
        pos = table.to_room(np.array([[local[0], local[1], 0.0]]))[0]
        scene.place_floor_at(c, pos, table.yaw + rel + scene.rng.normal(0, 0.12))
    scene.floor_blocked.append(table_rect)
    return table


def bed_group(scene: Scene) -> None:
    """A bed against a wall, matching nightstands, pillows, maybe a blanket and things lying on it."""
    rng = scene.rng
    bed = scene.make("bed")
    if not scene.against_wall(bed):
        return
    k, u, half = bed.side, along(scene, bed), bed.hi[0]
    stand = scene.make(pick(rng, ("nightstand", "bedside table", "commode"), p=(0.6, 0.3, 0.1)))
    for du in (-1, 1):
        if rng.random() < 0.75:
            s = scene.copy_of(stand)
            if scene.against_wall(s, side=k, u=u + du * (half + s.hi[0] + 0.05), tries=1):
                sprinkle(scene, [s], count(rng, 0, 2), ("table lamp", "book", "cup", "decoration", "clock", "bottle"))
    flat = rng.random() < 0.5  # flat on the mattress, or upright against the headboard
    pillow = scene.make("pillow",
                        size=(rng.uniform(0.5, 0.7), rng.uniform(0.35, 0.45), rng.uniform(0.1, 0.18)) if flat else None)
    for _ in range(count(rng, 2, 4)):
        scene.on_host(scene.copy_of(pillow), [bed], ("seat",), back=True, turn=False)
    if rng.random() < 0.6:
        scene.on_host(scene.make("blanket", size=(bed.hi[0] * 1.6, 1.0, 0.05)), [bed], ("seat",), turn=False)
    for _ in range(count(rng, 0, 2)):
        scene.on_host(scene.make(pick(rng, ("clothes", "stuffed animal", "cushion", "bag"))), [bed], ("seat",))
    scene.reserve_front(bed, 0.4)


def sofa_group(scene: Scene) -> None:
    """A sofa with cushions, a carpet and a low table in front, armchairs or ottomans, a side table."""
    rng = scene.rng
    sofa = scene.make(pick(rng, ("sofa", "couch")))
    if not scene.against_wall(sofa, front=0.3):
        return
    ahead = np.append(scene.sides[sofa.side].normal, 0.0)
    if rng.random() < 0.5:
        carpet = scene.make("carpet")
        pos = sofa.pos + ahead * (sofa.hi[1] + carpet.hi[1] - rng.uniform(0.2, 0.5))
        scene.place_floor_at(carpet, pos, sofa.yaw + rng.normal(0, 0.05), block=False, movable=False)
    table = scene.make(pick(rng, ("coffee table", "couch table", "table")))
    if table.label == "table":
        table = scene.make("table", size=(1.0, 0.6, 0.45))
    pos = sofa.pos + ahead * (sofa.hi[1] + table.hi[1] + rng.uniform(0.3, 0.5))
    if scene.place_floor_at(table, pos, sofa.yaw + rng.normal(0, 0.05)):
        sprinkle(scene, [table], count(rng, 1, 3), SMALL_TOP)
    cushion = scene.make(pick(rng, ("pillow", "cushion")),
                         size=(rng.uniform(0.38, 0.5), rng.uniform(0.12, 0.18), rng.uniform(0.35, 0.45)))
    for _ in range(count(rng, 3, 5)):
        scene.on_host(scene.copy_of(cushion), [sofa], ("seat",), back=True, turn=False)
    if rng.random() < 0.3:
        scene.on_host(scene.make("blanket", size=(0.9, 0.7, 0.05)), [sofa], ("seat",))
    arm = scene.make(pick(rng, ("armchair", "sofa chair", "ottoman", "footstool")))
    for _ in range(count(rng, 0, 2)):
        chair = scene.copy_of(arm)
        if scene.on_floor(chair, near=table if table.oid else sofa, dist=(0.2, 0.6)) and rng.random() < 0.4:
            scene.on_host(scene.make(pick(rng, ("pillow", "cushion"))), [chair], ("seat",), back=True, turn=False)
    if rng.random() < 0.6:
        side = scene.make("side table")
        if scene.on_floor(side, near=sofa, dist=(0.05, 0.2)):
            sprinkle(scene, [side], count(rng, 0, 2), ("table lamp", "plant", "vase", "book"))


def tv_corner(scene: Scene) -> None:
    """A tv stand against a wall with the tv on it or on the wall above."""
    rng = scene.rng
    stand = scene.make(pick(rng, ("tv stand", "commode", "cabinet"), p=(0.7, 0.15, 0.15)))
    if scene.against_wall(stand):
        tv = scene.make("tv")
        on_stand = rng.random() < 0.6 and scene.on_host(tv, [stand], turn=False, back=True)
        if not on_stand:
            scene.on_wall(tv, side=stand.side, u=along(scene, stand), z=stand.z_range()[1] + 0.3)
        sprinkle(scene, [stand], count(rng, 0, 2), ("player", "decoration", "plant", "box", "speaker"))


def storage(scene: Scene, labels: tuple, n: int, inner: int = 3) -> list[Obj]:
    """n pieces of storage furniture against walls, some with things inside and on top."""
    out = []
    for _ in range(n):
        obj = scene.make(pick(scene.rng, labels))
        if not scene.against_wall(obj):
            continue
        out.append(obj)
        if scene.rng.random() < 0.3:  # a matching piece beside it
            twin = scene.copy_of(obj)
            if scene.against_wall(twin, side=obj.side, u=along(scene, obj) + obj.hi[0] * 2 + 0.02, tries=1):
                out.append(twin)
    for obj in out:
        sprinkle(scene, [obj], count(scene.rng, 0, inner), SMALL_INNER, kinds=("inner",))
        sprinkle(scene, [obj], count(scene.rng, 0, 2), SMALL_TOP + ("box", "plant"), kinds=("top",))
    return out


def desk_group(scene: Scene) -> None:
    """A desk against a wall with a screen and things on it, a chair in front."""
    rng = scene.rng
    desk = scene.make(pick(rng, ("desk", "computer desk", "table"), p=(0.6, 0.25, 0.15)))
    if not scene.against_wall(desk):
        return
    if rng.random() < 0.7:
        scene.on_host(scene.make(pick(rng, ("monitor", "laptop"))), [desk], turn=False, back=True)
    sprinkle(scene, [desk], count(rng, 0, 3), DESK_TOP)
    chair = scene.make(pick(rng, ("chair", "desk chair", "stool"), p=(0.75, 0.15, 0.1)))
    s = scene.sides[desk.side]
    pos = desk.pos[:2] + s.normal * (desk.hi[1] + chair.hi[1] + rng.uniform(0.0, 0.25))
    scene.place_floor_at(chair, pos, desk.yaw + rng.normal(0, 0.25))
    if rng.random() < 0.3:
        scene.on_floor(scene.make(pick(rng, ("pc", "trash can", "box"))), near=desk, dist=(0.05, 0.2))
    scene.reserve_front(desk, 0.5)


def kitchen_run(scene: Scene) -> None:
    """Base cabinets along one wall with a counter, sink and stove built in, a hood and wall cabinets."""
    rng = scene.rng
    k = int(rng.integers(4))
    s = scene.sides[k]
    cab = scene.make("kitchen cabinet")
    w = cab.hi[0] - cab.lo[0]
    n = max(2, min(5, int((s.length - 0.4) / (w + 0.01))))
    u0 = rng.uniform(0.05, max(0.06, s.length - n * (w + 0.01) - 0.05)) + w / 2
    run = [scene.copy_of(cab) for _ in range(n)]
    run = [c for i, c in enumerate(run) if scene.against_wall(c, side=k, u=u0 + i * (w + 0.01), tries=1)]
    if not run:
        return
    counter = scene.make("kitchen counter", size=(len(run) * (w + 0.01), 0.62, 0.04))
    counter.surfaces = [counter.surfaces[0]]
    counter.yaw = run[0].yaw
    counter.pos = (run[0].pos + run[-1].pos) / 2 + [0, 0, run[0].hi[2]]
    scene.add_at(counter, "surface", run[len(run) // 2].oid, pick(rng, ("part of", "standing on"), p=(0.8, 0.2)))
    for label in ("sink", "stove"):
        if rng.random() < 0.75:
            scene.on_host(scene.make(label), [counter], turn=False)
    sprinkle(scene, [counter], count(rng, 1, 4), KITCHEN_TOP)
    hood_u = along(scene, run[len(run) // 2])
    if rng.random() < 0.5:
        scene.on_wall(scene.make("kitchen hood"), side=k, u=hood_u, z=counter.z_range()[1] + 0.65)
    upper = scene.make("kitchen cabinet", size=(w, 0.35, 0.7))
    for i in range(len(run)):
        if rng.random() < 0.5:
            scene.on_wall(scene.copy_of(upper), side=k, u=along(scene, run[i]), z=1.5, pred="attached to")


def floor_cluster(scene: Scene, label: str) -> None:
    """Two to four objects of one label close together on the floor (piles of boxes, a group of plants)."""
    rng = scene.rng
    first = scene.make(label)
    if not scene.on_floor(first):
        return
    last = first
    for _ in range(count(rng, 1, 3)):
        obj = scene.copy_of(first) if rng.random() < 0.5 else scene.make(label)
        if scene.on_floor(obj, near=last, dist=(0.02, 0.25), tries=10):
            last = obj


def picture_row(scene: Scene) -> None:
    """Two or three pictures side by side on one wall, at one or at different heights."""
    rng = scene.rng
    first = scene.make("picture")
    if not scene.on_wall(first):
        return
    u, z = along(scene, first), first.pos[2]
    for k in range(1, count(rng, 2, 3)):
        pic = scene.make("picture") if rng.random() < 0.5 else scene.copy_of(first)
        step = first.hi[0] + pic.hi[0] + rng.uniform(0.1, 0.3)
        scene.on_wall(pic, side=first.side, u=u + k * step,
                      z=z + (rng.uniform(-0.4, 0.4) if rng.random() < 0.5 else 0.0), tries=1)


def wall_shelves(scene: Scene) -> None:
    """One or two wall-mounted shelf boards, above each other, with things on them."""
    rng = scene.rng
    board = scene.make("shelf", shape="box", size=(rng.uniform(0.6, 1.2), rng.uniform(0.2, 0.3), 0.03))
    if not scene.on_wall(board, z=rng.uniform(1.1, 1.4), pred="attached to"):
        return
    boards = [board]
    if rng.random() < 0.5:
        upper = scene.copy_of(board)
        if scene.on_wall(upper, side=board.side, u=along(scene, board), z=board.pos[2] + rng.uniform(0.35, 0.5),
                         pred="attached to", tries=1):
            boards.append(upper)
    sprinkle(scene, boards, count(rng, 1, 3),
             ("book", "books", "plant", "box", "vase", "decoration", "frame", "object"))
