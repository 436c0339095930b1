"""The output folder of `oar preprocess`, the user's disk: what oar writes there, and what it may replace.

--out must be absent, empty or a folder this stage wrote (its config.json stamp: the config and its digest). Inside
it only what oar writes (shard folders as zarr writes them, records, temporaries a killed run left) is replaced or
removed; anything else under oar's names is refused, naming it, before anything is deleted. One run at a time
holds ``<out>/.lock`` (oar_data.folders.owned_folder). A shard is finished when its record says so
(``finished_record``).
"""
from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

from oar_data.atomic import write_json
from oar_data.errors import ShardError
from oar_data.folders import LOCK, is_our_lock
from oar_data.hashing import digest
from oar_data.jsonio import load_json
from oar_data.layout import MANIFEST, OUR_RECORD, OUR_SHARD, RECORDS_DIR, SHARD_STAMP
from oar_data.schema import ARRAYS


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
SHARD_DIR, RECORD = OUR_SHARD, OUR_RECORD
OUR_TEMPS = (SHARD_STAMP + ".tmp", MANIFEST + ".tmp")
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
    if path.parent.name == RECORDS_DIR:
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
    records = out / RECORDS_DIR
    top = [p for p in out.iterdir() if SHARD_DIR.fullmatch(p.name) or p.name in OUR_TEMPS + (MANIFEST,)]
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
    path = out / SHARD_STAMP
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
            and stamp.get("fingerprint") == digest(stamp["config"])):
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
                   if not (p.name == LOCK and is_our_lock(p) or p.name == SHARD_STAMP + ".tmp" and p.is_file()))
    if not names:
        return
    if not (out / SHARD_STAMP).exists():
        shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
        raise ShardError(out, f"holds {shown} and no config.json of `oar preprocess`",
                         "an empty folder, or one that `oar preprocess` wrote (it replaces and deletes files in --out, "
                         "so it uses no other folder): choose a new --out, or move these files away")
    read_stamp(out)


def prepare_out(cfg) -> Path:
    """With the lock held, for a PreprocessConfig ``cfg``: the stamp (written in a new folder; in an old one, the
    same config required) and a check that everything under oar's names is oar's, before any of it is replaced or
    removed."""
    out = Path(cfg.out)
    claim_folder(out)
    stamp = out / SHARD_STAMP
    if stamp.exists():
        old = read_stamp(out)
        if old["fingerprint"] != cfg.fingerprint():
            raise ValueError(f"{out}: holds shards of another preprocessing config (fingerprint "
                             f"{old['fingerprint']} vs {cfg.fingerprint()}); expected an empty folder or the same "
                             f"config (choose a new --out)")
    else:
        write_json(stamp, {"fingerprint": cfg.fingerprint(), "config": cfg.content_fields()}, indent=1)
    records = out / RECORDS_DIR
    if records.is_symlink() or records.exists() and not records.is_dir():
        raise ShardError(records, "not a folder", f"the folder of records `oar preprocess` writes; {NOT_DELETED}")
    for path in our_entries(out):
        check_ours(path)
    records.mkdir(exist_ok=True)
    return out
