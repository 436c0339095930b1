"""One scan -> the arrays of its sub-graphs (points sampled once per object, descriptors for every frame)."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oar_data.descriptors import all_pairs, pair_descriptors
from oar_data.errors import NonFiniteError
from oar_data.frames import CARDINAL, rotate_points
from oar_data.layout import RULE_FILE
from oar_data.rule_labels import RulePairs, edge_rule_labels
from oar_data.sampling import faces_by_object, object_rng, sample_object
from oar_data.scan import load_scan
from oar_data.schema import ARRAYS
from oar_data.types import SubGraph, Vocabulary


@dataclass(frozen=True)
class ScanJob:
    """A scan and its sub-graphs (already filtered to the 160 classes), each tagged with its split (0/1); with
    ``rule``, the benchmark's rule labels of its pairs at every 15° (oar_data/rule_labels.py)."""

    scan_id: str
    subgraphs: tuple[SubGraph, ...]
    splits: tuple[int, ...]
    rule: RulePairs | None = None


@dataclass
class ScanResult:
    scan_id: str
    subgraphs: list[dict] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    timing: dict = field(default_factory=lambda: {"parse": 0.0, "sample": 0.0, "descriptors": 0.0})
    error: str | None = None
    peak_rss_mb: float = 0.0  # the converting process's peak resident memory so far (a joblib worker's own)


def process_peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB (Linux reports ru_maxrss in KiB); 0.0 where unavailable."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return 0.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def sample_scan_objects(scan, scan_id: str, ids: list[int], points: int, seed: int) -> dict[int, np.ndarray]:
    """objectId -> (points, 3) for every requested id that has vertices."""
    order = np.argsort(scan.object_ids, kind="stable")
    sorted_ids = scan.object_ids[order]
    faces = faces_by_object(scan.object_ids, scan.faces, scan.vertices, wanted=ids)
    out = {}
    for oid in ids:
        lo, hi = np.searchsorted(sorted_ids, [oid, oid + 1])
        if hi > lo:
            f, area = faces.get(oid, (None, None))
            out[oid] = sample_object(scan.vertices, order[lo:hi], f, points, object_rng(seed, scan_id, oid), area)
    return out


def multi_hot(sg: SubGraph, local: dict[int, int], edges: np.ndarray, n_predicates: int) -> np.ndarray:
    """(E, n_predicates) uint8 labels of ``edges`` (local index pairs) from the sub-graph's rows; ``local`` maps
    instance id -> local index. Rows naming an object outside ``local``, or subject = object, are left out."""
    labels = np.zeros((len(edges), n_predicates), np.uint8)
    row_of = {(s, o): r for r, (s, o) in enumerate(edges.tolist())}
    for s, o, idx, _ in sg.relationships:
        if s in local and o in local and s != o:
            labels[row_of[(local[s], local[o])], idx - 1] = 1
    return labels


def subgraph_arrays(sg: SubGraph, split: int, pts: dict[int, np.ndarray], vocab: Vocabulary,
                    rule: RulePairs | None = None) -> dict:
    """Arrays of one sub-graph from its objects' sampled points (objects in JSON order); with ``rule`` also its
    rule labels, whose 0° labels must be the relationships' directional rows (ValueError naming the first pair
    that differs: the rule file belongs to other relationships)."""
    ids = [i for i in sg.objects if i in pts]
    local = {oid: k for k, oid in enumerate(ids)}
    points0 = np.stack([pts[i] for i in ids])
    edges = all_pairs(len(ids))
    labels = multi_hot(sg, local, edges, vocab.n_predicates)
    per_frame = [pair_descriptors(rotate_points(points0, th), edges) for th in CARDINAL]
    extra = {}
    if rule is not None:
        extra["rule_dir"] = edge_rule_labels(rule, ids, edges)
        differ = np.flatnonzero((extra["rule_dir"][:, 0] != labels[:, list(vocab.dep_columns)]).any(axis=1))
        if len(differ):
            s, o = (ids[k] for k in edges[differ[0]])
            raise ValueError(f"{RULE_FILE}: scan {sg.scan} pair ({s}, {o}): its 0° rule labels differ from the "
                             f"directional rows of sub-graph {sg.split} (a rule file of other relationships)")
    return {"sg_split": split, "sg_number": sg.split,
            "obj_class": np.array([vocab.classes.index(sg.objects[i]) for i in ids], np.int16),
            "obj_instance": np.array(ids, np.int32), "obj_points": points0,
            "obj_eta": per_frame[0]["eta"], "edge_pairs": edges.astype(np.int16), "edge_labels": labels,
            "d_ind": per_frame[0]["d_ind"],
            "d_dep": np.stack([f["d_dep"] for f in per_frame], axis=1),
            "d_uni": np.stack([f["d_uni"] for f in per_frame], axis=1), **extra}


# The floating-point arrays of the schema, with the dtype the shard stores them in (a value finite in float64 can
# overflow float32).
FLOATS = {spec.name: spec.dtype for spec in ARRAYS if np.issubdtype(np.dtype(spec.dtype), np.floating)}


def check_finite(arrays: dict, where: Path, sg: SubGraph) -> None:
    """Every float array of one sub-graph is finite in the dtype the shard stores; else NonFiniteError naming the
    scan, the sub-graph, the field and the first object (or pair of objects) concerned, which fails that scan."""
    ids = arrays["obj_instance"]
    for name, dtype in FLOATS.items():
        if name not in arrays:  # an optional array this sub-graph does not have
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            bad = ~np.isfinite(np.asarray(arrays[name]).astype(dtype))
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            if name.startswith("obj_"):
                what = f"object {int(ids[row])}"
            else:
                s, o = arrays["edge_pairs"][row]
                what = f"the pair of objects {int(ids[s])} -> {int(ids[o])}"
            raise NonFiniteError(where, f"sub-graph {sg.split}: {name} of {what} ({int(bad.sum())} values in all)",
                                 "finite coordinates and descriptors (is the scan's transform or mesh far out of "
                                 "range?)")


def convert_scan(rscan_dir: str | os.PathLike, job: ScanJob, vocab: Vocabulary, transforms: dict,
                 points: int, seed: int) -> ScanResult:
    """Never raises for bad data: the reason goes into ``error`` so one scan cannot stop a run."""
    res = ScanResult(job.scan_id)
    try:
        t0 = time.perf_counter()
        with np.errstate(over="ignore", invalid="ignore"):  # a far transform overflows here; check_finite names it
            scan = load_scan(rscan_dir, job.scan_id, transforms)
            t1 = time.perf_counter()
            wanted = sorted({i for sg in job.subgraphs for i in sg.objects})
            pts = sample_scan_objects(scan, job.scan_id, wanted, points, seed)
        t2 = time.perf_counter()
        for sg, split in zip(job.subgraphs, job.splits):
            missing = [i for i in sg.objects if i not in pts]
            res.skipped += [f"scan {sg.scan} split {sg.split}: object {i} ({sg.objects[i]}) has no vertices"
                            for i in missing]
            if len(sg.objects) - len(missing) < 2:
                res.skipped.append(f"scan {sg.scan} split {sg.split}: fewer than 2 objects with vertices, "
                                   "sub-graph skipped")
                continue
            with np.errstate(over="ignore", invalid="ignore"):  # check_finite names what overflowed
                arrays = subgraph_arrays(sg, split, pts, vocab, job.rule)
            check_finite(arrays, Path(rscan_dir) / job.scan_id, sg)
            res.subgraphs.append(arrays)
        t3 = time.perf_counter()
        res.timing = {"parse": t1 - t0, "sample": t2 - t1, "descriptors": t3 - t2}
    except Exception as e:  # recorded per scan; the run goes on
        res.error = f"{type(e).__name__}: {e}"
        res.subgraphs = []
    res.peak_rss_mb = process_peak_rss_mb()
    return res
