"""`oar export-graphs`: a checkpoint's predicted scene graphs, per observer frame, for downstream use.

Writes into ``out`` (layout in docs/export-format.md):
  graphs_<θ>.json   one per frame, the 3DSSG relationships layout plus scores (5-element rows);
  graphs.h5         dense probabilities and ground truth per frame and sub-graph, enough to recompute every metric;
  pictures/<θ>/<scan>_<sg>.png  with ``pictures``: a top-down drawing per sub-graph and frame.
Every file is written under a temporary name and renamed, so a kill never leaves a half-written export.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.schema import SPLITS

FORMAT_VERSION = 1
FORMATS = ("json", "h5")
H5_ARRAYS = {"obj_probs": "float32", "rel_probs": "float32", "edges": "int32", "object_ids": "int32",
             "gt_obj": "int16", "gt_rel": "uint8"}


def _numbers(text_or_seq, name: str) -> tuple:
    """"0,90" or (0, 90) -> (0, 90); integral values as int so file names read graphs_90.json."""
    parts = text_or_seq.split(",") if isinstance(text_or_seq, str) else list(text_or_seq)
    try:
        values = [float(p) for p in parts if str(p).strip() != ""]
    except ValueError:
        raise ValueError(f"ExportConfig.{name}: got {text_or_seq!r}, expected degrees such as '0,90,180,270'") from None
    if not values or len(set(values)) != len(values) or not all(np.isfinite(values)):
        raise ValueError(f"ExportConfig.{name}: got {text_or_seq!r}, expected distinct finite degrees, at least one")
    return tuple(int(v) if v.is_integer() else v for v in values)


@dataclass(frozen=True)
class ExportConfig:
    """``frames`` and ``formats`` also accept the CLI's comma-separated strings ("0,90", "json,h5")."""

    checkpoint: str
    shards: str
    out: str
    split: str = "validation"
    frames: tuple = (0, 90, 180, 270)
    threshold: float = 0.5
    formats: tuple = FORMATS
    pictures: bool = False
    max_arrows: int = 12           # predicted arrows per picture (top by score, `close by` left out)
    batch_size: int = 8
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "frames", _numbers(self.frames, "frames"))
        fmts = self.formats.split(",") if isinstance(self.formats, str) else list(self.formats)
        fmts = tuple(f.strip() for f in fmts if f.strip())
        if not set(fmts) <= set(FORMATS) or len(set(fmts)) != len(fmts):
            raise ValueError(f"ExportConfig.formats: got {self.formats!r}, expected distinct names from {FORMATS}")
        object.__setattr__(self, "formats", fmts)
        if self.split not in SPLITS:
            raise ValueError(f"ExportConfig.split: got {self.split!r}, expected one of {SPLITS}")
        if not 0.0 <= float(self.threshold) < 1.0:
            raise ValueError(f"ExportConfig.threshold: got {self.threshold!r}, expected 0 <= threshold < 1")
        for name in ("max_arrows", "batch_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"ExportConfig.{name}: got {getattr(self, name)!r}, expected a positive int")


def frame_tag(theta) -> str:
    """The frame's name in file names and HDF5 groups: "90", "-90", "22.5"."""
    return str(int(theta)) if float(theta).is_integer() else repr(float(theta))


def sg_name(item: dict) -> str:
    """``<scan>_<sg_number>``: (scan, sub-graph number) keys a sub-graph, as in the 3DSSG files."""
    return f"{item['scan']}_{item['sg_number']}"


class _Window:
    """Items [start, stop) of a ShardSet, for predict_items: the export predicts one batch at a time (with the
    same batch boundaries as a whole-set call, hence identical outputs) so the progress bar moves."""

    def __init__(self, shardset, start: int, stop: int):
        self.shardset, self.start, self.stop = shardset, start, min(stop, len(shardset))

    def __len__(self) -> int:
        return self.stop - self.start

    def item(self, i: int, theta: float = 0) -> dict:
        return self.shardset.item(self.start + i, theta)


def predicted_rows(item: dict, relationships: tuple[str, ...], threshold: float) -> list[list]:
    """[subject_id, object_id, rel_idx, name, score] for every predicate with probability > threshold.

    Edge order, then predicate column; column c is rel_idx c + 1 (relationships.txt line).
    """
    ids = np.asarray(item["object_ids"])
    edge, col = np.nonzero(np.asarray(item["rel_probs"]) > threshold)
    rows = []
    for e, c in zip(edge.tolist(), col.tolist()):
        s, o = item["edges"][e]
        rows.append([int(ids[s]), int(ids[o]), c + 1, relationships[c + 1], float(item["rel_probs"][e, c])])
    return rows


def json_entry(item: dict, classes: tuple[str, ...], relationships: tuple[str, ...], threshold: float) -> dict:
    """One ``scans`` entry: "split" is the 3DSSG sub-graph number; "set" is train/validation."""
    probs = np.asarray(item["obj_probs"])
    pred = probs.argmax(axis=1)
    ids = [str(int(i)) for i in item["object_ids"]]
    return {"scan": item["scan"], "split": int(item["sg_number"]), "set": item["split"],
            "frame": int(item["theta"]) if float(item["theta"]).is_integer() else float(item["theta"]),
            "objects": {i: classes[p] for i, p in zip(ids, pred.tolist())},
            "object_scores": {i: float(probs[k, p]) for k, (i, p) in enumerate(zip(ids, pred.tolist()))},
            "relationships": predicted_rows(item, relationships, threshold)}


def write_h5_item(frame_group, item: dict, index: int) -> None:
    """One sub-graph's dense arrays and attributes under ``frame_group/<scan>_<sg_number>``."""
    g = frame_group.create_group(sg_name(item))
    for key, dtype in H5_ARRAYS.items():
        g.create_dataset(key, data=np.asarray(item[key]).astype(dtype, copy=False))
    g.attrs.update({"scan": item["scan"], "split": int(item["sg_number"]), "set": item["split"],
                    "frame": float(item["theta"]), "cardinal": bool(item["cardinal"]), "index": index})


def read_h5_items(path: str | os.PathLike, frame) -> list[dict]:
    """The items of one frame of graphs.h5, in export order, as predict_items returns them (minus points)."""
    import h5py

    from oar_data.errors import ShardError

    with h5py.File(path, "r") as f:
        if f.attrs.get("format_version") != FORMAT_VERSION:
            raise ShardError(path, f"format_version {f.attrs.get('format_version')}", f"{FORMAT_VERSION}")
        tag = frame_tag(frame)
        if tag not in f:
            raise ShardError(path, f"frame {tag}", f"one of the exported frames {list(f)}")
        out = []
        for g in f[tag].values():
            item = {key: g[key][()] for key in H5_ARRAYS}
            item.update(scan=str(g.attrs["scan"]), sg_number=int(g.attrs["split"]), split=str(g.attrs["set"]),
                        theta=frame, cardinal=bool(g.attrs["cardinal"]))
            out.append(item)
        return out


def _write_json(path: Path, entries: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump({"scans": entries}, f)
    os.replace(tmp, path)


def _open_h5(path: Path, cfg: ExportConfig, ck: dict):
    import h5py

    f = h5py.File(path.with_name(path.name + ".tmp"), "w", track_order=True)
    f.attrs.update({"format_version": FORMAT_VERSION, "classes": list(ck["classes"]),
                    "relationships": list(ck["relationships"]), "set": cfg.split, "threshold": float(cfg.threshold),
                    "frames": [frame_tag(t) for t in cfg.frames], "checkpoint": str(cfg.checkpoint),
                    "shards": str(cfg.shards), "model_cfg": json.dumps(ck.get("model_cfg", {}))})
    return f


def _check_vocabulary(cfg: ExportConfig, shardset, ck: dict) -> None:
    """Predicate columns mean nothing if the checkpoint and the shards disagree on the names."""
    from oar_data.errors import ShardError

    if tuple(ck["relationships"][1:]) != tuple(shardset.predicates):
        raise ShardError(cfg.shards, f"predicates {list(shardset.predicates)}",
                         f"the checkpoint's predicates {list(ck['relationships'][1:])} ({cfg.checkpoint})")
    if len(shardset) == 0:
        raise ValueError(f"{cfg.shards}: no {cfg.split} sub-graphs; expected shards made with --split "
                         f"{cfg.split} or all")


def _export_frame(model, shardset, theta, cfg: ExportConfig, ck: dict, h5, bar) -> tuple[list[dict], list[str]]:
    """Predict one frame batch by batch; write its HDF5 groups and pictures. Returns (JSON entries, PNG paths)."""
    from pipelines.graph_pictures import draw_subgraph
    from pipelines.predict import predict_items

    classes, rels, tag = tuple(ck["classes"]), tuple(ck["relationships"]), frame_tag(theta)
    frame_group = h5.create_group(tag, track_order=True) if h5 is not None else None
    if frame_group is not None:
        frame_group.attrs["theta"] = float(theta)
    entries, pictures = [], []
    for start in range(0, len(shardset), cfg.batch_size):
        window = _Window(shardset, start, start + cfg.batch_size)
        for item in predict_items(model, window, theta, cfg.batch_size, keep_points=cfg.pictures):
            if frame_group is not None:
                write_h5_item(frame_group, item, len(entries))
            entries.append(json_entry(item, classes, rels, cfg.threshold))
            if cfg.pictures:
                pictures.append(str(Path(cfg.out) / "pictures" / tag / f"{sg_name(item)}.png"))
                draw_subgraph(item, classes, rels[1:], cfg.threshold, pictures[-1], cfg.max_arrows)
            bar.update(1)
    return entries, pictures


def run(cfg: ExportConfig) -> dict:
    """Export every sub-graph of ``cfg.split`` in every frame. Returns the written paths:
    {"json": {tag: path}, "h5": path or None, "pictures": [paths], "n_subgraphs": int}."""
    from tqdm import tqdm

    from oar_data.stream import ShardSet
    from pipelines.checkpoint import load_model

    model, ck = load_model(cfg.checkpoint)
    shardset = ShardSet(cfg.shards, cfg.split)
    _check_vocabulary(cfg, shardset, ck)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    h5 = _open_h5(out / "graphs.h5", cfg, ck) if "h5" in cfg.formats else None
    written = {"json": {}, "h5": None, "pictures": [], "n_subgraphs": len(shardset)}
    bar = tqdm(total=len(shardset) * len(cfg.frames), desc="export", unit="sub-graph", disable=not cfg.progress)
    try:
        for theta in cfg.frames:
            entries, pictures = _export_frame(model, shardset, theta, cfg, ck, h5, bar)
            written["pictures"] += pictures
            if "json" in cfg.formats:
                path = out / f"graphs_{frame_tag(theta)}.json"
                _write_json(path, entries)
                written["json"][frame_tag(theta)] = str(path)
    finally:
        bar.close()
        if h5 is not None:
            h5.close()
    if h5 is not None:
        os.replace(out / "graphs.h5.tmp", out / "graphs.h5")
        written["h5"] = str(out / "graphs.h5")
    return written
