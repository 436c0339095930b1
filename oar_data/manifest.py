"""manifest.json: what a shard folder holds, written last, read first by every consumer."""
from __future__ import annotations

import os
import re
from pathlib import Path

from oar_data.consistency import merge_counts, summarize
from oar_data.errors import MissingFileError, ShardError
from oar_data.hashing import digest
from oar_data.ids import SCAN_ID_FORM, is_scan_id
from oar_data.jsonio import load_json
from oar_data.layout import MANIFEST, RECORDS_DIR, RECORDS_GLOB, RULE_FILE, SHARD_NAME, record_name, record_shard
from oar_data.rule_labels import RULE_ANGLES
from oar_data.schema import RULE_ARRAY, SCHEMA_VERSION, SPLITS, present
from oar_data.types import DIRECTIONAL

# What manifest.json says under "rule_labels" when the shards hold the rule's directional labels at every 15°.
RULE_ENTRY = {"array": RULE_ARRAY, "angles": list(RULE_ANGLES), "predicates": list(DIRECTIONAL),
              "source": f"<ssg>/{RULE_FILE}"}


def optional_arrays(manifest: dict) -> tuple[str, ...]:
    """The optional arrays the folder's shards hold, by what its (checked) manifest says."""
    return (RULE_ARRAY,) if "rule_labels" in manifest else ()


def build_manifest(cfg, vocab, plan, records: list[dict], out: Path) -> dict:
    keys = ("name", "S", "K", "E", "bytes", "checksum", "scans")
    shards = [{k: r[k] for k in keys} | {"split_counts": r["split_counts"]}
              for r in records if r.get("name")]
    timing = {k: sum(r["timing"][k] for r in records) for k in ("parse", "sample", "descriptors", "write")}
    return {
        "schema_version": SCHEMA_VERSION,
        "config": cfg.content_fields(), "config_hash": cfg.fingerprint(),
        "classes": list(vocab.classes), "relationships": list(vocab.relationships),
        "splits": list(SPLITS),
        "arrays": {a.name: {"dtype": a.dtype, "axis": a.axis, "tail": list(a.tail), "doc": a.doc}
                   for a in present([RULE_ARRAY] if plan.rule_labels else [])},
        **({"rule_labels": RULE_ENTRY} if plan.rule_labels else {}),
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


SHA256 = re.compile(r"[0-9a-f]{64}")
REWRITE_MANIFEST = "rerun `oar preprocess` with the same --out to rewrite manifest.json"


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _strings(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


# Top-level keys every consumer reads: (check, what is expected).
TOP = {
    "config": (lambda v: isinstance(v, dict) and isinstance(v.get("points"), int) and not isinstance(v["points"], bool)
               and v["points"] >= 1, "an object with the preprocessing config (points: an integer >= 1)"),
    "config_hash": (lambda v: isinstance(v, str) and v != "", "the config's fingerprint (a string)"),
    "classes": (lambda v: _strings(v) and len(v) > 0, "a list of class names"),
    "relationships": (lambda v: _strings(v) and len(v) > 1, "a list of predicate names (after 'none')"),
    "splits": (lambda v: v == list(SPLITS), f"{list(SPLITS)}"),
    "shards": (lambda v: isinstance(v, list), "a list of shard records"),
}
# Keys of each shard record.
SHARD = {
    "name": (lambda v: isinstance(v, str) and SHARD_NAME.fullmatch(v) is not None,
             "a shard folder name shard-NNNNN.zarr"),
    "S": (_count, "a count >= 0 (sub-graphs)"), "K": (_count, "a count >= 0 (objects)"),
    "E": (_count, "a count >= 0 (edges)"), "bytes": (_count, "a size in bytes >= 0"),
    "checksum": (lambda v: isinstance(v, str) and SHA256.fullmatch(v) is not None,
                 "a sha256 (64 lowercase hex digits)"),
    "scans": (lambda v: isinstance(v, list) and all(is_scan_id(x) for x in v), f"a list of scan ids ({SCAN_ID_FORM})"),
    "split_counts": (lambda v: isinstance(v, dict) and set(v) <= set(SPLITS) and all(_count(n) for n in v.values()),
                     f"an object of counts >= 0 per split, keys among {list(SPLITS)}"),
}


def check_keys(path: Path, obj: dict, where: str, table: dict) -> None:
    """Every key of ``table`` is in ``obj`` and passes its check; else ShardError naming ``path`` and the key."""
    for key, (ok, what) in table.items():
        item = f"{where}{key}"
        if key not in obj:
            raise ShardError(path, f"{item} missing", f"{what} ({REWRITE_MANIFEST})")
        if not ok(obj[key]):
            shown = repr(obj[key])
            raise ShardError(path, f"{item} = {shown if len(shown) <= 80 else shown[:77] + '...'}",
                             f"{what} ({REWRITE_MANIFEST})")


def check_manifest(path: Path, m) -> None:
    """The keys and types the readers use (see TOP and SHARD), and per shard split counts that add up to S."""
    if not isinstance(m, dict):
        raise ShardError(path, "top level", f"a JSON object ({REWRITE_MANIFEST})")
    if m.get("schema_version") != SCHEMA_VERSION:
        raise ShardError(path, f"schema version {m.get('schema_version')}",
                         f"schema version {SCHEMA_VERSION} (this oar)")
    check_keys(path, m, "", TOP)
    if "rule_labels" in m and m["rule_labels"] != RULE_ENTRY:
        shown = repr(m["rule_labels"])
        raise ShardError(path, f"rule_labels = {shown if len(shown) <= 80 else shown[:77] + '...'}",
                         f"{RULE_ENTRY} (this oar's layout of the rule labels) ({REWRITE_MANIFEST})")
    names = set()
    for i, sh in enumerate(m["shards"]):
        if not isinstance(sh, dict):
            raise ShardError(path, f"shards[{i}]", f"a shard record (an object) ({REWRITE_MANIFEST})")
        check_keys(path, sh, f"shards[{i}].", SHARD)
        if sum(sh["split_counts"].values()) != sh["S"]:
            raise ShardError(path, f"shards[{i}].split_counts = {sh['split_counts']}",
                             f"counts adding up to S = {sh['S']} ({REWRITE_MANIFEST})")
        if sh["name"] in names:
            raise ShardError(path, f"shards[{i}].name = {sh['name']!r}",
                             f"a name no other shard record has ({REWRITE_MANIFEST})")
        names.add(sh["name"])


def data_digest(m: dict) -> str:
    """What a shard folder holds, by content: a digest of its config hash and every shard's checksum, the same on
    any machine and different for shards of other scans made with the same options. Runs, evaluation groups and
    experiment records identify their data by it (`oar inspect` shows it)."""
    return digest({"config_hash": m["config_hash"], "shards": [s.get("checksum") for s in m["shards"]]})


def read_manifest(root: str | os.PathLike) -> dict:
    """The manifest of a shard folder, checked (check_manifest): a schema version it does not know, a key missing
    or of the wrong type raise ShardError naming manifest.json and the key."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise MissingFileError(path, "manifest",
                               "a shard folder written by `oar preprocess` (manifest.json is written last)")
    m = load_json(path, ShardError)
    check_manifest(path, m)
    check_against_records(Path(root), m)
    check_all_listed(Path(root), m)
    return m


def check_all_listed(root: Path, m: dict) -> None:
    """Every shard the folder holds is listed: a shard folder ``shard-N.zarr``, or a record ``records/shard-N.json``
    of a written shard (its ``name`` not null: a shard whose scans all failed has a record and no shard), that the
    manifest leaves out is a ShardError naming them. A manifest listing 4 of 6 shards would otherwise be read as
    the whole folder, and train and evaluate would quietly use a part of the data."""
    listed = {sh["name"] for sh in m["shards"]}
    unlisted = {p.name for p in root.iterdir() if SHARD_NAME.fullmatch(p.name)} - listed
    for record in (root / RECORDS_DIR).glob(RECORDS_GLOB):
        name = record_shard(record.name)
        if name in listed or name in unlisted or not SHARD_NAME.fullmatch(name):
            continue
        rec = load_json(record, ShardError)
        if isinstance(rec, dict) and rec.get("name") is not None:
            unlisted.add(name)
    if unlisted:
        names = sorted(unlisted)
        raise ShardError(root / MANIFEST, f"shards: {len(listed)} listed; not {', '.join(names)}",
                         f"every shard the folder holds ({len(listed) + len(names)}: its shard-N.zarr folders and the "
                         f"records/ of written shards) ({REWRITE_MANIFEST})")


def check_against_records(root: Path, m: dict) -> None:
    """Each shard's scan list (outside its checksummed bytes: sg_scan indexes it) as its record
    ``records/shard-N.json``, written with the shard, has it; else ShardError naming both. A folder copied without
    its records is not checked."""
    for i, sh in enumerate(m["shards"]):
        record = root / RECORDS_DIR / record_name(sh["name"])
        if not record.is_file():
            continue
        rec = load_json(record, ShardError)
        if isinstance(rec, dict) and rec.get("scans") != sh["scans"]:
            raise ShardError(root / MANIFEST, f"shards[{i}].scans",
                             f"the scan list of {record}, written with the shard (sub-graphs index it: another order "
                             f"would give them other scans' ids) ({REWRITE_MANIFEST})")
