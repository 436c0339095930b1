"""The plan of `oar preprocess`, made before any scan is parsed: which scans, cut into which shards.

Scans come in JSON order (train file, then validation), each with its sub-graphs; they are cut into shards of
about ``shard_size_mb`` by the sizes the JSON implies (``BYTES_PER_OBJECT`` and ``BYTES_PER_EDGE``, from the shard
schema). ``shard_inputs_hash`` says what a shard is made from, so that a rerun redoes only the shards whose
inputs changed.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oar_data.convert import ScanJob
from oar_data.errors import JSONFormatError
from oar_data.layout import RULE_FILE, relationships_file
from oar_data.rule_labels import read_rule_file
from oar_data.schema import REQUIRED, SPLITS
from oar_data.ssg import filter_to_classes, read_relationships


def row_bytes(axis: str, per_point: bool) -> int:
    """Uncompressed bytes one object (axis "K") or edge ("E") adds to the schema's arrays: of the arrays with a
    points axis P, per point (``per_point``); of the others, in all. Optional arrays do not count: shards are cut
    where they were before such an array existed."""
    total = 0
    for spec in REQUIRED:
        if spec.axis == axis and ("P" in spec.tail) == per_point:
            total += math.prod(t for t in spec.tail if t != "P") * np.dtype(spec.dtype).itemsize
    return total


# The plan's size estimate: an object takes BYTES_PER_OBJECT per sampled point (obj_points: 3 float32) plus
# OBJECT_EXTRA_BYTES; an edge BYTES_PER_EDGE. OBJECT_EXTRA_BYTES stays 28 (the other object arrays hold
# row_bytes("K", False) = 30) because the estimate decides where shards are cut: changing it would change the
# shards of existing inputs.
BYTES_PER_OBJECT, BYTES_PER_EDGE = row_bytes("K", True), row_bytes("E", False)
OBJECT_EXTRA_BYTES = 28


@dataclass
class ShardPlan:
    jobs: list[ScanJob]
    shards: list[list[int]]            # job indices per shard
    dropped: dict = field(default_factory=dict)
    rule_labels: bool = False          # the jobs carry the rule labels of <ssg>/oar_directional_rule.json


def split_names(split: str) -> tuple[str, ...]:
    if split not in (*SPLITS, "all"):
        raise ValueError(f"--split must be {', '.join(SPLITS)} or all, got {split!r}")
    return SPLITS if split == "all" else (split,)


def make_plan(cfg, vocab) -> ShardPlan:
    """Jobs (one per scan, its sub-graphs in JSON order) and shards of a PreprocessConfig ``cfg``. A sub-graph
    (scan, split number) listed twice, in one relationships file or across train and validation, raises
    JSONFormatError naming both places."""
    by_scan: OrderedDict[str, list] = OrderedDict()
    dropped = {"objects_outside_classes": 0, "rows_outside_classes": 0, "self_relationship_rows": 0,
               "rows_unlisted_objects": 0, "skipped_scans": []}
    seen: dict[tuple[str, int], tuple[Path, int]] = {}
    for name in split_names(cfg.split):
        path = Path(cfg.ssg) / relationships_file(name)
        for k, sg in enumerate(read_relationships(path, vocab)):
            if sg.scan in cfg.skip_scans:
                if sg.scan not in dropped["skipped_scans"]:
                    dropped["skipped_scans"].append(sg.scan)
                continue
            if (sg.scan, sg.split) in seen:
                first, k0 = seen[(sg.scan, sg.split)]
                raise JSONFormatError(path, f"scans[{k}] (scan {sg.scan}, split {sg.split})",
                                      f"each sub-graph (scan, split) once; it is also scans[{k0}] of {first}")
            seen[(sg.scan, sg.split)] = (path, k)
            sg, f = filter_to_classes(sg, vocab)
            dropped["objects_outside_classes"] += f.dropped_objects
            dropped["rows_outside_classes"] += f.dropped_rows
            dropped["rows_unlisted_objects"] += f.unlisted_rows
            dropped["self_relationship_rows"] += sum(1 for r in sg.relationships if r[0] == r[1])  # no pair i ≠ j
            by_scan.setdefault(sg.scan, []).append((sg, SPLITS.index(name)))
    rule = rule_pairs(Path(cfg.ssg) / RULE_FILE, list(by_scan))
    jobs = [ScanJob(s, tuple(x[0] for x in v), tuple(x[1] for x in v), None if rule is None else rule[s])
            for s, v in by_scan.items()]
    budget, shards, current, size = cfg.shard_size_mb * 2**20, [], [], 0.0
    for k, job in enumerate(jobs):
        est = sum(len(sg.objects) * (BYTES_PER_OBJECT * cfg.points + OBJECT_EXTRA_BYTES)
                  + len(sg.objects) * (len(sg.objects) - 1) * BYTES_PER_EDGE for sg in job.subgraphs)
        if current and size + est > budget:
            shards.append(current)
            current, size = [], 0.0
        current.append(k)
        size += est
    if current:
        shards.append(current)
    return ShardPlan(jobs, shards, dropped, rule is not None)


def rule_pairs(path: Path, scans: list[str]) -> dict | None:
    """The rule labels of a generated benchmark (oar_data/rule_labels.py), None without the file; a scan of the
    relationships files that the file does not list raises JSONFormatError naming both."""
    if not path.is_file():
        return None
    rule = read_rule_file(path)
    for scan in scans:
        if scan not in rule:
            raise JSONFormatError(path, f"scans[{scan!r}] missing",
                                  "every scan of the relationships files (the rule file of this benchmark)")
    return rule


def shard_inputs_hash(plan: ShardPlan, s: int, vocab, transforms: dict) -> str:
    """What shard s is made from, as far as the JSON files say: the vocabularies, and per scan its id, sub-graphs
    (objects, relationship rows, split) and transform. A rerun redoes a shard whose inputs changed.
    (The PLY bytes are not hashed: a mesh replaced under the same scan id needs a new --out.)"""
    h = hashlib.sha256(json.dumps([vocab.classes, vocab.relationships]).encode())
    for k in plan.shards[s]:
        job = plan.jobs[k]
        t = transforms.get(job.scan_id)
        h.update(json.dumps([job.scan_id, list(job.splits),
                             [[sg.split, [[i, c] for i, c in sg.objects.items()], [list(r) for r in sg.relationships]]
                              for sg in job.subgraphs],
                             None if t is None else np.asarray(t, np.float64).tolist()]).encode())
        if job.rule is not None:  # only then: the hash of a benchmark without the file is what it always was
            h.update(json.dumps([[s, o, lab.tolist()] for (s, o), lab in sorted(job.rule.items())]).encode())
    return h.hexdigest()[:16]
