"""`oar predict`: the observer-centric scene graph of one scan (a 3RScan folder or any mesh with instances), as an
observer at any pose sees it.

The observer's pose becomes the frame θ = 90° − ψ (pipelines/observer.py, docs/observer.md). Every object of the
scan (or those of ``objects``) is sampled exactly as `oar preprocess` samples it (oar_data.convert.
sample_scan_objects: same function, same seed rule), rotated into frame θ, and the model predicts every ordered
pair: on the whole graph at once (``context="whole"``, the default, chosen by the measurement in
docs/observer.md) or on overlapping neighbourhoods of the training size merged per pair (``"subgraphs"``).

Writes into ``out``: graph.json (the 3DSSG layout of `oar export-graphs`, with scores, given classes and the
observer), graph.h5 (the export's dense layout), view.png with ``pictures``. Nothing is written before every input
has been checked; the files are written under temporary names and renamed together at the end.
"""
from __future__ import annotations

import json
import os
import re
import time
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from oar_data.atomic import atomic_path, dumps, names_full_disk
from oar_data.descriptors import all_pairs, pair_descriptors
from oar_data.errors import (
    JSONFormatError,
    MissingFileError,
    NonFiniteError,
    OARDataError,
    UnknownObjectError,
)
from oar_data.folders import owned_folder
from oar_data.frames import rotate_points
from oar_data.ids import is_scan_id
from oar_data.layout import ALIGNED, SEMSEG, UNALIGNED
from oar_data.ssg import INT32_MAX
from oar_data.vocab import N_PREDICATES
from pipelines.checkpoint import check_finite_outputs
from pipelines.observer import Observer, from_heading, from_look_at, from_pose, from_yaw

CONTEXTS = ("whole", "subgraphs")
DEVICES = ("auto", "cpu", "cuda")
RSCAN_JSON = "3RScan.json"
DEFAULT_YAW = 90.0  # no pose given: the reference frame's implied observer (θ = 0)
SUBGRAPH_SIZE = 9   # objects per neighbourhood with context "subgraphs": the 3DSSG sub-graphs' maximum
SUBGRAPH_BATCH = 64


class InstanceError(OARDataError):
    """Per-vertex instance ids missing, unreadable, of the wrong length, or naming no object."""


class MeshError(OARDataError):
    """A mesh or point cloud file that trimesh cannot read, or one without vertices."""


class UnknownClassError(JSONFormatError):
    """A --labels entry names a class that is not one of the checkpoint's classes."""


def _ids(value) -> tuple[int, ...] | None:
    """--objects "all" -> None; "3,1,2" or (3, 1, 2) -> (3, 1, 2): distinct integers >= 1, in the order given."""
    if value is None or (isinstance(value, str) and value.strip() == "all"):
        return None
    parts = [p.strip() for p in value.split(",")] if isinstance(value, str) else list(value)
    try:
        ids = tuple(int(p) for p in parts if str(p) != "")
    except (TypeError, ValueError):
        raise ValueError(f"--objects: got {value!r}, expected 'all' or comma-separated object ids") from None
    if len(ids) < 2 or len(set(ids)) != len(ids) or min(ids) < 1:
        raise ValueError(f"--objects: got {value!r}, expected 'all' or at least 2 distinct object ids >= 1")
    return ids


@dataclass(frozen=True)
class PredictConfig:
    """One of ``yaw`` / ``heading`` / ``look_at`` (with ``observer``) / ``pose`` gives the heading (none: yaw 90°,
    the reference frame); ``observer`` alone with ``yaw`` or ``heading`` only places the observer in the picture.
    Vectors may be the CLI's comma-separated text. ``points`` None: the checkpoint's n_points."""

    checkpoint: str
    scan: str
    out: str
    yaw: float | None = None
    heading: tuple | str | None = None
    observer: tuple | str | None = None
    look_at: tuple | str | None = None
    pose: str | None = None
    rscan_json: str | None = None
    instances: str | None = None
    labels: str | None = None
    objects: tuple | str | None = None
    threshold: float = 0.5
    points: int | None = None
    seed: int = 0
    pictures: bool = False
    device: str = "auto"
    context: str = "whole"
    threads: int = 0
    max_arrows: int = 12
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", _ids(self.objects))
        given = [n for n in ("yaw", "heading", "look_at", "pose") if getattr(self, n) is not None]
        if len(given) > 1:
            raise ValueError(f"--{' / --'.join(g.replace('_', '-') for g in given)}: expected at most one way "
                             "of giving the observer's heading")
        if self.look_at is not None and self.observer is None:
            raise ValueError("--look-at: expected --observer X,Y,Z with it (the heading is look-at minus observer)")
        if self.observer is not None and self.pose is not None:
            raise ValueError("--observer: expected no --observer with --pose (the pose file holds the position)")
        if self.observer is not None and not given:
            raise ValueError("--observer: expected --look-at X,Y,Z (or --yaw / --heading) to give the heading")
        if not 0.0 <= float(self.threshold) < 1.0:
            raise ValueError(f"--threshold: got {self.threshold!r}, expected 0 <= threshold < 1")
        if self.points is not None and (not isinstance(self.points, int) or self.points < 1):
            raise ValueError(f"--points: got {self.points!r}, expected a positive integer")
        for name, low in (("seed", 0), ("threads", 0), ("max_arrows", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ValueError(f"PredictConfig.{name}: got {v!r}, expected an integer >= {low}")
        if self.device not in DEVICES:
            raise ValueError(f"--device: got {self.device!r}, expected one of {DEVICES}")
        if self.context not in CONTEXTS:
            raise ValueError(f"--context: got {self.context!r}, expected one of {CONTEXTS}")


# ----------------------------------------------------------------------------------------------- the scan
@dataclass(frozen=True)
class MeshScan:
    """A mesh or point cloud with per-vertex instances: vertices (N, 3) float32, faces (M, 3) int64 (M may be 0),
    object_ids (N,) int64 (<= 0: no object). What sample_scan_objects reads of a PlyScan."""

    path: str
    vertices: np.ndarray
    faces: np.ndarray
    object_ids: np.ndarray


@dataclass(frozen=True)
class ScanSource:
    """Where the scan comes from, resolved before anything heavy is read.

    kind "3rscan" (a scan folder) or "mesh" (a file); scan_id keys the seed rule and names the graph;
    to_reference: the scan's rescan -> reference (4, 4) transform from 3RScan.json (identity for a reference
    scan), None when no 3RScan.json lists it; rscan_json: the file it came from."""

    kind: str
    path: Path
    scan_id: str
    rscan_json: Path | None = None
    transforms: dict = field(default_factory=dict)

    @property
    def to_reference(self) -> np.ndarray | None:
        return self.transforms.get(self.scan_id)


def mesh_scan_id(path: Path) -> str:
    """The scan name of a mesh file: its stem, with characters outside a scan id's alphabet replaced by '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem)[:128] or "scan"
    return name if is_scan_id(name) else ("s" + name)[:128]


def resolve_source(cfg: PredictConfig) -> ScanSource:
    """The scan folder or file, its id and its 3RScan.json transforms (--rscan-json, else the 3RScan.json beside
    a scan folder when there is one)."""
    from oar_data.ids import check_scan_id
    from oar_data.rscan import read_3rscan_json, transforms_by_scan

    path = Path(cfg.scan)
    if not path.exists():
        raise MissingFileError(path, "--scan", "a 3RScan scan folder or a mesh / point cloud file")
    if path.is_dir():
        path = path.resolve()
        if cfg.instances is not None:
            raise ValueError(f"--instances: expected none for a 3RScan scan folder ({path}): its PLY holds objectId")
        kind, scan_id = "3rscan", check_scan_id(path, "scan folder name", path.name)
        default_json = path.parent / RSCAN_JSON
    else:
        kind, scan_id, default_json = "mesh", mesh_scan_id(path), None
    rscan_json = Path(cfg.rscan_json) if cfg.rscan_json else (default_json if default_json and
                                                               default_json.is_file() else None)
    transforms = transforms_by_scan(read_3rscan_json(rscan_json)) if rscan_json else {}
    return ScanSource(kind, path, scan_id, rscan_json, transforms)


def _header_has_object_id(path: Path) -> bool:
    """A PLY whose header declares the 3RScan ``objectId`` vertex property."""
    with open(path, "rb") as f:
        head = f.read(4096)
    return head.startswith(b"ply") and b"end_header" in head and b" objectId" in head.split(b"end_header")[0]


def load_geometry(src: ScanSource, instances: str | None):
    """The scan's labelled vertices in the reference frame: a PlyScan (3RScan) or a MeshScan."""
    from oar_data.scan import check_rigid, load_scan

    if src.kind == "3rscan":
        if not (src.path / ALIGNED).is_file() and (src.path / UNALIGNED).is_file():
            meta = src.rscan_json or src.path.parent / RSCAN_JSON
            if src.to_reference is None:
                raise MissingFileError(meta, f"scan {src.scan_id} transform",
                                       f"an entry with a transform for a scan that has only {UNALIGNED} "
                                       "(give the 3RScan.json with --rscan-json)")
            check_rigid(meta, src.scan_id, src.to_reference)
        return load_scan(src.path.parent, src.scan_id, {src.scan_id: src.to_reference})
    if src.path.suffix.lower() == ".ply" and _header_has_object_id(src.path):
        from oar_data.ply import read_ply

        ply = read_ply(src.path)
        if instances is None:
            return ply
        return MeshScan(str(src.path), ply.vertices, ply.faces, read_instances(instances, src.path, len(ply.vertices)))
    vertices, faces = read_mesh(src.path)
    if instances is None:
        raise InstanceError(src.path, "per-vertex instance ids",
                            "--instances FILE (one instance id per vertex, .npy or text) for a mesh without the "
                            "3RScan objectId property")
    return MeshScan(str(src.path), vertices, faces, read_instances(instances, src.path, len(vertices)))


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Any mesh or point cloud trimesh reads -> vertices (N, 3) float32 in its file order (process=False, so
    vertices are neither merged nor reordered), faces (M, 3) int64 (M = 0 for a point cloud)."""
    import trimesh

    try:
        geom = trimesh.load(path, process=False, maintain_order=True)
    except Exception as e:  # trimesh raises many kinds for a file it cannot read
        raise MeshError(path, f"unreadable ({type(e).__name__}: {str(e)[:100]})",
                            "a mesh or point cloud trimesh reads (PLY, OBJ, GLB, OFF, STL, ...)") from None
    if isinstance(geom, trimesh.Scene):
        geom = geom.to_geometry() if geom.geometry else None
    vertices = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))), dtype=np.float32)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        what = "no geometry" if geom is None else f"a {type(geom).__name__} without vertices"
        raise MeshError(path, what, "a mesh or point cloud with vertices")
    if not np.all(np.isfinite(vertices)):
        raise NonFiniteError(path, f"vertex {int(np.flatnonzero(~np.isfinite(vertices).all(1))[0])}",
                             "finite coordinates")
    faces = np.asarray(getattr(geom, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def read_instances(path: str | os.PathLike, mesh: Path, n_vertices: int) -> np.ndarray:
    """--instances: one integer id per vertex (.npy of integers, or text: whitespace-separated) -> (N,) int64.

    Ids <= 0 mark vertices of no object (3RScan writes 0)."""
    path = Path(path)
    what = f"one integer instance id per vertex of {mesh} ({n_vertices} vertices), .npy or text"
    if not path.is_file():
        raise MissingFileError(path, "--instances", what)
    if path.suffix.lower() == ".npy":
        try:
            ids = np.load(path, allow_pickle=False)
        except Exception as e:
            raise InstanceError(path, f"unreadable .npy ({type(e).__name__})", what) from None
        if ids.dtype == bool or not np.issubdtype(ids.dtype, np.integer):
            raise InstanceError(path, f"dtype {ids.dtype}", what)
    else:
        tokens = path.read_bytes().split()
        try:
            ids = np.array([int(t) for t in tokens], dtype=np.int64)
        except ValueError:
            bad = next(t for t in tokens if not re.fullmatch(rb"[+-]?\d+", t))
            raise InstanceError(path, f"value {bad[:20].decode(errors='replace')!r}", what) from None
        except OverflowError:
            bad = next(t for t in tokens if abs(int(t)) > INT32_MAX)
            raise InstanceError(path, f"value {bad[:20].decode()}... out of range", f"{what}, each at most "
                                f"{INT32_MAX}") from None
    if ids.ndim != 1 or len(ids) != n_vertices:
        raise InstanceError(path, f"{ids.size} ids of shape {ids.shape}", what)
    if len(ids) and int(ids.max()) > INT32_MAX:  # object ids are int32 wherever they are stored
        raise InstanceError(path, f"id {int(ids.max())}", f"{what}, each at most {INT32_MAX}")
    return ids.astype(np.int64)


def read_labels(path: str | os.PathLike, classes: tuple[str, ...]) -> dict[int, str | None]:
    """--labels: a JSON object instance id -> class name (one of ``classes``) or null (unknown: the model's
    prediction is used and marked). A name outside ``classes`` is an UnknownClassError (most likely a typo)."""
    import difflib

    from oar_data.ssg import OBJECT_ID, load_json

    path = Path(path)
    data = load_json(path)
    if not isinstance(data, dict):
        raise JSONFormatError(path, "top level", 'an object {"<instance id>": "<class name>" or null, ...}')
    out: dict[int, str | None] = {}
    for key, name in data.items():
        if not OBJECT_ID.fullmatch(key) or key == "0":
            raise JSONFormatError(path, f"key {key!r}", "an instance id: a decimal integer >= 1")
        if name is not None and not isinstance(name, str):
            raise JSONFormatError(path, f'"{key}" = {name!r:.40}', "a class name string or null")
        if name is not None and name not in classes:
            close = difflib.get_close_matches(name, classes, n=1)
            hint = f" (closest: {close[0]!r})" if close else ""
            raise UnknownClassError(path, f'"{key}" = {name!r}', f"one of the checkpoint's {len(classes)} classes "
                                    f"(classes.txt){hint}, or null for a class the model should predict")
        out[int(key)] = name
    return out


def given_labels(src: ScanSource, cfg: PredictConfig, classes: tuple[str, ...]) -> dict[int, str | None]:
    """instance id -> the given class name (None: unknown). --labels if given; else the semseg.v2.json of a
    3RScan folder, or beside a 3RScan labels PLY file read with its own objectId (raw labels: those outside
    ``classes`` are unknown); else none (every class predicted)."""
    from oar_data.rscan import read_semseg

    if cfg.labels is not None:
        return read_labels(cfg.labels, classes)
    semseg = (src.path if src.kind == "3rscan" else src.path.parent) / SEMSEG
    if src.kind == "3rscan":
        if not semseg.is_file():
            raise MissingFileError(semseg, "instance labels", f"{SEMSEG} in the scan folder, or --labels FILE")
    elif not (cfg.instances is None and semseg.is_file() and src.path.suffix.lower() == ".ply"
              and _header_has_object_id(src.path)):
        return {}
    return {i: g.label for i, g in read_semseg(semseg).items()}


def choose_objects(scan, wanted: tuple[int, ...] | None) -> list[int]:
    """The object ids to predict: ``wanted`` in its order (each must have vertices), else every id >= 1 with
    vertices, ascending."""
    present = [int(i) for i in np.unique(np.asarray(scan.object_ids)) if i >= 1]
    if wanted is None:
        if len(present) < 2:
            raise InstanceError(scan.path, f"{len(present)} object(s) with vertices", "at least 2 objects (instance "
                                "ids >= 1) to relate")
        return present
    have = set(present)
    missing = [i for i in wanted if i not in have]
    if missing:
        shown = ", ".join(map(str, present[:20])) + (", ..." if len(present) > 20 else "")
        raise UnknownObjectError(scan.path, f"--objects {', '.join(map(str, missing))}",
                                 f"object ids with vertices in the scan: {shown}")
    return list(wanted)


# ----------------------------------------------------------------------------------------------- the observer
def make_observer(cfg: PredictConfig, src: ScanSource) -> Observer:
    """The observer of whichever pose option was given; a pose file of a rescan is moved into the reference frame
    with its 3RScan.json transform."""
    if cfg.pose is not None:
        if src.scan_id in src.transforms and src.to_reference is None:
            raise MissingFileError(src.rscan_json, f"rescan {src.scan_id} transform",
                                   "a transform to move the pose of this rescan into its reference scan's frame")
        t = src.to_reference
        if t is not None and np.allclose(t, np.eye(4)):
            t = None  # a reference scan: nothing to move
        return from_pose(cfg.pose, t, src.scan_id, None if t is None else str(src.rscan_json))
    if cfg.look_at is not None:
        return from_look_at(cfg.observer, cfg.look_at)
    if cfg.heading is not None:
        return from_heading(cfg.heading, cfg.observer)
    if cfg.yaw is None:
        return replace(from_yaw(DEFAULT_YAW), source="default (no pose given: the reference frame)")
    return from_yaw(cfg.yaw, cfg.observer)


# ----------------------------------------------------------------------------------------------- prediction
def frame_item(points0: np.ndarray, theta: float) -> dict:
    """points0: (K, P, 3) reference-frame points -> a model item in frame θ: all ordered pairs, their descriptors
    (the export's ``pair_descriptors`` of the rotated points), zero labels."""
    points = rotate_points(points0, theta)
    edges = all_pairs(len(points))
    d = pair_descriptors(points, edges)
    return {"points": points, "edges": edges, "d_ind": d["d_ind"], "d_dep": d["d_dep"], "d_uni": d["d_uni"],
            "obj_labels": np.zeros(len(points), np.int64),
            "rel_labels": np.zeros((len(edges), N_PREDICATES), np.float32)}


def forward_items(model, items: list[dict]) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(obj_probs (K_i, C) softmax, rel_probs (E_i, R) sigmoid)] for items predicted together in one batch."""
    import torch

    from oar_data.stream import collate

    with torch.no_grad():
        out = model(collate(items))
    obj = torch.softmax(out["obj_logits"], -1).cpu().numpy()
    rel = torch.sigmoid(out["rel_logits"]).cpu().numpy()
    res, k, e = [], 0, 0
    for it in items:
        nk, ne = len(it["points"]), len(it["edges"])
        res.append((obj[k:k + nk], rel[e:e + ne]))
        k, e = k + nk, e + ne
    return res


def predict_whole(model, points0: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All K objects in one graph: (obj_probs (K, C), rel_probs (K (K - 1), R), edges (K (K - 1), 2))."""
    item = frame_item(points0, theta)
    obj, rel = forward_items(model, [item])[0]
    return obj, rel, item["edges"]


def point_gaps(points0: np.ndarray) -> np.ndarray:
    """points0: (K, P, 3) -> (K, K) float64 smallest distance between the two objects' sampled points (0 on the
    diagonal); rotation-invariant, and small for what touches (the floor, a wall something hangs on)."""
    k, p = points0.shape[:2]
    flat = points0.reshape(-1, 3).astype(np.float64)
    sq = (flat**2).sum(1)
    gaps = np.zeros((k, k))
    for i in range(k):  # |a - b|² = |a|² + |b|² - 2 a·b: one (P, K P) matmul per object
        a = flat[i * p:(i + 1) * p]
        d2 = sq[i * p:(i + 1) * p, None] + sq[None] - 2.0 * a @ flat.T
        gaps[i] = np.sqrt(np.maximum(d2.min(axis=0).reshape(k, p).min(axis=1), 0.0))
    gaps = np.minimum(gaps, gaps.T)  # symmetric despite rounding
    np.fill_diagonal(gaps, 0.0)
    return gaps


def neighbourhoods(points0: np.ndarray, size: int = SUBGRAPH_SIZE) -> list[np.ndarray]:
    """Overlapping sub-graphs of the training size: each object with its ``size - 1`` nearest (point gap, ties by
    index), as ascending index arrays, duplicates removed, in seed order."""
    gaps = point_gaps(points0)
    k, seen, out = len(points0), set(), []
    for i in range(k):
        others = [j for j in np.lexsort((np.arange(k), gaps[i])).tolist() if j != i]
        members = tuple(sorted([i] + others[:size - 1]))
        if members not in seen:
            seen.add(members)
            out.append(np.array(members))
    return out


def predict_subgraphs(model, points0: np.ndarray, theta: float,
                      size: int = SUBGRAPH_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Neighbourhoods predicted separately and merged: a pair's (an object's) probabilities are the mean over the
    neighbourhoods holding both (it). Pairs in no neighbourhood take the whole-graph prediction.
    Returns (obj_probs (K, C), rel_probs (E, R), edges (E, 2) all pairs, covered (E,) bool)."""
    k = len(points0)
    groups = neighbourhoods(points0, size)
    obj_w, rel_w, rel_sum, obj_sum = np.zeros(k), np.zeros(k * k), None, None
    for start in range(0, len(groups), SUBGRAPH_BATCH):
        chunk = groups[start:start + SUBGRAPH_BATCH]
        outs = forward_items(model, [frame_item(points0[g], theta) for g in chunk])
        for g, (obj, rel) in zip(chunk, outs):
            local = all_pairs(len(g))
            flat = g[local[:, 0]] * k + g[local[:, 1]]
            if rel_sum is None:
                rel_sum, obj_sum = np.zeros((k * k, rel.shape[1])), np.zeros((k, obj.shape[1]))
            np.add.at(rel_sum, flat, rel)
            np.add.at(obj_sum, g, obj)
            rel_w[flat] += 1
            obj_w[g] += 1
    edges = all_pairs(k)
    flat = edges[:, 0] * k + edges[:, 1]
    covered = rel_w[flat] > 0
    rel = np.zeros((len(edges), rel_sum.shape[1]), np.float32)
    rel[covered] = rel_sum[flat[covered]] / rel_w[flat[covered], None]
    if not covered.all():
        _, whole, _ = predict_whole(model, points0, theta)
        rel[~covered] = whole[~covered]
    return (obj_sum / obj_w[:, None]).astype(np.float32), rel, edges, covered


# ----------------------------------------------------------------------------------------------- outputs
def graph_entry(item: dict, given: dict[int, str | None], classes, relationships, cfg: PredictConfig,
                observer: Observer, extra: dict) -> dict:
    """The export's JSON entry (json_entry) plus the given classes, the class used per object (the given one when
    it is one of ``classes``, else the prediction, listed in ``predicted_class_used``) and the observer."""
    from pipelines.export_graphs import json_entry

    entry = json_entry(item, classes, relationships, cfg.threshold)
    ids = [int(i) for i in item["object_ids"]]
    entry["given_objects"] = {str(i): given.get(i) for i in ids}
    used, marked = {}, []
    for i in ids:
        name = given.get(i)
        if name in classes:
            used[str(i)] = name
        else:
            used[str(i)] = entry["objects"][str(i)]
            marked.append(str(i))
    entry.update(object_classes=used, predicted_class_used=marked, observer=observer.to_json(), **extra)
    return entry


def write_h5(tmp: Path, item: dict, ck: dict, cfg: PredictConfig, observer: Observer, src: ScanSource) -> None:
    """graph.h5 in the export's dense layout: /<θ>/<scan>_0/ holds the arrays; gt_obj is the given class (-1
    where unknown), gt_rel all zeros (a user's scan has no ground-truth relationships)."""
    import h5py

    from pipelines.export_graphs import FORMAT_VERSION, frame_tag, write_h5_item

    with h5py.File(tmp, "w", track_order=True) as f:
        f.attrs.update({"format_version": FORMAT_VERSION, "classes": list(ck["classes"]),
                        "relationships": list(ck["relationships"]), "set": "predict",
                        "threshold": float(cfg.threshold), "frames": [frame_tag(observer.theta)],
                        "checkpoint": str(cfg.checkpoint), "scan": str(src.path),
                        "model_cfg": dumps(ck.get("model_cfg", {})), "observer": dumps(observer.to_json()),
                        "context": cfg.context})
        group = f.create_group(frame_tag(observer.theta), track_order=True)
        group.attrs["theta"] = float(observer.theta)
        write_h5_item(group, item, 0)
        group[f"{item['scan']}_0"].attrs["gt_rel"] = "none: no ground truth (all zeros)"


def _check_out(out: Path, names: list[str]) -> dict[str, Path]:
    """The final paths; each must resolve inside ``out`` (a symlink could lead elsewhere)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: --out is a file: expected a folder (made if missing)")
    paths = {n: out / n for n in names}
    root = out.resolve()
    for p in paths.values():
        if not p.resolve().is_relative_to(root):
            raise ValueError(f"{p}: resolves to {p.resolve()}: expected a path inside --out {out}")
        if p.is_dir():
            raise ValueError(f"{p}: is a folder: expected a file name free for the output")
    return paths


class _Stages:
    """A progress bar over the stages of one prediction, timing each: ``timing[name]`` in seconds."""

    NAMES = ("read", "sample", "predict", "write")

    def __init__(self, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=len(self.NAMES), desc="predict", unit="stage", disable=not enabled)
        self.timing: dict[str, float] = {}
        self._t = time.perf_counter()

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.timing[name], self._t = now - self._t, now
        following = self.NAMES.index(name) + 1
        self.bar.set_postfix_str(self.NAMES[following] if following < len(self.NAMES) else "done")
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def run(cfg: PredictConfig) -> dict:
    """Predict the scan's graph in the observer's frame and write it. Returns {"json", "h5", "picture" (or None),
    "yaw", "theta", "n_objects", "n_relationships", "device", "timing" (seconds: setup, read, sample, predict,
    write, total)}."""
    from oar_data.convert import sample_scan_objects
    from pipelines.checkpoint import load_model
    from pipelines.threads import set_threads

    t0 = time.perf_counter()
    src = resolve_source(cfg)
    observer = make_observer(cfg, src)  # a bad pose fails before the checkpoint or the mesh is read
    paths = _check_out(Path(cfg.out), ["graph.json", "graph.h5"] + (["view.png"] if cfg.pictures else []))
    if cfg.threads:
        set_threads(cfg.threads)
    model, ck = load_model(cfg.checkpoint)
    classes, relationships = tuple(ck["classes"]), tuple(ck["relationships"])
    n_points = int(ck["model_cfg"].get("n_points", 128))
    if cfg.points is not None and cfg.points != n_points:
        raise ValueError(f"--points {cfg.points}: expected the checkpoint's n_points {n_points} ({cfg.checkpoint})")
    from pipelines.device import resolve_device

    device = resolve_device(cfg.device)
    model.to(device)
    given = given_labels(src, cfg, classes)
    setup = time.perf_counter() - t0
    stages = _Stages(cfg.progress)
    try:
        scan = load_geometry(src, cfg.instances)
        ids = choose_objects(scan, cfg.objects)
        if cfg.labels is not None:
            have = set(np.unique(scan.object_ids).tolist())
            unknown = [i for i in given if i not in have]
            if unknown:
                raise UnknownObjectError(cfg.labels, f"instance ids {unknown[:10]}",
                                         f"ids of objects with vertices in {scan.path}")
        stages.done("read")
        pts = sample_scan_objects(scan, src.scan_id, ids, n_points, cfg.seed)
        points0 = np.stack([pts[i] for i in ids])
        stages.done("sample")
        extra = {"context": cfg.context, "points": n_points, "seed": cfg.seed, "checkpoint": str(cfg.checkpoint)}
        if cfg.context == "whole":
            obj, rel, edges = predict_whole(model, points0, observer.theta)
        else:
            obj, rel, edges, covered = predict_subgraphs(model, points0, observer.theta)
            extra["pairs_in_no_subgraph"] = int((~covered).sum())
        stages.done("predict")
        item = {"obj_probs": obj, "rel_probs": rel, "edges": edges, "object_ids": np.array(ids, np.int64),
                "gt_obj": np.array([classes.index(given[i]) if given.get(i) in classes else -1 for i in ids]),
                "gt_rel": np.zeros(rel.shape, np.uint8), "scan": src.scan_id, "sg_number": 0, "split": "predict",
                "theta": observer.theta, "cardinal": float(observer.theta) % 90 == 0,
                "points": rotate_points(points0, observer.theta)}
        entry = graph_entry(item, given, classes, relationships, cfg, observer, extra)
        written = write_outputs(cfg, paths, entry, item, ck, observer, src, relationships)
        stages.done("write")
    finally:
        stages.close()
    timing = {"setup": setup, **stages.timing, "total": time.perf_counter() - t0}
    return {**written, "yaw": observer.yaw, "theta": observer.theta, "n_objects": len(ids),
            "n_relationships": len(entry["relationships"]), "device": device, "timing": timing}


def write_outputs(cfg: PredictConfig, paths: dict[str, Path], entry: dict, item: dict, ck: dict,
                  observer: Observer, src: ScanSource, relationships) -> dict:
    """graph.json, graph.h5 (and view.png) at their temporary names, renamed together when all are complete."""
    check_finite_outputs(item, cfg.checkpoint, f"scan {src.scan_id}")
    with owned_folder(cfg.out, "oar predict"), ExitStack() as stack:
        tmp = {n: stack.enter_context(atomic_path(p)) for n, p in paths.items()}
        with names_full_disk(paths["graph.json"]), open(tmp["graph.json"], "w", encoding="utf-8") as f:
            json.dump({"scans": [entry]}, f, allow_nan=False)  # strict JSON
        with names_full_disk(paths["graph.h5"]):
            write_h5(tmp["graph.h5"], item, ck, cfg, observer, src)
        if "view.png" in tmp:
            with names_full_disk(paths["view.png"]):
                draw_view(item, entry, tuple(ck["classes"]), relationships[1:], observer, cfg, tmp["view.png"])
    return {"json": str(paths["graph.json"]), "h5": str(paths["graph.h5"]),
            "picture": str(paths["view.png"]) if "view.png" in paths else None}


# ----------------------------------------------------------------------------------------------- the picture
def observer_in_frame(observer: Observer, points: np.ndarray) -> np.ndarray:
    """(2,) the observer's floor position in frame θ: its own when known, else just behind the scene (the
    observer looks along +y in frame θ), centred on it."""
    if observer.position is not None:
        return rotate_points(np.asarray([observer.position], np.float64), observer.theta)[0, :2]
    xy = points[..., :2].reshape(-1, 2)
    lo, hi = xy.min(0), xy.max(0)
    span = float((hi - lo).max()) or 1.0
    return np.array([(lo[0] + hi[0]) / 2, lo[1] - 0.12 * span])


def _object_labels(item: dict, entry: dict, classes) -> list[tuple[str, bool]]:
    """Per object: the class used and id; '*' where the model's class stands in for an unknown one; in red with
    the prediction beneath where it differs from a given class."""
    out = []
    for i in item["object_ids"]:
        key = str(int(i))
        pred, used = entry["objects"][key], entry["object_classes"][key]
        if key in entry["predicted_class_used"]:
            out.append((f"{pred}* [{key}]", False))
        elif pred != used:
            out.append((f"{used} [{key}]\npredicted: {pred}", True))
        else:
            out.append((f"{used} [{key}]", False))
    return out


def draw_view(item: dict, entry: dict, classes, predicates, observer: Observer, cfg: PredictConfig,
              path: Path) -> None:
    """A top view in the observer's frame θ (forward = up, right = right): objects as in the export's pictures,
    the observer at its position and heading, the best-scored predicted relations as the export draws them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import colormaps

    from pipelines.graph_pictures import COLOURS, convex_hull, cross2, plan_arrows, spread_labels

    points = np.asarray(item["points"])
    arrows, left_out = plan_arrows(item, predicates, cfg.threshold, cfg.max_arrows, show_missed=False)
    fig, ax = plt.subplots(figsize=(10, 8))
    cmap = colormaps["tab10"]
    hulls = [convex_hull(p[:, :2]) for p in points]
    area = [0.5 * abs(cross2(h, np.roll(h, -1, axis=0)).sum()) if len(h) > 2 else 0.0 for h in hulls]
    for rank, k in enumerate(np.argsort(area)[::-1]):  # large objects (floors) first so small ones stay visible
        colour = cmap(int(k) % 10)
        if len(hulls[k]) > 2:
            ax.fill(*hulls[k].T, color=colour, alpha=0.1, lw=0.7, ec=colour, zorder=1 + rank * 0.01)
        ax.scatter(*points[k, :, :2].T, s=1.5, color=colour, alpha=0.35, lw=0, zorder=2)
    centroids = points[:, :, :2].mean(axis=1)
    me = observer_in_frame(observer, points)
    allxy = np.vstack([points[:, :, :2].reshape(-1, 2), me[None]])
    span = float(np.ptp(allxy, axis=0).max()) or 1.0
    labels = _object_labels(item, entry, classes)
    anchors = spread_labels(centroids, [t.count("\n") + 1 for t, _ in labels], span)
    for (text, wrong), (x, y) in zip(labels, anchors):
        ax.text(x, y, text, ha="center", va="center", fontsize=6.5, zorder=6, color="#c00000" if wrong else "black",
                bbox=dict(boxstyle="round,pad=0.15", fc="white", alpha=0.75, lw=0))
    seen: dict[tuple[int, int], int] = {}
    for a in arrows:  # no ground truth here: every predicted arrow solid (the export's `wrong` is meaningless)
        n = seen[(a.subject, a.object)] = seen.get((a.subject, a.object), -1) + 1
        p0, p1 = centroids[a.subject], centroids[a.object]
        ax.annotate("", xy=p1, xytext=p0, zorder=4, arrowprops=dict(
            arrowstyle="-|>", color=COLOURS[a.kind], lw=1.3, alpha=0.9, shrinkA=12, shrinkB=12,
            connectionstyle=f"arc3,rad={0.12 + 0.14 * n}"))
        d, rad = p1 - p0, 0.12 + 0.14 * n
        mid = (p0 + p1) / 2 + 0.5 * rad * np.array([d[1], -d[0]])
        ax.text(*mid, ", ".join(a.names[:3]) + (f" +{len(a.names) - 3}" if len(a.names) > 3 else ""), fontsize=6,
                ha="center", va="center", color=COLOURS[a.kind], zorder=5,
                bbox=dict(boxstyle="round,pad=0.1", fc="white", alpha=0.6, lw=0))
    ax.annotate("", xy=me + [0, 0.08 * span], xytext=me, zorder=7,
                arrowprops=dict(arrowstyle="-|>,head_width=0.5,head_length=0.8", color="black", lw=2.5))
    ax.plot(*me, marker="o", ms=9, color="black", zorder=7)
    ax.text(me[0], me[1] - 0.03 * span, f"observer (yaw {observer.yaw:g}°)", ha="center", va="top", fontsize=8,
            zorder=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x in frame θ (m): the observer's right")
    ax.set_ylabel("y in frame θ (m): the observer's forward")
    ax.set_title(f"{item['scan']}: as seen by the observer, frame θ = {observer.theta:g}° ({len(points)} objects)",
                 fontsize=9)
    fig.text(0.01, 0.01, f"p > {cfg.threshold}; blue: directional, orange: observer-independent; * class predicted "
             f"(label unknown); red: prediction differs from the given class. Not drawn: {left_out['skipped']} "
             f"'close by', {left_out['beyond_top']} beyond the top {cfg.max_arrows}", fontsize=6.5, color="#555555")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=0.95)
    try:
        fig.savefig(path, dpi=100, format="png")
    finally:
        plt.close(fig)
