"""Readers for 3RScan metadata: ``3RScan.json`` (rescan -> reference transforms) and ``semseg.v2.json``."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from oar_data.errors import JSONFormatError
from oar_data.ids import check_scan_id
from oar_data.layout import decode_transform
from oar_data.ssg import is_int, is_number, load_json
from oar_data.types import Environment, SemSegObject


def numbers(path: Path, item: str, values, n: int, what: str) -> np.ndarray:
    """A JSON list of ``n`` finite numbers -> (n,) float64; anything else (strings, bools, null, nesting, NaN) is a
    JSONFormatError naming the first offending element."""
    if not isinstance(values, list) or len(values) != n:
        raise JSONFormatError(path, f"{item} = {values!r:.80}", f"{n} finite numbers ({what})")
    for i, v in enumerate(values):
        if not is_number(v):
            raise JSONFormatError(path, f"{item}[{i}] = {v!r:.40}", f"a finite number ({what})")
    return np.asarray(values, dtype=np.float64)


def parse_transform(path: Path, item: str, values) -> np.ndarray:
    """16 finite numbers, column-major (``T = reshape(4, 4).T``), translation in metres -> (4, 4) float64.

    Whether it is rigid is checked where it is applied (oar_data.scan.check_rigid), so a bad transform fails its
    scan, not the whole file."""
    return decode_transform(numbers(path, item, values, 16, "column-major 4x4 rescan -> reference transform"))


def _parse_rescans(path: Path, where: str, scans) -> dict[str, np.ndarray | None]:
    if not isinstance(scans, list):
        raise JSONFormatError(path, f"{where} = {scans!r:.60}", "a list of rescan objects")
    rescans = {}
    for j, scan in enumerate(scans):
        if not isinstance(scan, dict) or "reference" not in scan:
            raise JSONFormatError(path, f"{where}[{j}]", 'a rescan object with a "reference" key')
        ref = check_scan_id(path, f"{where}[{j}].reference", scan["reference"])  # it becomes a path under --rscan
        t = scan.get("transform")
        rescans[ref] = None if t is None else parse_transform(path, f"{where}[{j}].transform", t)
    return rescans


def read_3rscan_json(path: str | os.PathLike) -> list[Environment]:
    """All environments; rescans without a ``transform`` (some test scans) are listed with ``None``."""
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, list):
        raise JSONFormatError(path, "top level", "a list of environments")
    envs = []
    for k, env in enumerate(data):
        if not isinstance(env, dict) or "reference" not in env:
            raise JSONFormatError(path, f"[{k}]", 'an environment object with a "reference" key')
        ref = check_scan_id(path, f"[{k}].reference", env["reference"])
        kind = env.get("type", "")
        if not isinstance(kind, str):
            raise JSONFormatError(path, f"[{k}].type = {kind!r:.60}", 'a string ("train", "validation", "test")')
        rescans = _parse_rescans(path, f"[{k}].scans", env.get("scans", []))
        envs.append(Environment(reference=ref, type=kind, rescans=rescans))
    return envs


def transforms_by_scan(envs: list[Environment]) -> dict[str, np.ndarray | None]:
    """scan id -> rescan->reference (4, 4); references map to the identity."""
    out: dict[str, np.ndarray | None] = {}
    for env in envs:
        out[env.reference] = np.eye(4)
        out.update(env.rescans)
    return out


def _parse_group(path: Path, where: str, g) -> SemSegObject:
    """One ``segGroups`` entry: objectId (or id), label and its oriented box."""
    if not isinstance(g, dict) or "label" not in g or "obb" not in g or not {"objectId", "id"} & set(g):
        raise JSONFormatError(path, where, "an object with id/objectId, label and obb")
    key = "objectId" if "objectId" in g else "id"
    if not is_int(g[key]) or g[key] < 0:
        raise JSONFormatError(path, f"{where}.{key} = {g[key]!r:.40}", "an object id: an integer >= 0")
    if not isinstance(g["label"], str):
        raise JSONFormatError(path, f"{where}.label = {g['label']!r:.40}", "a label string")
    obb = g["obb"]
    if not isinstance(obb, dict) or not {"centroid", "axesLengths", "normalizedAxes"} <= set(obb):
        raise JSONFormatError(path, f"{where}.obb", "an object with centroid, axesLengths, normalizedAxes")
    centroid = numbers(path, f"{where}.obb.centroid", obb["centroid"], 3, "box centre")
    lengths = numbers(path, f"{where}.obb.axesLengths", obb["axesLengths"], 3, "box side lengths")
    axes = numbers(path, f"{where}.obb.normalizedAxes", obb["normalizedAxes"], 9, "box axes, column-major 3x3")
    return SemSegObject(id=g[key], label=g["label"], centroid=tuple(centroid.tolist()),
                        axes_lengths=tuple(lengths.tolist()), axes=axes.reshape(3, 3).T)


def read_semseg(path: str | os.PathLike) -> dict[int, SemSegObject]:
    """``segGroups`` of a semseg.v2.json keyed by objectId."""
    path = Path(path)
    data = load_json(path)
    groups = data.get("segGroups") if isinstance(data, dict) else None
    if not isinstance(groups, list):
        raise JSONFormatError(path, "top level", 'an object with a "segGroups" list')
    out, first = {}, {}
    for k, g in enumerate(groups):
        obj = _parse_group(path, f"segGroups[{k}]", g)
        if obj.id in out:
            raise JSONFormatError(path, f"segGroups[{k}].objectId = {obj.id}",
                                  f"each objectId once (it is also segGroups[{first[obj.id]}]): which label is meant "
                                  "is not known")
        out[obj.id], first[obj.id] = obj, k
    return out
