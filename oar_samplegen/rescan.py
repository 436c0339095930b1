"""Rescans: the same room some time later (a few objects moved or removed) seen from a new scanner frame."""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from oar_data.frames import rotation_z
from oar_samplegen.rooms import Obj, Scene, rects_overlap

MAX_TILT_DEG = 0.9  # real rescans tilt < 1 degree at the median


@dataclass(frozen=True)
class Changes:
    """moved: objectId -> (4, 4) room-frame motion; removed: objectIds gone in the rescan (with what rested on them)."""

    moved: dict
    removed: tuple


def _descendants(objs: list[Obj], oid: int) -> list[Obj]:
    out, frontier = [], [oid]
    while frontier:
        kids = [o for o in objs if o.parent in frontier and o.place not in ("structure",)]
        out += kids
        frontier = [k.oid for k in kids]
    return out


def _floor_rects(objs: list[Obj], skip: set[int]) -> list[np.ndarray]:
    """xy rects of everything that takes floor space, except the objectIds in skip."""
    low = [o for o in objs if o.place in ("floor", "wallfloor") or (o.place == "wall" and o.z_range()[0] < 0.9)]
    return [o.room_rect() for o in low if o.oid not in skip and o.label != "carpet"]


def _move(objs: list[Obj], obj: Obj, motion: np.ndarray) -> None:
    for o in [obj] + _descendants(objs, obj.oid):
        o.pos = motion[:3, :3] @ o.pos + motion[:3, 3]
        o.yaw = o.yaw + float(np.arctan2(motion[1, 0], motion[0, 0]))


def rescan_objects(scene: Scene, rng: np.random.Generator) -> tuple[list[Obj], Changes]:
    """A copy of the scene's objects with 1-3 floor objects moved and 0-2 small objects removed."""
    objs = [copy.copy(o) for o in scene.objects]
    for o in objs:
        o.pos = o.pos.copy()
    moved = {}
    movers = [o for o in objs if o.place == "floor" and o.movable]
    for k in rng.permutation(len(movers))[: int(rng.integers(1, 4))]:
        obj = movers[int(k)]
        group = {obj.oid} | {d.oid for d in _descendants(objs, obj.oid)}
        for _ in range(10):
            turn = rotation_z(float(rng.normal(0, 0.5)), radians=True)
            step = rng.uniform(0.15, 0.8) * np.append(rng.normal(size=2) / np.sqrt(2), 0.0)
            motion = np.eye(4)
            motion[:3, :3], motion[:3, 3] = turn, obj.pos - turn @ obj.pos + step
            saved = [(o, o.pos.copy(), o.yaw) for o in objs if o.oid in group]
            _move(objs, obj, motion)
            rect = obj.room_rect()
            inside = rect[0] >= 0 and rect[1] >= 0 and rect[2] <= scene.W and rect[3] <= scene.D
            if inside and not any(rects_overlap(rect, b) for b in _floor_rects(objs, group)):
                moved[obj.oid] = motion
                break
            for o, pos, yaw in saved:
                o.pos, o.yaw = pos, yaw
    leaves = [o for o in objs if o.movable and o.oid not in moved and not _descendants(objs, o.oid)]
    removed = sorted(int(leaves[int(k)].oid) for k in rng.permutation(len(leaves))[: int(rng.integers(0, 3))])
    return [o for o in objs if o.oid not in removed], Changes(moved, tuple(removed))


def rescan_transform(rng: np.random.Generator, yaw: float, tilted: bool = True) -> np.ndarray:
    """(4, 4) rescan -> reference: ``yaw`` (radians: reference frame yaw minus the rescan's, both from the room), a
    translation in metres and, when tilted, a tilt under 1 degree."""
    t = np.array([rng.uniform(-2.5, 2.5), rng.uniform(-2.5, 2.5), rng.uniform(-0.15, 0.15)])
    a = rng.uniform(0, 2 * np.pi)
    tilt = np.radians(rng.uniform(0, MAX_TILT_DEG)) if tilted else 0.0
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    tilt_m = np.eye(3) + np.sin(tilt) * k + (1 - np.cos(tilt)) * (k @ k)  # Rodrigues
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = tilt_m @ rotation_z(yaw, radians=True), t
    return out
