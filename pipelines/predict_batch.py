"""`oar predict` on many scans in one call: ``--scan A --scan B ...`` or a folder of scan folders.

The model is read once; each scan is predicted as a single `oar predict` would predict it (the same function,
pipelines.predict_scan.predict_one) into ``out/<scan id>/`` (graph.json, graph.h5, the pictures). ``out/predict.json``
records every scan: "done" with its options, objects and time, or "failed" with the reason, the rest going on. It is
rewritten (atomically) after each scan, so a killed call loses at most the scan it was on, and a rerun of the same
command skips the scans recorded done with the same options whose outputs are there; failed scans are tried again.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from oar_data.atomic import write_json
from oar_data.errors import OARError
from oar_data.folders import owned_folder
from oar_data.layout import ALIGNED, GRAPH_H5, GRAPH_JSON, PREDICT_RECORD, SEMSEG, UNALIGNED

RECORD = PREDICT_RECORD
SINGLE_SCAN_OPTIONS = ("instances", "labels", "objects", "pose", "look_at", "observer", "rscan_json")


def is_scan_folder(path: Path) -> bool:
    """A folder that is a scan itself: a ScanNet scene, or one holding a 3RScan scan's files."""
    from oar_data.scannet import scene_id

    return path.is_dir() and (scene_id(path) is not None or any((path / n).is_file()
                                                                 for n in (ALIGNED, UNALIGNED, SEMSEG)))


def scan_folders(path: Path) -> list[Path] | None:
    """The scan folders inside ``path`` (sorted by name) when it is a folder of scans, not a scan itself; else
    None."""
    if not path.is_dir() or is_scan_folder(path):
        return None
    found = sorted((d for d in path.iterdir() if is_scan_folder(d)), key=lambda d: d.name)
    return found or None


def expand_scans(scan) -> list[Path] | None:
    """What --scan names: None for one scan (written straight into --out, as always); else every scan, each folder
    of scans replaced by the scans inside it."""
    given = [scan] if isinstance(scan, str) else list(scan)
    out, expanded = [], False
    for s in given:
        inner = scan_folders(Path(s))
        expanded |= inner is not None
        out.extend(inner if inner is not None else [Path(s)])
    return None if len(given) == 1 and not expanded else out


def options_of(cfg) -> dict:
    """What makes a scan's result: a scan recorded done with other options is predicted again."""
    st = os.stat(cfg.checkpoint)
    return {"checkpoint": os.path.abspath(cfg.checkpoint), "checkpoint_bytes": st.st_size,
            "checkpoint_mtime_ns": st.st_mtime_ns, "yaw": list(cfg.yaw) if cfg.yaw else None,
            "heading": None if cfg.heading is None else str(cfg.heading), "threshold": float(cfg.threshold),
            "seed": cfg.seed, "context": cfg.context, "frame_average": cfg.frame_average, "pictures": cfg.pictures}


def read_record(path: Path) -> dict:
    """The scans of an earlier call's predict.json (none when it is missing or unreadable: those are redone)."""
    from oar_data.jsonio import load_json

    if not path.is_file():
        return {}
    try:
        data = load_json(path)
    except OARError:
        return {}
    scans = data.get("scans") if isinstance(data, dict) else None
    return {k: v for k, v in scans.items() if isinstance(v, dict)} if isinstance(scans, dict) else {}


def _resolve(paths: list[Path]) -> list[tuple[Path, object]]:
    """(path, ScanSource or the error's text) per scan; two scans of one id are refused before any work."""
    from pipelines.inputs.scan_input import ScanRequest, resolve_source

    out, seen = [], {}
    for p in paths:
        try:
            src = resolve_source(ScanRequest(str(p)))
        except (OARError, ValueError) as e:
            out.append((p, str(e)))
            continue
        if src.scan_id in seen:
            raise ValueError(f"--scan {p}: scan id {src.scan_id} is also {seen[src.scan_id]}: expected scans of "
                             "distinct ids (each is written to --out/<scan id>/)")
        seen[src.scan_id] = p
        out.append((p, src))
    return out


def run(cfg) -> dict:
    """`oar predict`: one scan as pipelines.predict_scan.run predicts it (its result), else every scan into
    ``out/<scan id>/``: {"out", "record", "done", "skipped" (ids), "failed" ({id or path: reason}), "n_scans",
    "device", "timing" ({"setup", "total"} seconds)}."""
    from tqdm import tqdm

    from pipelines import predict_scan
    from pipelines.inputs.scan_input import ScanRequest

    scans = expand_scans(cfg.scan)
    if scans is None:
        return predict_scan.run(cfg)
    load, plan, predict_one = predict_scan.load, predict_scan.plan, predict_scan.predict_one
    t0 = time.perf_counter()
    given = [f"--{n.replace('_', '-')}" for n in SINGLE_SCAN_OPTIONS if getattr(cfg, n) is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: expected none with several scans (they name one scan's files, "
                         "objects or pose): predict that scan alone")
    out = Path(cfg.out)
    options = options_of(cfg)
    res = {"out": str(out), "record": str(out / RECORD), "done": [], "skipped": [], "failed": {},
           "n_scans": len(scans), "device": None}
    with owned_folder(out, "oar predict"):
        record = read_record(out / RECORD)
        sources = _resolve(scans)
        todo = []
        for path, src in sources:
            key = src.scan_id if not isinstance(src, str) else str(path)
            old = record.get(key, {})
            if (not isinstance(src, str) and old.get("status") == "done" and old.get("options") == options
                    and all((out / key / n).is_file() for n in (GRAPH_JSON, GRAPH_H5))):
                res["skipped"].append(key)
            else:
                todo.append((key, path, src))
        loaded = load(cfg) if any(not isinstance(s, str) for _, _, s in todo) else None
        res["device"] = loaded.device if loaded else None
        setup = time.perf_counter() - t0
        bar = tqdm(todo, desc="predict", unit="scan", disable=not cfg.progress)
        for key, path, src in bar:
            bar.set_postfix_str(key)
            t = time.perf_counter()
            try:
                if isinstance(src, str):
                    raise ValueError(src)  # its resolution failed: recorded like any other failure
                observers, pictures, paths = plan(cfg, src, out / key)
                one = predict_one(cfg, ScanRequest(str(path)), src, loaded, observers, pictures, paths, False)
                record[key] = {"scan": str(path), "status": "done", "options": options,
                               "n_objects": one["n_objects"], "frames": one["frames"],
                               "unmapped_labels": one["unmapped_labels"], "seconds": time.perf_counter() - t}
                res["done"].append(key)
            except (OARError, ValueError) as e:  # a bad scan; anything else (a bug, Ctrl-C) stops the call
                record[key] = {"scan": str(path), "status": "failed", "reason": str(e)}
                res["failed"][key] = str(e)
            write_json(out / RECORD, {"scans": record}, indent=1)
        bar.close()
    res["timing"] = {"setup": setup, "total": time.perf_counter() - t0}
    return res
