"""`oar preprocess`: 3RScan + 3DSSG -> zarr shards (see oar_data.schema) and manifest.json.

The plan (``preprocess_plan``, deterministic, before any parsing) says which scans go into which shard. Per shard:
convert its scans in parallel, write the shard under a temporary name, rename, then write its record. A rerun
skips shards whose record exists with the same inputs and no failed scan; it redoes the others and removes shards
numbered beyond the plan. What may be written, replaced or removed in --out: ``preprocess_folder``.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from oar_data.atomic import write_json
from oar_data.consistency import count_consistency
from oar_data.convert import convert_scan, process_peak_rss_mb
from oar_data.errors import MissingFileError
from oar_data.folders import owned_folder
from oar_data.hashing import digest
from oar_data.layout import MANIFEST, RECORDS_DIR, RSCAN_JSON, record_name, shard_name
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.schema import SPLITS, present
from oar_data.signals import workers_ignore_sigint
from oar_data.vocab import read_vocabulary
from pipelines.inputs.preprocess_folder import claim_folder, finished_record, prepare_out, remove_ours, remove_stale
from pipelines.inputs.preprocess_plan import ShardPlan, make_plan, shard_inputs_hash
from pipelines.training.checkpoint import MAX_N_POINTS

# Its semseg.v2.json segments and the object ids of its PLY disagree; the anchor codebases skip it too.
KNOWN_BAD = ("fa79392f-7766-2d5c-869a-f5d6cfb62fc6",)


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
        # Above: the checkpoints' bound (pipelines.training.checkpoint.MAX_N_POINTS). The shards' points per object
        # become the model's n_points, and every object's points, neighbourhoods and features grow with it (2,000,000
        # would need tens of GB for a few objects); a checkpoint asking for more is refused when loaded, so shards of
        # more would cost a preprocess and a training whose result nothing can read.
        if (not isinstance(self.points, int) or isinstance(self.points, bool) or self.points < 1
                or self.points > MAX_N_POINTS):
            raise ValueError(f"preprocess: points = {self.points!r} (--points); expected an integer from 1 to "
                             f"{MAX_N_POINTS} points per object (the memory of every object grows with it, and a "
                             f"checkpoint of more than {MAX_N_POINTS} is refused)")
        if self.seed < 0:
            raise ValueError(f"preprocess: seed = {self.seed}; expected an integer >= 0")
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
        """The content fields' digest: the folder's stamp and the manifest's config_hash."""
        return digest(self.content_fields())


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

    tasks = (delayed(convert_scan)(cfg.rscan, plan.jobs[k], vocab, transforms, cfg.points, cfg.seed)
             for k in plan.shards[s])
    # The first tasks are sent here, which starts the workers (loky starts them on a submit): Ctrl-C stops the
    # main process, which ends them, so they ignore it (none prints a traceback or dies leaving the pool waiting).
    with workers_ignore_sigint():
        outputs = parallel(tasks)
    results = []
    for res in outputs:
        results.append(res)
        bar.update(1)
    return write_converted(cfg, s, results, vocab)


def write_converted(cfg, s: int, results: list, vocab) -> dict:
    """Shard ``s`` of ``results`` (converted scans, oar_data.convert.ScanResult: those with sub-graphs go in, the
    others are its failed ones) written into cfg.out; returns its record, less the inputs hash."""
    from oar_data.shard_io import write_shard

    ok = [r for r in results if r.error is None and r.subgraphs]
    scans = [r.scan_id for r in ok]
    timing = {k: sum(r.timing[k] for r in results) for k in ("parse", "sample", "descriptors")}
    t0 = time.perf_counter()
    arrays = concat(ok, {sc: i for i, sc in enumerate(scans)}) if ok else None
    name = shard_name(s)
    info = write_shard(Path(cfg.out) / name, arrays, cfg.points, cfg.compressor) if ok else {}
    timing["write"] = time.perf_counter() - t0
    failed = [{"scan": r.scan_id, "reason": r.error or "no sub-graph with 2 or more objects"}
              for r in results if r.error is not None or not r.subgraphs]
    return {"name": name if ok else None, **info, "scans": scans, "failed": failed,
            "skipped": [m for r in results for m in r.skipped], "timing": timing,
            "peak_rss_mb": {"converting": max(r.peak_rss_mb for r in results), "writing": process_peak_rss_mb()},
            **(shard_stats(arrays, vocab) if ok else {})}


def write_manifest(cfg: PreprocessConfig, vocab, plan: ShardPlan, records: list[dict], out: Path) -> dict:
    """The manifest of the shards of ``records``, written last: a folder that has one is complete."""
    from oar_data.manifest import build_manifest

    manifest = build_manifest(cfg, vocab, plan, records, out)
    atomic_write_json(out / MANIFEST, manifest)
    return manifest


def run(cfg: PreprocessConfig) -> dict:
    """Check the inputs and --out (nothing written yet), take the lock, write the shards and the manifest."""
    for d, what in ((cfg.rscan, "3RScan folder"), (cfg.ssg, "3DSSG_subset folder")):
        if not Path(d).is_dir():
            raise MissingFileError(d, "folder", f"the {what}")
    vocab = read_vocabulary(cfg.ssg)
    transforms = transforms_by_scan(read_3rscan_json(Path(cfg.rscan) / RSCAN_JSON))
    plan = make_plan(cfg, vocab)
    out = Path(cfg.out)
    claim_folder(out)  # before anything is written, so a folder that is not ours stays as it was
    with owned_folder(out, "oar preprocess"):
        return write_shards(cfg, plan, vocab, transforms, prepare_out(cfg))


def write_shards(cfg: PreprocessConfig, plan: ShardPlan, vocab, transforms: dict, out: Path) -> dict:
    """Every shard of the plan (finished ones kept), then the manifest; returns the manifest."""
    from joblib import Parallel
    from tqdm import tqdm

    (out / MANIFEST).unlink(missing_ok=True)  # a manifest means a complete folder: it is written last
    records = []
    bar = tqdm(total=len(plan.jobs), unit="scan", desc="preprocess", disable=not cfg.progress, smoothing=0.1)
    with Parallel(n_jobs=cfg.jobs, return_as="generator") as parallel:
        for s in range(len(plan.shards)):
            rec_path = out / RECORDS_DIR / record_name(shard_name(s))
            inputs = shard_inputs_hash(plan, s, vocab, transforms)
            rec = finished_record(out, rec_path, inputs)
            if rec is not None:
                records.append(rec)
                bar.update(len(plan.shards[s]))
                continue
            if (out / shard_name(s)).exists():  # no record, other inputs, or failures: redo it
                remove_ours(out / shard_name(s))
            rec = {"inputs": inputs, **run_shard(cfg, plan, s, vocab, transforms, parallel, bar)}
            atomic_write_json(rec_path, rec)
            records.append(rec)
    bar.close()
    remove_stale(out, len(plan.shards))
    return write_manifest(cfg, vocab, plan, records, out)
