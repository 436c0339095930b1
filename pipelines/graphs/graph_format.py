"""The exported-graph format, in one place: what `oar export-graphs` (graphs.h5, graphs_<θ>.json) and `oar predict`
(graph.h5, graph.json) write per sub-graph and frame, and how it is read back (docs/export-format.md).

One table, ITEM_ARRAYS, gives every dense array of a sub-graph's HDF5 group: its name, dtype and shape. It drives
the writer (write_h5_item), the reader (read_h5_items) and the checks both make (mismatch). Shapes use K (objects),
E (edges: all ordered pairs), C (the checkpoint's classes) and R (its predicate columns: relationships.txt less
``none``, column c is rel_idx c + 1). A file of another FORMAT_VERSION is refused, not guessed at. The table also
bounds every array's values (``low``, ``high``), and ITEM_ATTRS / FILE_ATTRS give the attributes a reader needs:
a file is read back only through these checks (``value_mismatch``, ``read_attr``), since a graphs.h5 may come from
anywhere (`oar view` draws it).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from pipelines.common.errors import ExportFileError

FORMAT_VERSION = 1
POINTS = "points"   # graph.h5's dataset of the sampled points (`oar predict` only: what `oar view` draws)
# `oar predict` only: the scan's own vertices, strided to at most SCAN_VERTICES_MAX (about 14 bytes each in the
# page of `oar view`, so the page stays within a few MB), their colours and instance ids.
SCAN_VERTICES, SCAN_COLORS, SCAN_INSTANCES = "scan_vertices", "scan_colors", "scan_instances"
SCAN_VERTICES_MAX = 200_000


@dataclass(frozen=True)
class ItemArray:
    name: str
    dtype: str
    axis: str       # which count the first axis runs over: "K" or "E"
    tail: tuple     # trailing shape; "C" the classes, "R" the predicate columns
    doc: str
    # Every value v holds low <= v <= high ("K-1" / "C-1": the count less one); None: not bounded. The reader
    # checks them: a score of 7.0 would wrap in `oar view`'s uint16 encoding, an edge past K index another object.
    low: float | int | None = None
    high: float | int | str | None = None
    optional: bool = False  # absent from the items of models that do not make it


# In the order the writer creates them (an HDF5 file records it).
ITEM_ARRAYS = (
    ItemArray("obj_probs", "float32", "K", ("C",), "softmax over the classes", 0.0, 1.0),
    ItemArray("rel_probs", "float32", "E", ("R",), "sigmoid per predicate column", 0.0, 1.0),
    ItemArray("edges", "int32", "E", (2,), "(subject, object) local indices into the K objects; all ordered pairs",
              0, "K-1"),
    ItemArray("object_ids", "int32", "K", (), "instance ids (the JSON's object keys), each once", 0),
    ItemArray("gt_obj", "int16", "K", (), "ground-truth class ids (classes.txt line; -1 where unknown)", -1, "C-1"),
    ItemArray("gt_rel", "uint8", "E", ("R",), "ground-truth multi-hot, re-indexed for the frame", 0, 1),
    ItemArray("predcls_rel_probs", "float32", "E", ("R",), "sigmoid per predicate column at the ground-truth "
              "classes (a model with a class-pair prior; PredCls reads it)", 0.0, 1.0, optional=True),
)
NAMES = tuple(a.name for a in ITEM_ARRAYS)
REQUIRED = tuple(a.name for a in ITEM_ARRAYS if not a.optional)


def present(arrays: dict) -> tuple[ItemArray, ...]:
    """The specs of ITEM_ARRAYS that ``arrays`` holds (the required ones and the optional ones it has)."""
    return tuple(a for a in ITEM_ARRAYS if a.name in arrays or not a.optional)


def shape_of(spec: ItemArray, counts: dict[str, int]) -> tuple[int, ...]:
    """Full shape from the counts {"K": .., "E": .., "C": .., "R": ..}."""
    return (counts[spec.axis],) + tuple(counts[t] if isinstance(t, str) else t for t in spec.tail)


def counts_of(arrays: dict, classes: int | None = None, predicates: int | None = None) -> dict[str, int]:
    """K and E from object_ids and edges; C and R as given (a file's class and predicate lists), else from the
    probabilities' columns."""
    def length(name: str, axis: int) -> int:
        shape = np.shape(arrays[name])
        return shape[axis] if len(shape) > axis else -1  # -1: no count fits, so the check names that array

    return {"K": length("object_ids", 0), "E": length("edges", 0),
            "C": length("obj_probs", 1) if classes is None else classes,
            "R": length("rel_probs", 1) if predicates is None else predicates}


def mismatch(arrays: dict, classes: int | None = None, predicates: int | None = None) -> tuple[str, str] | None:
    """The first array of ITEM_ARRAYS that ``arrays`` lacks or holds in another dtype or shape, as (what was found,
    what was expected); None when every one follows the table."""
    for spec in ITEM_ARRAYS:
        if spec.name not in arrays and not spec.optional:
            return f"array {spec.name} missing", f"the {len(REQUIRED)} arrays {', '.join(REQUIRED)}"
    counts = counts_of(arrays, classes, predicates)
    for spec in present(arrays):
        a, shape = np.asarray(arrays[spec.name]), shape_of(spec, counts)
        if a.dtype != np.dtype(spec.dtype) or a.shape != shape:
            return f"{spec.name} of dtype {a.dtype}, shape {a.shape}", f"dtype {spec.dtype}, shape {shape}"
    return None


def value_mismatch(arrays: dict, classes: int | None = None, predicates: int | None = None) -> tuple[str, str] | None:
    """For arrays that pass ``mismatch``: the first value outside its array's bounds (or not finite, or an object id
    given twice), as (what was found, what was expected); None when every value is in bounds."""
    counts = counts_of(arrays, classes, predicates)
    for spec in present(arrays):
        a = np.asarray(arrays[spec.name])
        high = counts[spec.high[0]] - 1 if isinstance(spec.high, str) else spec.high
        bad = ~np.isfinite(a) if a.dtype.kind == "f" else np.zeros(a.shape, bool)
        if spec.low is not None:
            bad |= a < spec.low
        if high is not None:
            bad |= a > high
        if bad.any():
            at = tuple(int(i) for i in np.argwhere(bad)[0])
            where = ", ".join(map(str, at))
            return (f"{spec.name}[{where}] = {a[at].item()!r}",
                    f"values in [{spec.low}, {high}] ({spec.doc}){'' if a.dtype.kind != 'f' else ', finite'}")
    ids = np.asarray(arrays["object_ids"])
    if len(np.unique(ids)) != len(ids):
        values, n = np.unique(ids, return_counts=True)
        return f"object_ids: {int(values[n > 1][0])} given {int(n.max())} times", "each object id once"
    return None


# Attribute kinds: what a reader accepts and gives back (h5py gives str or bytes, numpy scalars or arrays).
def _as_str(v):
    return v.decode("utf-8") if isinstance(v, (bytes, np.bytes_)) else v if isinstance(v, str) else None


def _as_number(v, kind: str):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        return None
    if kind == "int":
        return int(v) if isinstance(v, (int, np.integer)) or float(v).is_integer() else None
    return float(v) if np.isfinite(float(v)) else None


def _as_strs(v):
    if isinstance(v, (str, bytes)) or np.ndim(v) != 1:
        return None
    out = [_as_str(x) for x in np.asarray(v).tolist()]
    return None if not out or any(x is None for x in out) else out


ATTR_KINDS = {
    "str": (_as_str, "a string"),
    "int": (lambda v: _as_number(v, "int"), "an integer"),
    "float": (lambda v: _as_number(v, "float"), "a finite number"),
    "bool": (lambda v: bool(v) if isinstance(v, (bool, np.bool_)) else None, "true or false"),
    "strs": (_as_strs, "a non-empty list of strings"),
}
# The root attributes a reader uses (file_attrs writes them), and each sub-graph group's (write_h5_item).
FILE_ATTRS = {"format_version": "int", "classes": "strs", "relationships": "strs", "set": "str",
              "threshold": "float", "frames": "strs", "checkpoint": "str"}
ITEM_ATTRS = {"scan": "str", "split": "int", "set": "str", "frame": "float", "cardinal": "bool", "index": "int"}


def read_attr(path, holder, where: str, name: str, kind: str):
    """Attribute ``name`` of ``holder`` (an h5py file or group, ``where`` its path in the file) as ``kind`` (one of
    ATTR_KINDS); else ExportFileError naming the file, the attribute and what was expected."""
    convert, expected = ATTR_KINDS[kind]
    if name not in holder.attrs:
        raise ExportFileError(path, f"{where} attribute {name} missing", f"{expected} (docs/export-format.md)")
    value = convert(holder.attrs[name])
    if value is None:
        raise ExportFileError(path, f"{where} attribute {name} = {str(holder.attrs[name])[:60]!r}",
                              f"{expected} (docs/export-format.md)")
    return value


def read_file_attrs(path, f) -> dict:
    """FILE_ATTRS of an open graphs.h5 / graph.h5, checked: this FORMAT_VERSION, a threshold in [0, 1), at least
    one predicate column (relationships holds none first) and every frame a group of the file."""
    if f.attrs.get("format_version") != FORMAT_VERSION:
        raise ExportFileError(path, f"format_version {f.attrs.get('format_version')}", f"{FORMAT_VERSION}")
    out = {name: read_attr(path, f, "/", name, kind) for name, kind in FILE_ATTRS.items()}
    if not 0.0 <= out["threshold"] < 1.0:
        raise ExportFileError(path, f"/ attribute threshold = {out['threshold']}", "a number in [0, 1)")
    if len(out["relationships"]) < 2:
        raise ExportFileError(path, "/ attribute relationships", "none and at least one predicate")
    for tag in out["frames"]:
        if tag not in f or tag in (POINTS, SCAN_VERTICES, SCAN_COLORS, SCAN_INSTANCES):
            raise ExportFileError(path, f"frame {tag} (attribute frames)", "a group of that name for each frame")
    return out


# ----------------------------------------------------------------------------------------------- names
def frame_tag(theta) -> str:
    """The frame's name in file names and HDF5 groups: "90", "-90", "22.5"."""
    return str(int(theta)) if float(theta).is_integer() else repr(float(theta))


def sg_name(item: dict) -> str:
    """``<scan>_<sg_number>``: (scan, sub-graph number) keys a sub-graph, as in the 3DSSG files."""
    return f"{item['scan']}_{item['sg_number']}"


# ----------------------------------------------------------------------------------------------- JSON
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


# ----------------------------------------------------------------------------------------------- HDF5
def file_attrs(classes, relationships, split: str, threshold: float, frames, checkpoint) -> dict:
    """The root attributes every graphs.h5 / graph.h5 starts with, in their written order; each writer adds its
    own after them (the export its shards, `oar predict` its scan and observer)."""
    return {"format_version": FORMAT_VERSION, "classes": list(classes), "relationships": list(relationships),
            "set": split, "threshold": float(threshold), "frames": [frame_tag(t) for t in frames],
            "checkpoint": str(checkpoint)}


def write_h5_item(frame_group, item: dict, index: int, name: str | None = None) -> None:
    """One sub-graph's dense arrays and attributes under ``frame_group/<name>`` (default ``<scan>_<sg_number>``)."""
    arrays = {a.name: np.asarray(item[a.name]).astype(a.dtype, copy=False) for a in present(item)}
    assert mismatch(arrays) is None, mismatch(arrays)  # internal invariant: the writers' items follow the table
    g = frame_group.create_group(sg_name(item) if name is None else name)
    for key, data in arrays.items():
        g.create_dataset(key, data=data)
    g.attrs.update({"scan": item["scan"], "split": int(item["sg_number"]), "set": item["split"],
                    "frame": float(item["theta"]), "cardinal": bool(item["cardinal"]), "index": index})


def open_memory_h5(stack, tmp: str | os.PathLike, path: str | os.PathLike):
    """An HDF5 file to be written at ``tmp`` (the temporary of ``path``), built in memory (HDF5's core driver, no
    backing file) and written there by ``save_memory_h5`` at the end; ``stack`` (an ExitStack) closes it when it
    unwinds. HDF5 writing to a disk that fills up (or past ``ulimit -f``) crashes the process, a segfault that
    leaves the temporary and the lock; the one plain write of ``save_memory_h5`` fails as an OSError instead,
    which oar_data.atomic names (DiskFullError, FileSizeLimitError) and cleans up. The cost: the file's size in
    memory until the end. Shared by `oar export-graphs` (graphs.h5) and `oar predict` (graph.h5)."""
    import h5py

    from oar_data.atomic import names_full_disk

    with names_full_disk(path):
        f = h5py.File(str(tmp), "w", driver="core", backing_store=False, track_order=True)

    def close(exc_type, exc, tb) -> bool:
        try:
            f.close()
        except Exception:
            if exc_type is None:
                raise  # a failing close on a failed write must not hide the first error
        return False

    stack.push(close)
    return f


def save_memory_h5(f, tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """The in-memory file of ``open_memory_h5`` written to ``tmp`` in one plain write, then closed; running out of
    a resource there is the ResourceError naming ``path``."""
    from oar_data.atomic import names_full_disk

    with names_full_disk(path):
        f.flush()
        image = f.id.get_file_image()
        f.close()
        with open(tmp, "wb") as out:
            out.write(image)


def read_h5_items(path: str | os.PathLike, frame) -> list[dict]:
    """The items of one frame of graphs.h5, in export order, as predict_items returns them (minus points), each
    with its group's ``index``. A sub-graph whose arrays break ITEM_ARRAYS (shape, dtype or values, for the file's
    classes and relationships) or whose attributes break ITEM_ATTRS is an ExportFileError."""
    import h5py

    with h5py.File(path, "r") as f:
        attrs = read_file_attrs(path, f)
        tag = frame_tag(frame)
        if tag not in attrs["frames"] or not isinstance(f[tag], h5py.Group):
            raise ExportFileError(path, f"frame {tag}", f"one of the exported frames {attrs['frames']}")
        # The file's own lists fix C and R (relationships holds none, which has no column).
        classes, predicates = len(attrs["classes"]), len(attrs["relationships"]) - 1
        out = []
        for name, g in f[tag].items():
            if not isinstance(g, h5py.Group):
                raise ExportFileError(path, f"/{tag}/{name}: not a group", "one group per sub-graph")
            item = {key: g[key][()] for key in NAMES if isinstance(g.get(key), h5py.Dataset)}
            bad = mismatch(item, classes, predicates) or value_mismatch(item, classes, predicates)
            if bad is not None:
                raise ExportFileError(path, f"/{tag}/{name}: {bad[0]}", bad[1] + " (docs/export-format.md)")
            a = {key: read_attr(path, g, f"/{tag}/{name}", key, kind) for key, kind in ITEM_ATTRS.items()}
            item.update(scan=a["scan"], sg_number=a["split"], split=a["set"], theta=frame, cardinal=a["cardinal"],
                        index=a["index"])
            out.append(item)
        return out
