"""manifest.json: what a shard folder holds, written last, read first by every consumer."""
from __future__ import annotations

import json
import os
from pathlib import Path

from oar_data.consistency import merge_counts, summarize
from oar_data.errors import MissingFileError, ShardError
from oar_data.schema import ARRAYS, SCHEMA_VERSION, SPLITS


def build_manifest(cfg, vocab, plan, records: list[dict], out: Path) -> dict:
    shards = [{k: r[k] for k in ("name", "S", "K", "E", "bytes", "checksum", "scans")} | {"split_counts": r["split_counts"]}
              for r in records if r.get("name")]
    timing = {k: sum(r["timing"][k] for r in records) for k in ("parse", "sample", "descriptors", "write")}
    return {
        "schema_version": SCHEMA_VERSION,
        "config": cfg.content_fields(), "config_hash": cfg.fingerprint(),
        "classes": list(vocab.classes), "relationships": list(vocab.relationships),
        "splits": list(SPLITS),
        "arrays": {a.name: {"dtype": a.dtype, "axis": a.axis, "tail": list(a.tail), "doc": a.doc} for a in ARRAYS},
        **summarize(merge_counts([r["consistency"] for r in records if r.get("consistency")])),
        "shards": shards,
        "n_subgraphs": sum(s["S"] for s in shards), "n_objects": sum(s["K"] for s in shards),
        "n_edges": sum(s["E"] for s in shards),
        "predicate_counts": {n: sum(r["predicate_counts"][n] for r in records if r.get("name"))
                             for n in vocab.predicates},
        "failed": [f for r in records for f in r["failed"]],
        "skipped_objects": [m for r in records for m in r["skipped"]],
        "dropped": plan.dropped,
        "timing_s": timing,
        # Peak resident memory (MiB) of the processes that converted scans (the joblib workers, or this process
        # with --jobs 1) and of the one that wrote shards; over every record, so a resumed run keeps the earlier peak.
        "peak_rss_mb": {k: max((r.get("peak_rss_mb", {}).get(k, 0.0) for r in records), default=0.0)
                        for k in ("converting", "writing")},
    }


def read_manifest(root: str | os.PathLike) -> dict:
    """The manifest of a shard folder; refuses a schema version it does not know, naming both."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise MissingFileError(path, "manifest", "a shard folder written by `oar preprocess` (manifest.json is written last)")
    try:
        m = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ShardError(path, f"line {e.lineno}: {e.msg}", "valid JSON") from None
    if m.get("schema_version") != SCHEMA_VERSION:
        raise ShardError(path, f"schema version {m.get('schema_version')}", f"schema version {SCHEMA_VERSION} (this oar)")
    return m
