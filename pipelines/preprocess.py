"""`oar preprocess`: 3RScan + 3DSSG -> zarr shards (see oar_data.schema) and manifest.json.

Plan (deterministic, before any parsing): scans in JSON order (train file, then validation), cut into shards of
about ``shard_size_mb`` by the sizes the JSON implies. Per shard: convert its scans in parallel, write the shard
under a temporary name, rename, then write its record. A rerun skips shards whose record exists with the same
inputs and no failed scan; it redoes the others and removes shards numbered beyond the plan.

The output folder is the user's disk: it must be empty or one this module wrote (its config.json stamp); inside
it only what oar writes is replaced or removed, and anything else under oar's names is refused, not deleted.
One run at a time holds ``<out>/.lock`` (oar_data.folders).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from oar_data.atomic import write_json
from oar_data.consistency import count_consistency
from oar_data.convert import ScanJob, convert_scan, process_peak_rss_mb
from oar_data.errors import JSONFormatError, MissingFileError, ShardError
from oar_data.folders import LOCK, is_our_lock, owned_folder
from oar_data.jsonio import load_json
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.rule_labels import RULE_FILE, read_rule_file
from oar_data.schema import ARRAYS, REQUIRED, SPLITS, present
from oar_data.ssg import filter_to_classes, read_relationships
from oar_data.vocab import read_vocabulary

# Its semseg.v2.json segments and the object ids of its PLY disagree; the anchor codebases skip it too.
KNOWN_BAD = ("fa79392f-7766-2d5c-869a-f5d6cfb62fc6",)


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
        if not (isinstance(self.shard_size_mb, (int, float)) and math.isfinite(self.shard_size_mb)
                and self.shard_size_mb > 0):
            raise ValueError(f"preprocess: shard_size_mb = {self.shard_size_mb}; "
                             f"expected a finite positive size in MiB")

    def content_fields(self) -> dict:
        """What determines the shards' bytes (not where they go, how many jobs, or how failures are judged)."""
        d = asdict(self)
        for k in ("rscan", "ssg", "out", "jobs", "tolerate_failures", "progress"):
            d.pop(k)
        d["skip_scans"] = list(self.skip_scans)
        return d

    def fingerprint(self) -> str:
        return fingerprint(self.content_fields())


def fingerprint(content_fields: dict) -> str:
    return hashlib.sha256(json.dumps(content_fields, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Plan:
    jobs: list[ScanJob]
    shards: list[list[int]]            # job indices per shard
    dropped: dict = field(default_factory=dict)
    rule_labels: bool = False          # the jobs carry the rule labels of <ssg>/oar_directional_rule.json


def split_names(split: str) -> tuple[str, ...]:
    if split not in ("train", "validation", "all"):
        raise ValueError(f"--split must be train, validation or all, got {split!r}")
    return SPLITS if split == "all" else (split,)


def make_plan(cfg: PreprocessConfig, vocab) -> Plan:
    """Jobs (one per scan, its sub-graphs in JSON order) and shards. A sub-graph (scan, split number) listed twice,
    in one relationships file or across train and validation, raises JSONFormatError naming both places."""
    by_scan: OrderedDict[str, list] = OrderedDict()
    dropped = {"objects_outside_classes": 0, "rows_outside_classes": 0, "self_relationship_rows": 0,
               "skipped_scans": []}
    seen: dict[tuple[str, int], tuple[Path, int]] = {}
    for name in split_names(cfg.split):
        path = Path(cfg.ssg) / f"relationships_{name}.json"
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
    return Plan(jobs, shards, dropped, rule is not None)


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
        if job.rule is not None:  # only then: the hash of a benchmark without the file is what it always was
            h.update(json.dumps([[s, o, lab.tolist()] for (s, o), lab in sorted(job.rule.items())]).encode())
    return h.hexdigest()[:16]


def concat(results: list, scan_index: dict[str, int]) -> dict[str, np.ndarray]:
    """Per-sub-graph arrays -> one shard's CSR-concatenated arrays."""
    sgs = [(r.scan_id, sg) for r in results for sg in r.subgraphs]
    out = {}
    for spec in present(sgs[0][1]):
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
    """``obj`` as strict JSON at ``path``, atomically (a full disk raises DiskFullError naming ``path``)."""
    write_json(path, obj, indent=1)


def run_shard(cfg, plan, s, vocab, transforms, parallel, bar) -> dict:
    """Convert one shard's scans (in parallel), write the shard, return its record."""
    from joblib import delayed

    from oar_data.shard_io import write_shard

    results = []
    tasks = (delayed(convert_scan)(cfg.rscan, plan.jobs[k], vocab, transforms, cfg.points, cfg.seed)
             for k in plan.shards[s])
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
    rec = load_json(rec_path, ShardError)  # check_ours has found it to be one of ours
    if rec.get("inputs") != inputs or rec["failed"]:
        return None
    return rec if rec.get("name") is not None and (out / rec["name"]).is_dir() else None


# What oar writes in --out. Names with `.tmp` are atomic_path's temporaries, left by a killed run.
SHARD_DIR = re.compile(r"shard-([0-9]+)\.zarr(\.tmp)?")
RECORD = re.compile(r"shard-([0-9]+)\.json(\.tmp)?")
OUR_TEMPS = ("config.json.tmp", "manifest.json.tmp")
ARRAY_NAMES = frozenset(spec.name for spec in ARRAYS)
DIGITS = re.compile(r"[0-9]+")
PARTIAL = re.compile(r"(.+)\.[0-9a-f]{32}\.partial")  # zarr's temporary for a file it is writing
NOT_DELETED = "nothing was deleted: move it out of the folder, or choose a new --out, then rerun"


def _zarr_file(name: str, chunk: bool) -> bool:
    """A file zarr writes: a chunk (digits) or zarr.json, or zarr's temporary for one."""
    m = PARTIAL.fullmatch(name)
    if chunk:
        return DIGITS.fullmatch(m.group(1) if m else name) is not None
    return name == "zarr.json" or (m is not None and m.group(1) == "zarr")


def _zarr_entry(parts: tuple[str, ...], is_dir: bool) -> bool:
    """Whether a path inside a shard folder (its parts) is one zarr writes for the schema: zarr.json, and per
    array <name>/zarr.json and chunk files <name>/c/<digits>[/<digits>...]."""
    if len(parts) == 1:
        return parts[0] in ARRAY_NAMES if is_dir else _zarr_file(parts[0], chunk=False)
    if parts[0] not in ARRAY_NAMES:
        return False
    if len(parts) == 2:
        return parts[1] == "c" if is_dir else _zarr_file(parts[1], chunk=False)
    inner = all(DIGITS.fullmatch(x) for x in parts[2:-1])
    last = DIGITS.fullmatch(parts[-1]) is not None if is_dir else _zarr_file(parts[-1], chunk=True)
    return parts[1] == "c" and inner and last


def foreign_in_shard(folder: Path) -> Path | None:
    """The first entry of a shard folder (or its .tmp) that oar does not write, or the folder itself if it is not
    a plain folder; None when all of it is oar's."""
    if folder.is_symlink() or not folder.is_dir():
        return folder
    for top, dirs, files in os.walk(folder):
        for name in sorted(dirs) + sorted(files):
            p = Path(top) / name
            if p.is_symlink() or not _zarr_entry(p.relative_to(folder).parts, name in dirs):
                return p
    return None


def is_our_record(path: Path) -> bool:
    """A record this module writes: a plain file of JSON with its keys (a .tmp one: any plain file, as a kill
    mid-write leaves it)."""
    if path.is_symlink() or not path.is_file():
        return False
    if path.name.endswith(".tmp"):
        return True
    try:
        rec = load_json(path, ShardError)
    except ShardError:
        return False
    return (isinstance(rec, dict) and {"inputs", "name", "scans", "failed"} <= set(rec)
            and isinstance(rec["scans"], list) and isinstance(rec["failed"], list)
            and (rec["name"] is None or isinstance(rec["name"], str) and SHARD_DIR.fullmatch(rec["name"]) is not None
                 and not rec["name"].endswith(".tmp")))


def check_ours(path: Path) -> None:
    """``path`` (a shard folder, a record, a temporary or manifest.json of --out) is as oar writes it; else
    ShardError naming what is not (before anything is deleted)."""
    if path.parent.name == "records":
        if not is_our_record(path):
            raise ShardError(path, "not a record `oar preprocess` writes (JSON with inputs, name, scans, failed)",
                             f"only oar's records under the names shard-NNNNN.json; {NOT_DELETED}")
    elif SHARD_DIR.fullmatch(path.name):
        bad = foreign_in_shard(path)
        if bad is not None:
            raise ShardError(bad, f"not written by `oar preprocess` (in shard folder {path.name})",
                             f"only zarr's files in oar's shard folders; {NOT_DELETED}")
    elif path.is_symlink() or not path.is_file():
        raise ShardError(path, "not a plain file", f"the file `oar preprocess` writes under this name; {NOT_DELETED}")


def remove_ours(path: Path) -> None:
    """Delete a shard folder, record or temporary of --out, after check_ours."""
    check_ours(path)
    shutil.rmtree(path) if path.is_dir() else path.unlink()


def our_entries(out: Path) -> list[Path]:
    """Everything in --out under the names oar writes and may replace or remove (.lock and config.json aside)."""
    records = out / "records"
    top = [p for p in out.iterdir() if SHARD_DIR.fullmatch(p.name) or p.name in OUR_TEMPS + ("manifest.json",)]
    inside = [p for p in records.iterdir() if RECORD.fullmatch(p.name)] if records.is_dir() else []
    return sorted(top) + sorted(inside)


def remove_stale(out: Path, n_shards: int) -> None:
    """Shards and records numbered beyond this plan (left by an earlier run over more scans), and temporaries a
    killed run left, go: each only once check_ours has found it to be oar's."""
    for path in our_entries(out):
        m = SHARD_DIR.fullmatch(path.name) or RECORD.fullmatch(path.name)
        if path.name in OUR_TEMPS or m and (m.group(2) or int(m.group(1)) >= n_shards):
            remove_ours(path)


def read_stamp(out: Path) -> dict:
    """config.json as this module writes it: {"fingerprint", "config"}, the fingerprint that of the config. Anything
    else raises ShardError naming it: the folder is not one oar wrote, so nothing in it is touched."""
    path = out / "config.json"
    how = ("the config.json stamp `oar preprocess` writes (JSON: fingerprint and config) in a folder it wrote; "
           "it changes only such folders: choose a new --out")
    if path.is_symlink() or not path.is_file():
        raise ShardError(path, "not a plain file", how)
    try:
        stamp = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ShardError(path, "not UTF-8 text", how) from None
    except json.JSONDecodeError as e:
        raise ShardError(path, f"line {e.lineno} column {e.colno}: {e.msg}", how) from None
    except (ValueError, RecursionError) as e:  # an integer of > 4300 digits, nesting deeper than Python's stack
        raise ShardError(path, f"content ({type(e).__name__})", how) from None
    if not (isinstance(stamp, dict) and isinstance(stamp.get("config"), dict)
            and stamp.get("fingerprint") == fingerprint(stamp["config"])):
        raise ShardError(path, "not a stamp of `oar preprocess` (its fingerprint is not that of its config)", how)
    return stamp


def claim_folder(out: Path) -> None:
    """--out is absent, empty, or a folder oar wrote (valid config.json stamp); else ShardError naming it. Only
    reads: called before anything is written."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ShardError(out, "not a folder", "a folder for the shards (choose a new --out)")
    names = sorted(p.name for p in out.iterdir()
                   if not (p.name == LOCK and is_our_lock(p) or p.name == "config.json.tmp" and p.is_file()))
    if not names:
        return
    if not (out / "config.json").exists():
        shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
        raise ShardError(out, f"holds {shown} and no config.json of `oar preprocess`",
                         "an empty folder, or one that `oar preprocess` wrote (it replaces and deletes files in --out, "
                         "so it uses no other folder): choose a new --out, or move these files away")
    read_stamp(out)


def prepare_out(cfg: PreprocessConfig) -> Path:
    """With the lock held: the stamp (written in a new folder; in an old one, the same config required) and a
    check that everything under oar's names is oar's, before any of it is replaced or removed."""
    out = Path(cfg.out)
    claim_folder(out)
    stamp = out / "config.json"
    if stamp.exists():
        old = read_stamp(out)
        if old["fingerprint"] != cfg.fingerprint():
            raise ValueError(f"{out}: holds shards of another preprocessing config (fingerprint "
                             f"{old['fingerprint']} vs {cfg.fingerprint()}); expected an empty folder or the same "
                             f"config (choose a new --out)")
    else:
        atomic_write_json(stamp, {"fingerprint": cfg.fingerprint(), "config": cfg.content_fields()})
    records = out / "records"
    if records.is_symlink() or records.exists() and not records.is_dir():
        raise ShardError(records, "not a folder", f"the folder of records `oar preprocess` writes; {NOT_DELETED}")
    for path in our_entries(out):
        check_ours(path)
    records.mkdir(exist_ok=True)
    return out


def run(cfg: PreprocessConfig) -> dict:
    """Check the inputs and --out (nothing written yet), take the lock, write the shards and the manifest."""
    for d, what in ((cfg.rscan, "3RScan folder"), (cfg.ssg, "3DSSG_subset folder")):
        if not Path(d).is_dir():
            raise MissingFileError(d, "folder", f"the {what}")
    vocab = read_vocabulary(cfg.ssg)
    transforms = transforms_by_scan(read_3rscan_json(Path(cfg.rscan) / "3RScan.json"))
    plan = make_plan(cfg, vocab)
    out = Path(cfg.out)
    claim_folder(out)  # before anything is written, so a folder that is not ours stays as it was
    with owned_folder(out, "oar preprocess"):
        return write_shards(cfg, plan, vocab, transforms, prepare_out(cfg))


def write_shards(cfg: PreprocessConfig, plan: Plan, vocab, transforms: dict, out: Path) -> dict:
    """Every shard of the plan (finished ones kept), then the manifest; returns the manifest."""
    from joblib import Parallel
    from tqdm import tqdm

    from oar_data.manifest import build_manifest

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
                remove_ours(out / f"shard-{s:05d}.zarr")
            rec = {"inputs": inputs, **run_shard(cfg, plan, s, vocab, transforms, parallel, bar)}
            atomic_write_json(rec_path, rec)
            records.append(rec)
    bar.close()
    remove_stale(out, len(plan.shards))
    manifest = build_manifest(cfg, vocab, plan, records, out)
    atomic_write_json(out / "manifest.json", manifest)
    return manifest
