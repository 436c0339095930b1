"""Readers for 3RScan metadata: ``3RScan.json`` (rescan -> reference transforms) and ``semseg.v2.json``."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from oar_data.errors import JSONFormatError
from oar_data.ssg import load_json
from oar_data.types import Environment, SemSegObject


def parse_transform(path: Path, item: str, values) -> np.ndarray:
    """16 floats, column-major (``T = reshape(4, 4).T``), translation in metres -> (4, 4) float64."""
    arr = np.asarray(values, dtype=np.float64) if isinstance(values, list) else None
    if arr is None or arr.shape != (16,) or not np.all(np.isfinite(arr)):
        raise JSONFormatError(path, item, "16 finite floats (column-major 4x4 rescan -> reference transform)")
    t = arr.reshape(4, 4).T
    if not np.allclose(t[3], [0, 0, 0, 1], atol=1e-6):
        raise JSONFormatError(path, f"{item} last row {t[3].tolist()}", "[0, 0, 0, 1] (column-major order)")
    return t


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
        rescans = {}
        for j, scan in enumerate(env.get("scans", [])):
            if not isinstance(scan, dict) or "reference" not in scan:
                raise JSONFormatError(path, f"[{k}].scans[{j}]", 'a rescan object with a "reference" key')
            t = scan.get("transform")
            rescans[scan["reference"]] = None if t is None else parse_transform(path, f"[{k}].scans[{j}].transform", t)
        envs.append(Environment(reference=env["reference"], type=str(env.get("type", "")), rescans=rescans))
    return envs


def transforms_by_scan(envs: list[Environment]) -> dict[str, np.ndarray | None]:
    """scan id -> rescan->reference (4, 4); references map to the identity."""
    out: dict[str, np.ndarray | None] = {}
    for env in envs:
        out[env.reference] = np.eye(4)
        out.update(env.rescans)
    return out


def read_semseg(path: str | os.PathLike) -> dict[int, SemSegObject]:
    """``segGroups`` of a semseg.v2.json keyed by objectId."""
    path = Path(path)
    data = load_json(path)
    groups = data.get("segGroups") if isinstance(data, dict) else None
    if not isinstance(groups, list):
        raise JSONFormatError(path, "top level", 'an object with a "segGroups" list')
    out = {}
    for k, g in enumerate(groups):
        try:
            obb = g["obb"]
            axes = np.asarray(obb["normalizedAxes"], dtype=np.float64).reshape(3, 3).T
            obj = SemSegObject(id=int(g.get("objectId", g["id"])), label=str(g["label"]),
                               centroid=tuple(float(v) for v in obb["centroid"]),
                               axes_lengths=tuple(float(v) for v in obb["axesLengths"]), axes=axes)
        except (KeyError, TypeError, ValueError):
            raise JSONFormatError(path, f"segGroups[{k}]",
                                  "id/objectId, label and obb {centroid, axesLengths, normalizedAxes (9 floats)}") from None
        out[obj.id] = obj
    return out
