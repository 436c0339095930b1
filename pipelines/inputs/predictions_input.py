"""Predictions made elsewhere, for `oar evaluate --predictions FILE`: the file read and checked, then matched to the
shards' sub-graphs, which give the ground truth (the labels at frame θ from the reader, exactly as for a checkpoint).

A predictions file holds, per frame θ and sub-graph ``<scan>_<split>``, four arrays of ITEM_ARRAYS
(pipelines.graphs.graph_format): object_ids (K,), obj_probs (K, C), edges (E, 2) local indices into object_ids,
rel_probs (E, R), and optionally predcls_rel_probs (E, R), the predicates at the given classes, for a model whose
predicates depend on the classes (PredCls reads it; oar_eval.items). HDF5 in the layout of graphs.h5 (an `oar
export-graphs` file is one: its ground-truth arrays are ignored), or JSON with the same arrays as nested lists;
docs/export-format.md, "Predictions made elsewhere". Objects and pairs may come in any order: they are matched to the
shards' by instance id, so the items scored are in the shards' order, as a checkpoint's are. Every fault is a
PredictionsError naming the file, the item and what was expected.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oar_data.errors import OARError
from oar_eval.items import GIVEN  # what a file may hold besides PREDICTED
from pipelines.graphs.graph_format import FORMAT_VERSION, ITEM_ARRAYS, frame_tag

PREDICTED = ("object_ids", "obj_probs", "edges", "rel_probs")  # what a file must hold per sub-graph
SPECS = {a.name: a for a in ITEM_ARRAYS}
SWITCHES = ("encoder", "specialize", "oage", "augment")  # metrics.json's "model" keys (a checkpoint's switches)
DOC = "docs/export-format.md"


class PredictionsError(OARError):
    """A predictions file that breaks the format, or that does not fit the shards it is scored against."""


@dataclass
class Predictions:
    """One file read: ``subgraphs[θ][name] = (where, arrays)``, ``where`` naming the sub-graph inside the file
    (``/90/<name>`` or ``frames["90"][3]``); label and seed group the file with others as a checkpoint's seeds are;
    ``model`` fills metrics.json's switches (None where the file does not say)."""

    path: str
    label: str
    seed: int | None
    model: dict
    subgraphs: dict = field(default_factory=dict)


def _fail(path, item: str, expected: str):
    raise PredictionsError(path, item, f"{expected} ({DOC}, \"Predictions made elsewhere\")")


def _names(value) -> list[str]:
    """A list of names as h5py or JSON gives it back (numpy array of str or bytes, list)."""
    return [v.decode() if isinstance(v, bytes) else str(v) for v in np.asarray(value).tolist()]


# ----------------------------------------------------------------------------------------------- one sub-graph
def _array(path, where: str, name: str, value, kind: str) -> np.ndarray:
    """``value`` as int64 (kind "int") or float64 (kind "float": float32 becomes float64 exactly, so scores equal
    those of the model's own float32 outputs); a ragged list or a string is named, not guessed at."""
    try:
        a = np.asarray(value)
        if a.size == 0 and a.dtype != object:  # an empty JSON list is float64: no number in it to judge
            return a.astype(np.int64 if kind == "int" else np.float64)
        if a.dtype == object or a.dtype.kind not in ("iub" if kind == "int" else "iubf"):
            raise TypeError(a.dtype)
    except (TypeError, ValueError):
        _fail(path, f"{where}: {name} of {type(value).__name__} {str(value)[:40]}",
              f"{'integers' if kind == 'int' else 'numbers'}: {SPECS[name].doc}")
    return a.astype(np.int64 if kind == "int" else np.float64)


def check_arrays(path, where: str, raw: dict, n_classes: int, n_predicates: int) -> dict:
    """The four arrays of one sub-graph, checked and converted (int64 ids and edges, float64 probabilities).

    Shapes follow ITEM_ARRAYS with C = the shards' classes and R = their predicate columns; object ids are distinct;
    probabilities are finite and in [0, 1] (softmax / sigmoid outputs, not logits); pairs are distinct ordered pairs
    of distinct objects."""
    missing = [n for n in PREDICTED if n not in raw]
    if missing:
        _fail(path, f"{where}: {', '.join(missing)} missing", f"the arrays {', '.join(PREDICTED)}")
    names = PREDICTED + ((GIVEN,) if GIVEN in raw else ())
    a = {n: _array(path, where, n, raw[n], "int" if n in ("object_ids", "edges") else "float") for n in names}
    ids, edges = a["object_ids"], a["edges"]
    k = len(ids) if ids.ndim == 1 else -1
    e = len(edges) if edges.ndim == 2 and edges.shape[1] == 2 else -1
    counts = {"K": k, "E": e, "C": n_classes, "R": n_predicates}
    if edges.size == 0 and edges.ndim == 1:  # no pairs (JSON []): E = 0 and its arrays of that length
        e, counts["E"] = 0, 0
        a["edges"] = edges.reshape(0, 2)
        for name in names[3:]:
            a[name] = a[name].reshape(-1, n_predicates)
        edges = a["edges"]
    for name in names:
        spec = SPECS[name]
        shape = (counts[spec.axis],) + tuple(counts[t] if isinstance(t, str) else t for t in spec.tail)
        if a[name].shape != shape:
            shape = tuple(spec.axis if i == 0 and n < 0 else n for i, n in enumerate(shape))  # K or E unknown
            hint = {"obj_probs": f" (K = {k} objects by the shards' {n_classes} classes)",
                    "rel_probs": f" (E = {e} pairs by the shards' {n_predicates} predicate columns: "
                                 "relationships.txt less none)"}.get(name.removeprefix("predcls_"), "")
            _fail(path, f"{where}: {name} of shape {a[name].shape}", f"shape {shape}{hint}: {spec.doc}")
    if len(np.unique(ids)) != k:
        dup = next(int(i) for i in ids if (ids == i).sum() > 1)
        _fail(path, f"{where}: object id {dup} more than once", "distinct instance ids")
    for name in names[1:2] + names[3:]:
        p = a[name]
        bad = np.argwhere(~np.isfinite(p))
        if len(bad):
            r, c = bad[0].tolist()
            _fail(path, f"{where}: {name}[{r}, {c}] = {p[r, c]} ({len(bad)} not finite)", "finite probabilities")
        bad = np.argwhere((p < 0) | (p > 1))
        if len(bad):
            r, c = bad[0].tolist()
            _fail(path, f"{where}: {name}[{r}, {c}] = {p[r, c]:.6g} ({len(bad)} outside [0, 1])",
                  "probabilities in [0, 1] (softmax / sigmoid outputs, not logits)")
    if e and (edges.min() < 0 or edges.max() >= k or (edges[:, 0] == edges[:, 1]).any()):
        r = int(np.flatnonzero((edges < 0).any(1) | (edges >= k).any(1) | (edges[:, 0] == edges[:, 1]))[0])
        _fail(path, f"{where}: edges[{r}] = {edges[r].tolist()}",
              f"local indices of two distinct objects in [0, {k}): {SPECS['edges'].doc}")
    first: dict[tuple, int] = {}
    for r, (s, o) in enumerate(edges.tolist()):
        if (s, o) in first:
            _fail(path, f"{where}: pair ({int(ids[s])}, {int(ids[o])}) at edges[{first[(s, o)]}] and edges[{r}]",
                  "each ordered (subject, object) pair once")
        first[(s, o)] = r
    return a


# ----------------------------------------------------------------------------------------------- files
def _meta(path, attrs: dict, classes: list[str], relationships: list[str], split: str) -> tuple:
    """(label, seed, model) from the file's root attributes / keys; the vocabularies and set it names, if any, must
    be the shards'."""
    version = attrs.get("format_version")
    if version is None or not np.isscalar(version) or version != FORMAT_VERSION:
        _fail(path, f"format_version {version!r}", f"format_version {FORMAT_VERSION}")
    for key, theirs in (("classes", classes), ("relationships", relationships)):
        if key in attrs and _names(attrs[key]) != list(theirs):
            mine = _names(attrs[key])
            i = next((i for i, (x, y) in enumerate(zip(mine, theirs)) if x != y), min(len(mine), len(theirs)))
            got = f"{key}[{i}] = {mine[i]!r}" if i < len(mine) else f"{len(mine)} {key}"
            want = repr(theirs[i]) if i < len(theirs) else "no more"
            _fail(path, got, f"{want} there, as in the shards' {len(theirs)} {key}: another vocabulary would give "
                  "class ids and predicate columns other meanings")
    if "set" in attrs and str(attrs["set"]) != split:
        _fail(path, f"set {str(attrs['set'])!r}", f"predictions of the {split} split being evaluated (--split)")
    seed = attrs.get("seed")
    if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))):
        _fail(path, f"seed {seed!r}", "an integer (files that differ only by seed are aggregated)")
    name = attrs.get("model")
    name = name.decode() if isinstance(name, bytes) else name  # h5py gives fixed-length strings back as bytes
    label = str(name) if name not in (None, "") else str(path)
    model = dict.fromkeys(SWITCHES)
    if "model_cfg" in attrs:  # an `oar export-graphs` file records the checkpoint's switches
        try:
            cfg = json.loads(attrs["model_cfg"])
            model |= {k: cfg[k] for k in ("encoder", "specialize", "oage") if k in cfg}
        except (TypeError, ValueError):
            _fail(path, "model_cfg that is not JSON", "the checkpoint's model config as JSON, as the export writes")
    return label, None if seed is None else int(seed), model


def _read_h5(path, angles, counts) -> tuple[dict, dict]:
    import h5py

    subgraphs = {}
    with h5py.File(path, "r") as f:
        attrs = dict(f.attrs)
        for theta in angles:
            tag = frame_tag(theta)
            if not isinstance(f.get(tag), h5py.Group):
                _fail(path, f"frame {tag} missing", f"a group /{tag} (one per --frames / --dense angle); the file "
                      f"has {sorted(k for k in f)}")
            subgraphs[theta] = {}
            for name, g in f[tag].items():
                where = f"/{tag}/{name}"
                if not isinstance(g, h5py.Group):
                    _fail(path, f"{where}, not a group", "one group per sub-graph, named <scan>_<split>")
                raw = {k: g[k][()] for k in (*PREDICTED, GIVEN) if isinstance(g.get(k), h5py.Dataset)}
                subgraphs[theta][name] = (where, check_arrays(path, where, raw, *counts))
    return attrs, subgraphs


def _read_json(path, angles, counts) -> tuple[dict, dict]:
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)  # NaN / Infinity parse, so the array checks name them
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        _fail(path, f"neither HDF5 nor JSON ({type(e).__name__}: {str(e)[:80]})", "an HDF5 or a JSON predictions file")
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), dict):
        _fail(path, "no \"frames\" mapping at the top level", "{\"format_version\": 1, \"frames\": {\"0\": [...]}}")
    subgraphs = {}
    for theta in angles:
        tag = frame_tag(theta)
        entries = doc["frames"].get(tag)
        if not isinstance(entries, list):
            _fail(path, f"frames[{tag!r}] missing" if entries is None else f"frames[{tag!r}] not a list",
                  f"a list of sub-graphs per --frames / --dense angle; the file has {sorted(doc['frames'])}")
        subgraphs[theta] = {}
        for i, entry in enumerate(entries):
            where = f"frames[{tag!r}][{i}]"
            if not isinstance(entry, dict) or not isinstance(entry.get("scan"), str) \
                    or not isinstance(entry.get("split"), int) or isinstance(entry.get("split"), bool):
                _fail(path, f"{where} without a string \"scan\" and an integer \"split\"",
                      "the 3RScan id and the 3DSSG sub-graph number of each sub-graph")
            name = f"{entry['scan']}_{entry['split']}"
            if name in subgraphs[theta]:
                _fail(path, f"{where}: sub-graph {name} again (first at {subgraphs[theta][name][0]})",
                      "each sub-graph once per frame")
            subgraphs[theta][name] = (f"{where} ({name})", check_arrays(path, f"{where} ({name})", entry, *counts))
    return {k: v for k, v in doc.items() if k != "frames"}, subgraphs


def read_predictions(path: str | os.PathLike, angles, classes, relationships, split: str) -> Predictions:
    """The sub-graphs of ``angles`` (frames the file lacks are errors; others it holds are ignored), checked
    against the shards' vocabularies (``relationships`` with none first, as in the manifest)."""
    import h5py

    from oar_data.errors import MissingFileError

    if not Path(path).is_file():
        raise MissingFileError(path, "predictions file", f"an HDF5 or JSON file ({DOC})")
    counts = (len(classes), len(relationships) - 1)
    read = _read_h5 if h5py.is_hdf5(path) else _read_json
    attrs, subgraphs = read(path, tuple(angles), counts)
    label, seed, model = _meta(path, attrs, list(classes), list(relationships), split)
    return Predictions(str(path), label, seed, model, subgraphs)


# ----------------------------------------------------------------------------------------------- matching
def _first(values) -> str:
    values = sorted(values)
    return f"{values[0]}" + (f" (and {len(values) - 1} more)" if len(values) > 1 else "")


def matched_items(pred: Predictions, theta, truth: list[dict]) -> list[dict]:
    """``truth`` (the shards' items at θ, their probabilities unset) with the file's probabilities put in: the same
    sub-graphs, objects (by instance id) and ordered pairs as the shards', each reordered to the shards' order."""
    tag, given = frame_tag(theta), pred.subgraphs[theta]
    names = [f"{it['scan']}_{it['sg_number']}" for it in truth]
    if set(names) - set(given):
        _fail(pred.path, f"frame {tag}: sub-graph {_first(set(names) - set(given))} missing",
              f"every one of the {len(names)} {truth[0]['split']} sub-graphs of the shards")
    if set(given) - set(names):
        _fail(pred.path, f"frame {tag}: sub-graph {_first(set(given) - set(names))}, not in the shards",
              f"only the {len(names)} {truth[0]['split']} sub-graphs of the shards (<scan>_<split>)")
    out = []
    for name, it in zip(names, truth):
        where, a = given[name]
        ids, gt_ids = a["object_ids"].tolist(), np.asarray(it["object_ids"]).tolist()
        if sorted(ids) != sorted(gt_ids):
            _fail(pred.path, f"{where}: object ids {sorted(ids)}",
                  f"the shards' objects of {name}, {sorted(gt_ids)}, in any order")
        pairs = {(ids[s], ids[o]): r for r, (s, o) in enumerate(a["edges"].tolist())}
        gt_pairs = [(gt_ids[s], gt_ids[o]) for s, o in np.asarray(it["edges"]).tolist()]
        extra, lacking = set(pairs) - set(gt_pairs), set(gt_pairs) - set(pairs)
        if extra or lacking:
            got = f"pair {_first(extra)} (subject, object ids), not an edge of the shards" if extra \
                else f"pair {_first(lacking)} (subject, object ids) missing"
            _fail(pred.path, f"{where}: {got}", f"the shards' {len(gt_pairs)} ordered pairs of {name}, in any order")
        pos = {i: k for k, i in enumerate(ids)}
        rows = [pairs[p] for p in gt_pairs]
        out.append(dict(it, obj_probs=a["obj_probs"][[pos[i] for i in gt_ids]], rel_probs=a["rel_probs"][rows],
                        **({GIVEN: a[GIVEN][rows]} if GIVEN in a else {})))
    return out


def truth_items(shardset, angles, batch_size: int, keep_points: bool) -> dict:
    """{θ: the shards' items at θ, in shard order}: what predict_batches gives a model's predictions (gt_obj, gt_rel
    relabelled for θ, rule labels, points with ``keep_points``), built by the same code so the ground truth of both
    paths is one; obj_probs / rel_probs are zeros until ``matched_items`` fills them."""
    from pipelines.graphs.predict_shards import _split

    out: dict = {theta: [] for theta in angles}
    for start in range(0, len(shardset), batch_size):
        idx = range(start, min(start + batch_size, len(shardset)))
        for theta in angles:
            raw = shardset.items(idx, theta)
            k, e = sum(len(r["obj_labels"]) for r in raw), sum(len(r["edges"]) for r in raw)
            n_cls, n_pred = len(shardset.manifest["classes"]), len(shardset.predicates)
            out[theta] += _split(raw, np.zeros((k, n_cls)), np.zeros((e, n_pred)), theta, keep_points)
    return out


# ----------------------------------------------------------------------------------------------- writing JSON
def json_subgraph(scan: str, split: int, object_ids, obj_probs, edges, rel_probs, predcls_rel_probs=None) -> dict:
    """One sub-graph of the JSON form (for converters): arrays as nested lists, floats as JSON numbers (a float32
    value written this way reads back as the same number); predcls_rel_probs only for a model that has them."""
    return {"scan": str(scan), "split": int(split), "object_ids": np.asarray(object_ids).astype(int).tolist(),
            "obj_probs": np.asarray(obj_probs, np.float64).tolist(), "edges": np.asarray(edges).astype(int).tolist(),
            "rel_probs": np.asarray(rel_probs, np.float64).tolist(),
            **({} if predcls_rel_probs is None else {GIVEN: np.asarray(predcls_rel_probs, np.float64).tolist()})}


def write_json(path: str | os.PathLike, frames: dict, model: str | None = None, seed: int | None = None,
               classes=None, relationships=None) -> None:
    """A predictions JSON: ``frames`` = {θ: [json_subgraph(...), ...]}; written atomically (oar_data.atomic)."""
    from oar_data.atomic import atomic_path

    doc = {"format_version": FORMAT_VERSION, **({"model": model} if model else {}),
           **({"seed": int(seed)} if seed is not None else {}),
           **({"classes": list(classes)} if classes is not None else {}),
           **({"relationships": list(relationships)} if relationships is not None else {}),
           "frames": {frame_tag(t): list(v) for t, v in frames.items()}}
    with atomic_path(Path(path)) as tmp, open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f, allow_nan=False)
