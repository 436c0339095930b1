"""`oar export-graphs`: a checkpoint's predicted scene graphs, per observer frame, for downstream use.

Writes into ``out`` (layout in docs/export-format.md):
  graphs_<θ>.json   one per frame, the 3DSSG relationships layout plus scores (5-element rows);
  graphs.h5         dense probabilities and ground truth per frame and sub-graph, enough to recompute every metric;
  pictures/<θ>/<scan>_<sg>.png  with ``pictures``: a top-down drawing per sub-graph and frame.
Nothing is written before every check has passed (checkpoint against shards, every sub-graph name that becomes a
path or an HDF5 group, every path inside ``out``). Every output is written under its temporary name
(``<name>.tmp``, oar_data.atomic) and all are renamed onto their final names together at the end: an interrupted
or failed export (Ctrl-C, a full disk) leaves neither a final-named file of its own nor a temporary.
"""
from __future__ import annotations

import json
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.atomic import atomic_path, check_file_targets, dumps, make_dirs, names_full_disk, remove, remove_empty
from oar_data.errors import FolderError, ShardError
from oar_data.folders import owned_folder
from oar_data.frames import CARDINAL
from oar_data.ids import check_scan_id
from oar_data.layout import (
    EXPORT_H5,
    EXPORT_JSON,
    MANIFEST,
    PICTURE_SUFFIX,
    PICTURES_DIR,
    export_json,
    picture_file,
)
from oar_data.schema import SPLITS
from pipelines.graphs.graph_format import (
    file_attrs,
    frame_tag,
    json_entry,
    open_memory_h5,
    save_memory_h5,
    write_h5_item,
)

FORMATS = ("json", "h5")


def _numbers(text_or_seq, name: str) -> tuple:
    """"0,90" or (0, 90) -> (0, 90); integral values as int so file names read graphs_90.json."""
    parts = text_or_seq.split(",") if isinstance(text_or_seq, str) else list(text_or_seq)
    try:
        values = [float(p) for p in parts if str(p).strip() != ""]
    except ValueError:
        raise ValueError(f"ExportConfig.{name}: got {text_or_seq!r}, expected degrees such as '0,90,180,270'") from None
    if not values or len(set(values)) != len(values) or not all(np.isfinite(values)) \
            or max(abs(v) for v in values) > 360:
        raise ValueError(f"ExportConfig.{name}: got {text_or_seq!r}, expected distinct degrees from -360 to 360, at "
                         "least one")
    return tuple(int(v) if v.is_integer() else v for v in values)


@dataclass(frozen=True)
class ExportConfig:
    """``frames`` and ``formats`` also accept the CLI's comma-separated strings ("0,90", "json,h5")."""

    checkpoint: str
    shards: str
    out: str
    split: str = "validation"
    frames: tuple = CARDINAL
    threshold: float = 0.5
    formats: tuple = FORMATS
    pictures: bool = False
    max_arrows: int = 12           # predicted arrows per picture (top by score, `close by` left out)
    batch_size: int = 8
    threads: int = 0               # torch threads (0: the CPUs this process may use)
    device: str = "auto"           # auto | cpu | cuda
    progress: bool = True
    frame_average: bool = False    # each frame's predictions averaged over its four cardinal turns

    def __post_init__(self) -> None:
        object.__setattr__(self, "frames", _numbers(self.frames, "frames"))
        fmts = self.formats.split(",") if isinstance(self.formats, str) else list(self.formats)
        fmts = tuple(f.strip() for f in fmts if f.strip())
        if not fmts or not set(fmts) <= set(FORMATS) or len(set(fmts)) != len(fmts):
            raise ValueError(f"ExportConfig.formats: got {self.formats!r}, expected one or more distinct names from "
                             f"{FORMATS}")
        object.__setattr__(self, "formats", fmts)
        if self.split not in SPLITS:
            raise ValueError(f"ExportConfig.split: got {self.split!r}, expected one of {SPLITS}")
        if not 0.0 <= float(self.threshold) < 1.0:
            raise ValueError(f"ExportConfig.threshold: got {self.threshold!r}, expected 0 <= threshold < 1")
        for name in ("max_arrows", "batch_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"ExportConfig.{name}: got {getattr(self, name)!r}, expected a positive int")


# ----------------------------------------------------------------------------------------------- checks
def _shard_keys(shardset, s: int) -> tuple[list, np.ndarray, np.ndarray]:
    """Shard s's scan list (manifest.json) and its sg_scan, sg_number arrays (S,), integer-typed."""
    import zarr

    manifest, sh = shardset.root / MANIFEST, shardset.shards[s]
    scans = sh.get("scans")
    if not isinstance(scans, list):
        raise ShardError(manifest, f"shards[{s}].scans = {scans!r:.60}", "the list of the shard's scan ids")
    folder = shardset.root / sh["name"]
    group = zarr.open_group(folder, mode="r")
    keys = []
    for key in ("sg_scan", "sg_number"):
        a = group[key][...]
        if not np.issubdtype(a.dtype, np.integer):
            raise ShardError(folder, f"{key} of dtype {a.dtype}", "integers (oar_data/schema.py)")
        keys.append(a)
    return scans, keys[0], keys[1]


def subgraph_names(shardset, casefold: bool = False) -> list[str]:
    """``<scan>_<sg_number>`` of every item of the split, in item order, checked before any becomes a file name or
    an HDF5 group: the scan ids come from manifest.json, outside the checksummed shard bytes (an older oar wrote it,
    or someone edited it), and ``/abs`` or ``../x`` would put files outside ``out`` and groups at the HDF5 root.

    Each scan id must pass oar_data.ids.check_scan_id, each number be an integer >= 0 and each name occur once
    (ignoring case with ``casefold``: pictures on a case-insensitive disk would overwrite each other). Raises
    JSONFormatError / ShardError naming the manifest (or shard) and the entry."""
    manifest = shardset.root / MANIFEST
    names, first, keys = [], {}, {}
    for s, j in shardset.index:
        if s not in keys:
            keys[s] = _shard_keys(shardset, s)
        scans, sg_scan, sg_number = keys[s]
        shard = shardset.shards[s]["name"]
        k, n = int(sg_scan[j]), int(sg_number[j])
        if not 0 <= k < len(scans):
            raise ShardError(shardset.root / shard, f"sg_scan[{j}] = {k}",
                             f"an index into the {len(scans)} scans manifest.json lists for {shard}")
        scan = check_scan_id(manifest, f"shards[{s}].scans[{k}]", scans[k])
        if n < 0:
            raise ShardError(shardset.root / shard, f"sg_number[{j}] = {n}", "a sub-graph number >= 0")
        name, where = f"{scan}_{n}", f"{shard} sub-graph {j}"
        key = name.casefold() if casefold else name
        if key in first:
            raise ShardError(manifest, f"sub-graph {name} (scan {scan}, number {n}) at {first[key]} and at {where}",
                             "each (scan, sub-graph number) once in a split" + (" (ignoring case)" if casefold else ""))
        first[key] = where
        names.append(name)
    return names


def output_paths(cfg: ExportConfig, names: list[str]) -> dict:
    """Every final path this export writes: {"json": {tag: path}, "h5": path or None, "pictures": {tag: folder},
    "files": [picture paths]}; each must resolve inside ``cfg.out`` (a symlink could lead elsewhere)."""
    out, tags = Path(cfg.out), [frame_tag(t) for t in cfg.frames]
    paths = {"json": {t: out / export_json(t) for t in tags} if "json" in cfg.formats else {},
             "h5": out / EXPORT_H5 if "h5" in cfg.formats else None,
             "pictures": {t: out / PICTURES_DIR / t for t in tags} if cfg.pictures else {}}
    paths["files"] = [folder / picture_file(n) for folder in paths["pictures"].values() for n in names]
    root = out.resolve()
    for p in [*paths["json"].values(), *([paths["h5"]] if paths["h5"] else []), *paths["pictures"].values(),
              *paths["files"]]:
        if not p.resolve().is_relative_to(root):
            raise ValueError(f"{p}: resolves to {p.resolve()}: expected a path inside --out {out}")
    return paths


# ----------------------------------------------------------------------------------------------- writing
def _write_json(path: Path, tmp: Path, entries: list[dict]) -> None:
    with names_full_disk(path), open(tmp, "w", encoding="utf-8") as f:
        json.dump({"scans": entries}, f, allow_nan=False)  # strict JSON (check_finite_outputs ran on every item)


def _open_h5(stack: ExitStack, path: Path, cfg: ExportConfig, ck: dict):
    """graphs.h5 at its temporary name, built in memory and written in one plain write by ``save_memory_h5`` at
    the end (graph_format.open_memory_h5: a full disk or ``ulimit -f`` is then named, not a segfault)."""
    tmp = stack.enter_context(atomic_path(path))
    f = open_memory_h5(stack, tmp, path)
    with names_full_disk(path):
        f.attrs.update({**file_attrs(ck["classes"], ck["relationships"], cfg.split, cfg.threshold, cfg.frames,
                                     cfg.checkpoint),
                        "shards": str(cfg.shards), "model_cfg": dumps(ck["model_cfg"], path),
                        "frame_average": bool(cfg.frame_average)})
    return f, tmp


def _export_items(model, shardset, names: list[str], cfg: ExportConfig, ck: dict, h5, h5_path: Path | None,
                  picture_dirs: dict, bar) -> dict[str, list[dict]]:
    """Predict every frame of each batch together (``predict_batches``: the frame-invariant part once per batch);
    write the HDF5 groups and pictures at their temporary names (``picture_dirs``: frame tag -> folder). Returns the
    JSON entries per frame tag, in shard order."""
    from pipelines.graphs.graph_pictures import draw_subgraph
    from pipelines.graphs.predict_shards import predict_batches
    from pipelines.training.checkpoint import check_finite_outputs

    classes, rels = tuple(ck["classes"]), tuple(ck["relationships"])
    tags = {theta: frame_tag(theta) for theta in cfg.frames}
    groups = {}
    if h5 is not None:
        with names_full_disk(h5_path):
            for theta, tag in tags.items():
                groups[tag] = h5.create_group(tag, track_order=True)
                groups[tag].attrs["theta"] = float(theta)
    entries: dict[str, list[dict]] = {tag: [] for tag in tags.values()}
    for batch in predict_batches(model, shardset, cfg.frames, cfg.batch_size, keep_points=cfg.pictures,
                                 frame_average=cfg.frame_average):
        for theta, tag in tags.items():
            for item in batch[theta]:
                index = len(entries[tag])
                name = names[index]  # the checked name, not the item's own
                check_finite_outputs(item, cfg.checkpoint, f"sub-graph {name} in frame {tag}")
                if groups:
                    with names_full_disk(h5_path):
                        write_h5_item(groups[tag], item, index, name)
                entries[tag].append(json_entry(item, classes, rels, cfg.threshold))
                if tag in picture_dirs:
                    draw_subgraph(item, classes, rels[1:], cfg.threshold, picture_dirs[tag] / picture_file(name),
                                  cfg.max_arrows)
                bar.update(1)
    return entries


def _check_inputs(cfg: ExportConfig, shardset, ck: dict) -> list[str]:
    """Everything export refuses, before it writes anything; returns the checked sub-graph names."""
    from pipelines.training.checkpoint import check_compatible

    check_compatible(ck, cfg.checkpoint, shardset.manifest, cfg.shards)
    if len(shardset) == 0:
        raise ValueError(f"{cfg.shards}: no {cfg.split} sub-graphs; expected shards made with --split "
                         f"{cfg.split} or all")
    return subgraph_names(shardset, casefold=cfg.pictures)


def stale_outputs(out: Path, paths: dict) -> list[Path]:
    """An earlier export's outputs in ``out`` that this one does not write (``paths``: output_paths), which would
    be read as this export's: graphs_<tag>.json of other frames, graphs.h5 when this one writes none, and
    pictures/<tag>/ of other frames (or all of them without --pictures). Anything else under pictures/ is not an
    export's to remove: FolderError naming it."""
    keep = set(paths["json"].values())
    stale = [p for p in sorted(out.glob(export_json("*"))) if EXPORT_JSON.fullmatch(p.name) and p not in keep]
    if paths["h5"] is None and (out / EXPORT_H5).exists():
        stale.append(out / EXPORT_H5)
    check_file_targets(stale)
    pictures = out / PICTURES_DIR
    if pictures.is_dir() and not pictures.is_symlink():
        for folder in sorted(pictures.iterdir()):
            if folder in paths["pictures"].values():
                continue
            if not folder.is_dir() or folder.is_symlink() or any(
                    f.is_symlink() or not f.is_file() or f.suffix != PICTURE_SUFFIX for f in folder.iterdir()):
                raise FolderError(folder, "not the pictures of an export", "only <frame>/<sub-graph>.png under "
                                  "pictures/, which oar export-graphs writes and replaces: move it away, then rerun")
            stale.append(folder)
    return stale


def run(cfg: ExportConfig) -> dict:
    """Export every sub-graph of ``cfg.split`` in every frame. Returns the written paths:
    {"json": {tag: path}, "h5": path or None, "pictures": [paths], "n_subgraphs": int}."""
    from tqdm import tqdm

    from oar_data.stream import ShardSet
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads
    from pipelines.training.checkpoint import load_model

    set_threads(cfg.threads)
    model, ck = load_model(cfg.checkpoint)
    model.to(resolve_device(cfg.device))
    shardset = ShardSet(cfg.shards, cfg.split)
    names = _check_inputs(cfg, shardset, ck)
    paths = output_paths(cfg, names)
    written = {"json": {}, "h5": None, "pictures": [], "n_subgraphs": len(shardset)}
    bar = tqdm(total=len(shardset) * len(cfg.frames), desc="export", unit="sub-graph", disable=not cfg.progress)
    try:
        # One export per --out at a time (owned_folder). Every atomic_path stays open until the stack unwinds: on
        # success all temporaries are renamed onto their final names together, on any failure (KeyboardInterrupt
        # included) all are removed.
        with owned_folder(cfg.out, "oar export-graphs") as out:
            stale = stale_outputs(out, paths)  # refused before any work when not ours to remove
            with ExitStack() as stack:
                made = make_dirs([out / PICTURES_DIR] if cfg.pictures else [])
                stack.callback(remove_empty, made)
                h5, h5_tmp = _open_h5(stack, paths["h5"], cfg, ck) if paths["h5"] is not None else (None, None)
                picture_dirs = {}
                for tag, final in (paths["pictures"].items() if cfg.pictures else ()):
                    picture_dirs[tag] = stack.enter_context(atomic_path(final))
                    picture_dirs[tag].mkdir()
                    written["pictures"] += [str(final / picture_file(name)) for name in names]
                entries = _export_items(model, shardset, names, cfg, ck, h5, paths["h5"], picture_dirs, bar)
                for tag, path in paths["json"].items():
                    _write_json(path, stack.enter_context(atomic_path(path)), entries[tag])
                    written["json"][tag] = str(path)
                if h5 is not None:
                    save_memory_h5(h5, h5_tmp, paths["h5"])
                    written["h5"] = str(paths["h5"])
            for path in stale:
                remove(path)
            if not cfg.pictures:
                remove_empty([out / PICTURES_DIR])

    finally:
        bar.close()
    return written
