"""`oar predict`: the observer-centric scene graph of one scan (a 3RScan folder or any mesh with instances), as an
observer at any pose sees it.

The pose becomes the frame θ = 90° − ψ (pipelines/inputs/observer.py, docs/observer.md); the scan is read and
sampled as `oar preprocess` samples it (pipelines/inputs/scan_input.py), rotated into frame θ, and every ordered pair
predicted: on the whole graph (``context="whole"``, the default, docs/observer.md) or on overlapping neighbourhoods
of the training size merged per pair (``"subgraphs"``). Writes into ``out`` graph.json (export-graphs' layout, with
scores, given classes and the observer), graph.h5 and view.png with ``pictures``, one graph per yaw; nothing before
every input is checked, every file under a temporary name, all renamed together at the end.
"""
from __future__ import annotations

import json
import time
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from oar_data.atomic import atomic_path, dumps, names_full_disk
from oar_data.descriptors import all_pairs, pair_descriptors
from oar_data.errors import MissingFileError
from oar_data.folders import owned_folder
from oar_data.frames import rotate_points
from oar_data.layout import GRAPH_H5, GRAPH_JSON, VIEW_PNG, view_png
from oar_data.registry import CONTEXTS, DEVICES
from oar_data.vocab import N_PREDICATES
from pipelines.graphs.graph_format import (
    POINTS,
    SCAN_COLORS,
    SCAN_INSTANCES,
    SCAN_VERTICES,
    SCAN_VERTICES_MAX,
    file_attrs,
    frame_tag,
    json_entry,
    open_memory_h5,
    save_memory_h5,
    write_h5_item,
)
from pipelines.graphs.graph_pictures import draw_view
from pipelines.inputs.observer import Observer, from_heading, from_look_at, from_pose, from_yaw
from pipelines.inputs.scan_input import ScanRequest, ScanSource, read_scan, resolve_source, sample_points
from pipelines.training.checkpoint import check_finite_outputs

DEFAULT_YAW = 90.0  # no pose given: the reference frame's implied observer (θ = 0)
SUBGRAPH_SIZE = 9   # objects per neighbourhood with context "subgraphs": the 3DSSG sub-graphs' maximum
SUBGRAPH_BATCH = 64
# The most ordered pairs one scan may make oar predict: about 12 KB per pair in one forward of the default model, so
# 4,000 objects (16 M pairs) would need ~190 GB; 250,000 pairs (about 500 objects, ~3 GB) is far above a real room's.
# With --context subgraphs one forward is bounded (CONTEXT_OBJECTS), yet every pair is still held and written.
MAX_PAIRS = 250_000
# --context subgraphs: the most objects in one forward for the pairs in no neighbourhood, so that its memory stays
# bounded whatever the scan (200 objects: 39,800 pairs, 455 MB measured, against ~3 GB for MAX_PAIRS at once). A
# scan of at most this many objects is one graph, the whole one (every 3RScan or ScanNet room, 20-80 objects).
CONTEXT_OBJECTS = 200


def _object_ids(value) -> tuple[int, ...] | None:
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


def _yaws(value) -> tuple[float, ...] | None:
    """--yaw 30 or "0,45,90" or (0, 45) -> (30.0,) / (0.0, 45.0, 90.0): finite, distinct, within ±360°."""
    if value is None:
        return None
    parts = [p.strip() for p in value.split(",")] if isinstance(value, str) else (
        list(value) if isinstance(value, (tuple, list)) else [value])
    try:
        yaws = tuple(float(p) for p in parts if str(p) != "")
    except (TypeError, ValueError):
        raise ValueError(f"--yaw: got {value!r}, expected degrees such as 30 or 0,45,90") from None
    if not yaws or len(set(yaws)) != len(yaws) or not all(np.isfinite(yaws)) or max(map(abs, yaws)) > 360:
        raise ValueError(f"--yaw: got {value!r}, expected one or more distinct finite angles in [-360, 360]")
    return yaws


@dataclass(frozen=True)
class PredictConfig:
    """One of ``yaw`` / ``heading`` / ``look_at`` (with ``observer``) / ``pose`` gives the heading (none: yaw 90°,
    the reference frame); ``observer`` alone with ``yaw`` or ``heading`` only places the observer in the picture.
    ``yaw`` may hold several yaws (a graph per yaw). Vectors may be the CLI's comma-separated text. ``points``
    None: the checkpoint's n_points. ``frame_average``: each frame's predictions averaged over its four cardinal
    turns (exactly C4-equivariant for any checkpoint; graph.json says so). ``scan``: one scan, or several (a
    tuple, or a folder of scan folders): pipelines/predict_batch.py predicts each into ``out/<scan id>/``."""

    checkpoint: str
    scan: str | tuple
    out: str
    yaw: float | tuple | str | None = None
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
    frame_average: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.scan, (tuple, list)):
            if not self.scan:
                raise ValueError("--scan: expected at least one scan")
            object.__setattr__(self, "scan", self.scan[0] if len(self.scan) == 1 else tuple(map(str, self.scan)))
        object.__setattr__(self, "objects", _object_ids(self.objects))
        object.__setattr__(self, "yaw", _yaws(self.yaw))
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

    @property
    def request(self) -> ScanRequest:
        """The options that name the scan's files and objects (what pipelines.inputs.scan_input reads)."""
        return ScanRequest(self.scan, self.rscan_json, self.instances, self.labels, self.objects)


# ----------------------------------------------------------------------------------------------- the observer
def make_observers(cfg: PredictConfig, src: ScanSource) -> list[Observer]:
    """The observers of whichever pose option was given (one per --yaw, else one), each in a frame of its own."""
    observers = [from_yaw(y, cfg.observer) for y in cfg.yaw] if cfg.yaw else [make_observer(cfg, src)]
    tags = [frame_tag(o.theta) for o in observers]
    if len(set(tags)) != len(tags):
        raise ValueError(f"--yaw: got {', '.join(f'{y:g}' for y in cfg.yaw)}, expected yaws of distinct frames "
                         f"(frames θ = 90° − ψ: {', '.join(tags)})")
    return observers


def make_observer(cfg: PredictConfig, src: ScanSource) -> Observer:
    """The observer of whichever pose option was given (a single --yaw); a pose file of a rescan is moved into the
    reference frame with its 3RScan.json transform."""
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
    return from_yaw(cfg.yaw[0], cfg.observer)


# ----------------------------------------------------------------------------------------------- prediction
def check_pair_count(k: int, where, context: str) -> None:
    """Refuse, before anything is sampled or allocated, a scan whose ``k`` objects make more than MAX_PAIRS ordered
    pairs (ValueError naming ``where``, the scan, and --objects as the way out)."""
    if k * (k - 1) > MAX_PAIRS:
        most = int((1 + (1 + 4 * MAX_PAIRS) ** 0.5) / 2)
        raise ValueError(f"{where}: {k} objects make {k * (k - 1)} ordered pairs; expected at most {MAX_PAIRS} "
                         f"({most} objects: each pair costs about 12 KB in the model): choose the objects with "
                         f"--objects ID,ID,... (--context {context} predicts every pair; --context subgraphs too, the "
                         f"pairs in no neighbourhood in graphs of at most {CONTEXT_OBJECTS} objects)")


def frame_item(points0: np.ndarray, theta: float) -> dict:
    """points0: (K, P, 3) reference-frame points -> a model item in frame θ: all ordered pairs, their descriptors
    (the export's ``pair_descriptors`` of the rotated points), zero labels, and the fields by which
    pipelines.graphs.predict_shards splits a batch's outputs into items (local object ids 0..K-1)."""
    points = rotate_points(points0, theta)
    edges = all_pairs(len(points))
    d = pair_descriptors(points, edges)
    return {"points": points, "edges": edges, "d_ind": d["d_ind"], "d_dep": d["d_dep"], "d_uni": d["d_uni"],
            "obj_labels": np.zeros(len(points), np.int64),
            "rel_labels": np.zeros((len(edges), N_PREDICATES), np.float32),
            "object_ids": np.arange(len(points)), "scan": "", "sg_number": 0, "split": "predict",
            "cardinal": float(theta) % 90 == 0}


def forward_items(model, items: list[dict]) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(obj_probs (K_i, C) softmax, rel_probs (E_i, R) sigmoid)] for items predicted together in one batch: the
    one place `oar predict` runs the model (the network alone: ``predict_frame`` adds a class-pair prior)."""
    import torch

    from oar_data.stream import collate
    from pipelines.graphs.predict_shards import _items

    with torch.no_grad():
        out = model(collate(items))
    return [(it["obj_probs"], it["rel_probs"]) for it in _items(items, out, None, keep_points=False)]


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
    neighbourhoods holding both (it). Pairs in no neighbourhood take their prediction in a bounded graph holding
    both (``predict_uncovered``: the whole graph's for a scan of at most CONTEXT_OBJECTS objects).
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
        predict_uncovered(model, points0, theta, edges, ~covered, rel)
    return (obj_sum / obj_w[:, None]).astype(np.float32), rel, edges, covered


def context_graph_of(k: int, edges: np.ndarray, limit: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The graphs in which predict_uncovered predicts pairs of ``k`` objects, each of at most ``limit`` (>= 2):
    (which graph each of ``edges`` (E, 2) is read from (E,), the graphs as ascending object index arrays).

    At most ``limit`` objects: one graph, all of them (the whole graph). More: the objects in index order are cut
    into blocks of ``limit // 2`` (at least three) and each two blocks make one graph; a pair across two blocks is
    read from theirs, a pair within block b from blocks b, b + 1 (the last block's from the last two). Every pair
    has exactly one graph, which depends only on k (the same in every frame, for --frame-average), and the graphs
    hold about twice the whole graph's pairs in all: bounded memory for at most twice the time."""
    if k <= limit:
        return np.zeros(len(edges), np.int64), [np.arange(k)]
    size = limit // 2
    n_blocks = -(-k // size)
    block = np.arange(k) // size
    lo, hi = np.minimum(block[edges[:, 0]], block[edges[:, 1]]), np.maximum(block[edges[:, 0]], block[edges[:, 1]])
    inside = lo == hi
    last = inside & (lo == n_blocks - 1)
    lo, hi = np.where(last, lo - 1, lo), np.where(inside & ~last, hi + 1, hi)
    key = lo * n_blocks + hi
    keys, which = np.unique(key, return_inverse=True)
    blocks = [np.arange(start, min(start + size, k)) for start in range(0, k, size)]
    graphs = [np.concatenate([blocks[a], blocks[b]]) for a, b in zip(keys // n_blocks, keys % n_blocks)]
    return which.astype(np.int64), graphs


def predict_uncovered(model, points0: np.ndarray, theta: float, edges: np.ndarray, need: np.ndarray,
                      rel: np.ndarray, limit: int | None = None) -> None:
    """Fill ``rel[need]`` (rows of ``edges``, all pairs of the K objects) with each pair's prediction in its graph
    of ``context_graph_of``: one forward per graph, so at most ``limit`` (``limit`` - 1) pairs at a time. A scan of
    at most ``limit`` objects is one forward of the whole graph, the prediction of ``predict_whole``. ``limit``:
    CONTEXT_OBJECTS when None (read at the call, so a test may lower it)."""
    k, limit = len(points0), CONTEXT_OBJECTS if limit is None else limit
    which, graphs = context_graph_of(k, edges, limit)
    for g in np.unique(which[need]).tolist():  # graphs holding no pair to fill are not run
        objects = graphs[g]
        rows = np.flatnonzero(need & (which == g))
        at = np.full(k, -1, np.int64)
        at[objects] = np.arange(len(objects))
        n = len(objects)
        local = all_pairs(n)
        row_of = np.full(n * n, -1, np.int64)
        row_of[local[:, 0] * n + local[:, 1]] = np.arange(len(local))
        _, part = forward_items(model, [frame_item(points0[objects], theta)])[0]
        rel[rows] = part[row_of[at[edges[rows, 0]] * n + at[edges[rows, 1]]]]


def predict_frame(model, points0: np.ndarray, theta: float, context: str,
                  frame_average: tuple[str, ...] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The scan's objects in frame θ with ``context``: (obj_probs, rel_probs, edges, what graph.json adds).
    ``frame_average``: the predicates (the checkpoint's): the average over the four cardinal turns of θ, each
    mapped back by Π (``predict_shards.average_turns``). A model's class-pair prior (ModelConfig.pair_prior) is
    applied once, to the merged and averaged predictions, at the predicted classes, as for shards."""
    from pipelines.graphs.predict_shards import pair_table, with_prior

    obj, rel, edges, extra = _network_frame(model, points0, theta, context, frame_average)
    table = pair_table(model)
    if table is not None:
        rel = with_prior(obj, rel, edges, None, table, given=False)["rel_probs"]
    return obj, rel, edges, extra


def _network_frame(model, points0: np.ndarray, theta: float, context: str,
                   frame_average: tuple[str, ...] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """``predict_frame`` of the network alone."""
    if frame_average is not None:
        from pipelines.graphs.predict_shards import average_turns, turns_of

        turns = [_network_frame(model, points0, t, context, None) for t in turns_of(theta)]
        # Which objects and pairs a turn predicts does not depend on the heading (all pairs; neighbourhoods by
        # distances), so their edges are the same rows.
        if any(not np.array_equal(t[2], turns[0][2]) for t in turns):
            raise AssertionError("predict_frame: the turns of a frame gave different edges")
        obj, rel = average_turns([(o, r) for o, r, _, _ in turns], frame_average)
        return obj, rel, turns[0][2], turns[0][3] | {"frame_average": True}
    if context == "whole":
        return *predict_whole(model, points0, theta), {}
    obj, rel, edges, covered = predict_subgraphs(model, points0, theta)
    return obj, rel, edges, {"pairs_in_no_subgraph": int((~covered).sum())}


# ----------------------------------------------------------------------------------------------- outputs
def graph_entry(item: dict, given: dict[int, str | None], classes, relationships, cfg: PredictConfig,
                observer: Observer, extra: dict) -> dict:
    """The export's JSON entry (json_entry) plus the given classes, the class used per object (the given one when
    it is one of ``classes``, else the prediction, listed in ``predicted_class_used``) and the observer."""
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


def write_h5(tmp: Path, frames: list[tuple[Observer, dict]], points0: np.ndarray, ck: dict, cfg: PredictConfig,
             src: ScanSource, scan=None, path: Path | None = None) -> None:
    """graph.h5 in the export's dense layout: /<θ>/<scan>_0/ holds the arrays of each frame (the group's attrs
    its observer); gt_obj is the given class (-1 where unknown), gt_rel all zeros (a user's scan has no
    ground-truth relationships). /points holds the sampled points in the reference frame; /scan_vertices the
    scan's own vertices (at most SCAN_VERTICES_MAX, evenly strided) with their colours and instance ids (what
    `oar view` draws); the root's ``observer`` is the first frame's.

    Built in memory and written to ``tmp`` in one plain write (graph_format.open_memory_h5, as the export does):
    HDF5 writing past ``ulimit -f`` or onto a full disk itself crashes, leaving the temporaries and the lock.
    ``path``: the final name the errors give (default ``tmp``)."""
    path = tmp if path is None else path
    with ExitStack() as stack:
        f = open_memory_h5(stack, tmp, path)
        f.attrs.update({**file_attrs(ck["classes"], ck["relationships"], "predict", cfg.threshold,
                                     [o.theta for o, _ in frames], cfg.checkpoint),
                        "scan": str(src.path), "model_cfg": dumps(ck.get("model_cfg", {})),
                        "observer": dumps(frames[0][0].to_json()), "context": cfg.context})
        for observer, item in frames:
            group = f.create_group(frame_tag(observer.theta), track_order=True)
            group.attrs.update({"theta": float(observer.theta), "observer": dumps(observer.to_json())})
            write_h5_item(group, item, 0)
            group[f"{item['scan']}_0"].attrs["gt_rel"] = "none: no ground truth (all zeros)"
        f.create_dataset(POINTS, data=np.asarray(points0, np.float32))
        f[POINTS].attrs["frame"] = "reference (θ = 0): (K, P, 3), objects in the order of object_ids"
        if scan is not None:
            write_scan_vertices(f, scan)
        save_memory_h5(f, tmp, path)


def write_scan_vertices(f, scan) -> None:
    """/scan_vertices (V, 3) float32 reference frame, /scan_colors (V, 3) uint8, /scan_instances (V,) int32 (0: no
    object): every k-th vertex, k the smallest that keeps V <= SCAN_VERTICES_MAX (a page of a few MB)."""
    geometry = scan.geometry
    n = len(geometry.vertices)
    keep = np.arange(0, n, max(1, -(-n // SCAN_VERTICES_MAX)))
    colors, recorded = scan.colors, scan.colors is not None
    if colors is None:
        colors = getattr(geometry, "colors", None)  # a 3RScan labels PLY: its colours are per instance
    if colors is None:
        colors = np.full((n, 3), 160, np.uint8)
    f.create_dataset(SCAN_VERTICES, data=np.asarray(geometry.vertices, np.float32)[keep])
    f.create_dataset(SCAN_COLORS, data=np.asarray(colors, np.uint8)[keep])
    f.create_dataset(SCAN_INSTANCES, data=np.asarray(geometry.object_ids, np.int64)[keep].clip(0).astype(np.int32))
    f[SCAN_VERTICES].attrs.update({"vertices": n, "stride": int(keep[1] - keep[0]) if len(keep) > 1 else 1,
                                   "colors": "recorded RGB" if recorded else "the file's colours"})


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


def _picture_names(observers: list[Observer]) -> list[str]:
    """view.png for one frame; view_<θ>.png per frame for several."""
    return [VIEW_PNG] if len(observers) == 1 else [view_png(frame_tag(o.theta)) for o in observers]


@dataclass(frozen=True)
class Loaded:
    """The checkpoint's model on its device, read once for every scan of a call."""

    model: object
    ck: dict
    n_points: int
    device: str
    seconds: float

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(self.ck["classes"])

    @property
    def relationships(self) -> tuple[str, ...]:
        return tuple(self.ck["relationships"])


def load(cfg: PredictConfig) -> Loaded:
    """The model, with --points checked against the checkpoint and --threads and --device applied."""
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads
    from pipelines.training.checkpoint import load_model

    t0 = time.perf_counter()
    set_threads(cfg.threads)
    model, ck = load_model(cfg.checkpoint)
    n_points = int(ck["model_cfg"].get("n_points", 128))
    if cfg.points is not None and cfg.points != n_points:
        raise ValueError(f"--points {cfg.points}: expected the checkpoint's n_points {n_points} ({cfg.checkpoint})")
    device = resolve_device(cfg.device)
    model.to(device)
    return Loaded(model, ck, n_points, device, time.perf_counter() - t0)


def plan(cfg: PredictConfig, src: ScanSource, out: Path) -> tuple[list[Observer], list[str], dict[str, Path]]:
    """(observers, picture names, output paths) of one scan: the cheap checks, made before anything heavy."""
    observers = make_observers(cfg, src)
    pictures = _picture_names(observers) if cfg.pictures else []
    return observers, pictures, _check_out(out, [GRAPH_JSON, GRAPH_H5] + pictures)


def run(cfg: PredictConfig) -> dict:
    """Predict the scan's graph in each observer's frame and write them (several scans, or a folder of scans:
    pipelines.predict_batch.run, the CLI's entry, which comes here for one scan).
    Returns {"json", "h5", "picture" (the first or None), "pictures", "yaw", "theta", "n_relationships" (of the
    first frame), "frames" ([{"yaw", "theta", "n_relationships"}] per frame), "n_objects", "unmapped_labels",
    "device", "timing" (seconds: setup, read, sample, predict, write, total)}."""
    if not isinstance(cfg.scan, str):
        raise ValueError("several scans: expected pipelines.predict_batch.run, which predicts each with one model")
    t0 = time.perf_counter()
    src = resolve_source(cfg.request)
    observers, pictures, paths = plan(cfg, src, Path(cfg.out))  # a bad pose fails before the checkpoint is read
    loaded = load(cfg)
    res = predict_one(cfg, cfg.request, src, loaded, observers, pictures, paths, cfg.progress)
    res["timing"] = {"setup": time.perf_counter() - t0 - sum(res["timing"].values()), **res["timing"],
                     "total": time.perf_counter() - t0}
    return res


def predict_one(cfg: PredictConfig, request: ScanRequest, src: ScanSource, m: Loaded, observers: list[Observer],
                pictures: list[str], paths: dict[str, Path], progress: bool) -> dict:
    """Read, sample, predict and write one scan with the loaded model: run's result, "timing" per stage."""
    classes, relationships = m.classes, m.relationships
    stages = _Stages(progress)
    try:
        scan = read_scan(src, request, classes)
        ids, given = scan.object_ids, scan.given
        check_pair_count(len(ids), src.path, cfg.context)
        stages.done("read")
        points0 = sample_points(scan, m.n_points, cfg.seed)
        stages.done("sample")
        frames = []
        for observer in observers:
            obj, rel, edges, extra = predict_frame(m.model, points0, observer.theta, cfg.context,
                                                   relationships[1:] if cfg.frame_average else None)
            item = {"obj_probs": obj, "rel_probs": rel, "edges": edges, "object_ids": np.array(ids, np.int64),
                    "gt_obj": np.array([classes.index(given[i]) if given.get(i) in classes else -1 for i in ids]),
                    "gt_rel": np.zeros(rel.shape, np.uint8), "scan": src.scan_id, "sg_number": 0,
                    "split": "predict", "theta": observer.theta, "cardinal": float(observer.theta) % 90 == 0,
                    "points": rotate_points(points0, observer.theta)}
            extra = {"context": cfg.context, "points": m.n_points, "seed": cfg.seed,
                     "checkpoint": str(cfg.checkpoint), **extra, **scan.notes}
            frames.append((observer, item, graph_entry(item, given, classes, relationships, cfg, observer, extra)))
        stages.done("predict")
        written = write_outputs(cfg, paths, frames, points0, m.ck, src, pictures, scan)
        stages.done("write")
    finally:
        stages.close()
    per_frame = [{"yaw": o.yaw, "theta": o.theta, "n_relationships": len(e["relationships"])} for o, _, e in frames]
    return {**written, **per_frame[0], "frames": per_frame, "n_objects": len(ids), "device": m.device,
            "unmapped_labels": scan.notes.get("unmapped_labels", {}), "timing": dict(stages.timing)}


def write_outputs(cfg: PredictConfig, paths: dict[str, Path], frames: list[tuple[Observer, dict, dict]],
                  points0: np.ndarray, ck: dict, src: ScanSource, pictures: list[str], scan=None) -> dict:
    """graph.json, graph.h5 (and the pictures) at their temporary names, renamed together when all are
    complete, in --out held for the write (oar_data.folders); non-finite outputs stop it first."""
    for observer, item, _ in frames:
        check_finite_outputs(item, cfg.checkpoint, f"scan {src.scan_id} at yaw {observer.yaw:g}")
    with owned_folder(paths[GRAPH_JSON].parent, "oar predict"), ExitStack() as stack:
        tmp = {n: stack.enter_context(atomic_path(p)) for n, p in paths.items()}
        with names_full_disk(paths[GRAPH_JSON]), open(tmp[GRAPH_JSON], "w", encoding="utf-8") as f:
            json.dump({"scans": [entry for _, _, entry in frames]}, f, allow_nan=False)  # strict JSON
        with names_full_disk(paths[GRAPH_H5]):
            write_h5(tmp[GRAPH_H5], [(o, item) for o, item, _ in frames], points0, ck, cfg, src, scan,
                     paths[GRAPH_H5])
        for name, (observer, item, entry) in zip(pictures, frames):
            with names_full_disk(paths[name]):
                draw_view(item, entry, tuple(ck["relationships"])[1:], observer, cfg.threshold, cfg.max_arrows,
                          tmp[name])
    shown = [str(paths[n]) for n in pictures]
    return {"json": str(paths[GRAPH_JSON]), "h5": str(paths[GRAPH_H5]), "picture": shown[0] if shown else None,
            "pictures": shown}
