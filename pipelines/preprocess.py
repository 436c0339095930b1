"""`oar preprocess`: 3RScan + 3DSSG -> zarr shards (see oar_data.schema) and manifest.json.

Plan (deterministic, before any parsing): scans in JSON order (train file, then validation), cut into shards of
about ``shard_size_mb`` by the sizes the JSON implies. Per shard: convert its scans in parallel, write the shard
under a temporary name, rename, then write its record. A rerun skips shards whose record exists with the same
inputs and no failed scan; it redoes the others and removes shards numbered beyond the plan.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from oar_data.consistency import count_consistency
from oar_data.convert import ScanJob, convert_scan, process_peak_rss_mb
from oar_data.errors import MissingFileError
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.schema import ARRAYS, SCHEMA_VERSION, SPLITS
from oar_data.ssg import filter_to_classes, read_relationships
from oar_data.vocab import read_vocabulary

KNOWN_BAD = ("fa79392f-7766-2d5c-869a-f5d6cfb62fc6",)  # formats.md: semseg and PLY segments disagree
BYTES_PER_OBJECT, BYTES_PER_EDGE = 12, 26 + 4 + 4 * 17 + 4 * 4 * (7 + 11)  # plus points: 12 bytes per point


@dataclass(frozen=True)
class PreprocessConfig:
    rscan: str
    ssg: str
    out: str
    split: str = "all"
    points: int = 128
    jobs: int = 1
    seed: int = 0
    shard_size_mb: float = 64.0
    compressor: str = "zstd"
    tolerate_failures: bool = False
    skip_scans: tuple[str, ...] = KNOWN_BAD
    progress: bool = True

    def __post_init__(self):
        for name, low in (("points", 1), ("seed", 0)):
            if getattr(self, name) < low:
                raise ValueError(f"preprocess: {name} = {getattr(self, name)}; expected an integer >= {low}")
        if self.jobs == 0 or self.jobs < -1:
            raise ValueError(f"preprocess: jobs = {self.jobs}; expected a process count >= 1, or -1 for one per core")
        if self.shard_size_mb <= 0:
            raise ValueError(f"preprocess: shard_size_mb = {self.shard_size_mb}; expected a positive size in MiB")

    def content_fields(self) -> dict:
        """What determines the shards' bytes (not where they go, how many jobs, or how failures are judged)."""
        d = asdict(self)
        for k in ("rscan", "ssg", "out", "jobs", "tolerate_failures", "progress"):
            d.pop(k)
        d["skip_scans"] = list(self.skip_scans)
        return d

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.content_fields(), sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Plan:
    jobs: list[ScanJob]
    shards: list[list[int]]            # job indices per shard
    dropped: dict = field(default_factory=dict)


def split_names(split: str) -> tuple[str, ...]:
    if split not in ("train", "validation", "all"):
        raise ValueError(f"--split must be train, validation or all, got {split!r}")
    return SPLITS if split == "all" else (split,)


def make_plan(cfg: PreprocessConfig, vocab) -> Plan:
    by_scan: "OrderedDict[str, list]" = OrderedDict()
    dropped = {"objects_outside_classes": 0, "rows_outside_classes": 0, "self_relationship_rows": 0,
               "skipped_scans": []}
    for name in split_names(cfg.split):
        for sg in read_relationships(Path(cfg.ssg) / f"relationships_{name}.json", vocab):
            if sg.scan in cfg.skip_scans:
                if sg.scan not in dropped["skipped_scans"]:
                    dropped["skipped_scans"].append(sg.scan)
                continue
            sg, f = filter_to_classes(sg, vocab)
            dropped["objects_outside_classes"] += f.dropped_objects
            dropped["rows_outside_classes"] += f.dropped_rows
            dropped["self_relationship_rows"] += sum(1 for r in sg.relationships if r[0] == r[1])  # no pair i ≠ j
            by_scan.setdefault(sg.scan, []).append((sg, SPLITS.index(name)))
    jobs = [ScanJob(s, tuple(x[0] for x in v), tuple(x[1] for x in v)) for s, v in by_scan.items()]
    budget, shards, current, size = cfg.shard_size_mb * 2**20, [], [], 0.0
    for k, job in enumerate(jobs):
        est = sum(len(sg.objects) * (BYTES_PER_OBJECT * cfg.points + 28)
                  + len(sg.objects) * (len(sg.objects) - 1) * BYTES_PER_EDGE for sg in job.subgraphs)
        if current and size + est > budget:
            shards.append(current)
            current, size = [], 0.0
        current.append(k)
        size += est
    if current:
        shards.append(current)
    return Plan(jobs, shards, dropped)


def shard_inputs_hash(plan: Plan, s: int, vocab, transforms: dict) -> str:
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
    return h.hexdigest()[:16]


def concat(results: list, scan_index: dict[str, int]) -> dict[str, np.ndarray]:
    """Per-sub-graph arrays -> one shard's CSR-concatenated arrays."""
    sgs = [(r.scan_id, sg) for r in results for sg in r.subgraphs]
    out = {}
    for spec in ARRAYS:
        if spec.axis in ("K", "E"):
            out[spec.name] = np.concatenate([sg[spec.name] for _, sg in sgs]).astype(spec.dtype)
    out["obj_ptr"] = np.concatenate([[0], np.cumsum([len(sg["obj_class"]) for _, sg in sgs])]).astype(np.int64)
    out["edge_ptr"] = np.concatenate([[0], np.cumsum([len(sg["edge_pairs"]) for _, sg in sgs])]).astype(np.int64)
    out["sg_split"] = np.array([sg["sg_split"] for _, sg in sgs], np.uint8)
    out["sg_number"] = np.array([sg["sg_number"] for _, sg in sgs], np.int32)
    out["sg_scan"] = np.array([scan_index[s] for s, _ in sgs], np.int32)
    return out


def shard_stats(arrays: dict, vocab) -> dict:
    """Counts the manifest aggregates: label consistency, predicate histogram, sub-graphs per split."""
    return {"consistency": count_consistency(arrays["edge_labels"], arrays["d_dep"], vocab.predicates),
            "predicate_counts": dict(zip(vocab.predicates, arrays["edge_labels"].sum(0).astype(int).tolist())),
            "split_counts": {n: int((arrays["sg_split"] == i).sum()) for i, n in enumerate(SPLITS)}}


def atomic_write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=False))
    os.replace(tmp, path)


def run_shard(cfg, plan, s, vocab, transforms, parallel, bar) -> dict:
    """Convert one shard's scans (in parallel), write the shard, return its record."""
    from joblib import delayed

    from oar_data.shard_io import write_shard

    results = []
    tasks = (delayed(convert_scan)(cfg.rscan, plan.jobs[k], vocab, transforms, cfg.points, cfg.seed) for k in plan.shards[s])
    for res in parallel(tasks):
        results.append(res)
        bar.update(1)
    ok = [r for r in results if r.error is None and r.subgraphs]
    scans = [r.scan_id for r in ok]
    timing = {k: sum(r.timing[k] for r in results) for k in ("parse", "sample", "descriptors")}
    t0 = time.perf_counter()
    arrays = concat(ok, {sc: i for i, sc in enumerate(scans)}) if ok else None
    name = f"shard-{s:05d}.zarr"
    info = write_shard(Path(cfg.out) / name, arrays, cfg.points, cfg.compressor) if ok else {}
    timing["write"] = time.perf_counter() - t0
    failed = [{"scan": r.scan_id, "reason": r.error or "no sub-graph with 2 or more objects"}
              for r in results if r.error is not None or not r.subgraphs]
    return {"name": name if ok else None, **info, "scans": scans, "failed": failed,
            "skipped": [m for r in results for m in r.skipped], "timing": timing,
            "peak_rss_mb": {"converting": max(r.peak_rss_mb for r in results), "writing": process_peak_rss_mb()},
            **(shard_stats(arrays, vocab) if ok else {})}


def finished_record(out: Path, rec_path: Path, inputs: str) -> dict | None:
    """A shard is finished when its record exists, was made from the same inputs, had no failed scan (a rerun
    retries those, e.g. after a missing scan folder is restored) and names a shard folder that exists."""
    if not rec_path.exists():
        return None
    rec = json.loads(rec_path.read_text())
    if rec.get("inputs") != inputs or rec["failed"]:
        return None
    return rec if rec.get("name") is not None and (out / rec["name"]).is_dir() else None


def remove_stale(out: Path, n_shards: int) -> None:
    """Shards and records numbered beyond this plan (left by an earlier run over more scans) go."""
    for path in sorted(out.glob("shard-*.zarr")) + sorted((out / "records").glob("shard-*.json")):
        number = path.name.split(".")[0].removeprefix("shard-")
        if number.isdigit() and int(number) >= n_shards:
            shutil.rmtree(path) if path.is_dir() else path.unlink()


def prepare_out(cfg: PreprocessConfig) -> Path:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "config.json"
    if stamp.exists():
        old = json.loads(stamp.read_text())
        if old.get("fingerprint") != cfg.fingerprint():
            raise ValueError(f"{out}: holds shards of another preprocessing config (fingerprint {old.get('fingerprint')} "
                             f"vs {cfg.fingerprint()}); expected an empty folder or the same config (choose a new --out)")
    else:
        atomic_write_json(stamp, {"fingerprint": cfg.fingerprint(), "config": cfg.content_fields()})
    (out / "records").mkdir(exist_ok=True)
    return out


def run(cfg: PreprocessConfig) -> dict:
    from joblib import Parallel
    from tqdm import tqdm

    from oar_data.manifest import build_manifest

    for d, what in ((cfg.rscan, "3RScan folder"), (cfg.ssg, "3DSSG_subset folder")):
        if not Path(d).is_dir():
            raise MissingFileError(d, "folder", f"the {what}")
    vocab = read_vocabulary(cfg.ssg)
    transforms = transforms_by_scan(read_3rscan_json(Path(cfg.rscan) / "3RScan.json"))
    plan = make_plan(cfg, vocab)
    out = prepare_out(cfg)
    (out / "manifest.json").unlink(missing_ok=True)  # a manifest means a complete folder: it is written last
    records = []
    bar = tqdm(total=len(plan.jobs), unit="scan", desc="preprocess", disable=not cfg.progress, smoothing=0.1)
    with Parallel(n_jobs=cfg.jobs, return_as="generator") as parallel:
        for s in range(len(plan.shards)):
            rec_path = out / "records" / f"shard-{s:05d}.json"
            inputs = shard_inputs_hash(plan, s, vocab, transforms)
            rec = finished_record(out, rec_path, inputs)
            if rec is not None:
                records.append(rec)
                bar.update(len(plan.shards[s]))
                continue
            if (out / f"shard-{s:05d}.zarr").exists():  # no record, other inputs, or failures: redo it
                shutil.rmtree(out / f"shard-{s:05d}.zarr")
            rec = {"inputs": inputs, **run_shard(cfg, plan, s, vocab, transforms, parallel, bar)}
            atomic_write_json(rec_path, rec)
            records.append(rec)
    bar.close()
    remove_stale(out, len(plan.shards))
    manifest = build_manifest(cfg, vocab, plan, records, out)
    atomic_write_json(out / "manifest.json", manifest)
    return manifest
