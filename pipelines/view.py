"""`oar view`: one predicted scene graph as a self-contained HTML file, to look at in any browser, offline.

INPUT is an `oar predict` folder (graph.json + graph.h5: every object of a scan, one frame per yaw) or an
`oar export-graphs` folder (graphs.h5) with ``scan``: the sub-graphs of that scan merged, in the exported frames,
with their ground truth, the points read from the shards the export names. The page (pipelines/view_js/view.js
on the vendored three.js bundle, both inlined) shows the objects' points in the reference frame, the
relations as arrows with a predicate filter and a probability threshold, and the observer of the frame chosen
with the yaw control; docs/view.md says what is where.

Every pair's every predicate score is in the file, as q = ceil(p · 10⁴) in a base64 uint16 array per frame (a
fixed size, whatever the model predicts): q > round(t · 10⁴) holds exactly when p > t for any threshold t of four
decimals, so the page lists, at the file's threshold, exactly the rows graph.json lists.
"""
from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.atomic import make_dirs, remove_empty, write_text
from oar_data.errors import MissingFileError
from oar_data.frames import rotate_points
from oar_data.layout import EXPORT_H5, GRAPH_H5, GRAPH_JSON, VIEW_HTML
from oar_data.vocab import DIRECTIONAL
from pipelines.common.errors import ExportFileError

JS = Path(__file__).resolve().parent / "view_js"
PAGE_FILES = ("three-view.min.js", "view.js", "view.css")
SCORE_SCALE = 10_000   # scores as integers ceil(p · SCORE_SCALE): see the module's docstring
MM = 1000              # point coordinates as integer millimetres: finer than the sampled points' spacing


@dataclass(frozen=True)
class ViewConfig:
    """``scan``: the scan to show from an export (required there, refused for a predict folder); ``shards``: the
    export's shard folder when it moved (default: the one graphs.h5 names)."""

    input: str
    out: str = VIEW_HTML
    scan: str | None = None
    shards: str | None = None


def _pairs(items: list[dict], index_of: dict[int, int]) -> dict[tuple[int, int], int]:
    """(subject index, object index) -> row, over the ordered pairs of ``items`` in first-seen order."""
    pairs: dict[tuple[int, int], int] = {}
    for it in items:
        ids = np.asarray(it["object_ids"])
        for s, o in ids[np.asarray(it["edges"])].tolist():
            pairs.setdefault((index_of[s], index_of[o]), len(pairs))
    return pairs


def _scores(items: list[dict], pairs: dict[tuple[int, int], int], index_of: dict[int, int],
            judged: bool) -> tuple[str, list[int]]:
    """One frame's scores of every pair and predicate column, the best over ``items`` (sub-graphs sharing a pair):
    base64 of q (pairs, columns) little-endian uint16, and the flat indices of its ground-truth entries (the
    directional ones only where ``judged``)."""
    n_cols = np.asarray(items[0]["rel_probs"]).shape[1]
    q = np.zeros((len(pairs), n_cols), np.uint16)
    gt = np.zeros((len(pairs), n_cols), bool)
    directional = np.array([n in DIRECTIONAL for n in items[0]["predicates"]])
    for it in items:
        ids = np.asarray(it["object_ids"])
        rows = [pairs[(index_of[s], index_of[o])] for s, o in ids[np.asarray(it["edges"])].tolist()]
        score = np.ceil(np.asarray(it["rel_probs"], np.float64) * SCORE_SCALE).astype(np.uint16)
        q[rows] = np.maximum(q[rows], score)
        gt[rows] |= np.asarray(it["gt_rel"]).astype(bool) & (judged | ~directional)[None]
    return base64.b64encode(q.astype("<u2").tobytes()).decode("ascii"), np.flatnonzero(gt).tolist()


def _observer(observer: dict, points0: np.ndarray, theta: float) -> dict:
    """The observer's position (its own, else just behind the scene as view.png places it) and floor heading, in
    the reference frame."""
    from pipelines.graphs.graph_pictures import observer_in_frame
    from pipelines.inputs.observer import from_yaw

    psi = math.radians(observer["yaw_deg"])
    if observer.get("position") is not None:
        position = list(observer["position"])
    else:
        xy = observer_in_frame(from_yaw(observer["yaw_deg"]), rotate_points(points0, theta))
        back = rotate_points(np.array([[[*xy, 0.0]]]), -theta)[0, 0]
        position = [float(back[0]), float(back[1]), float(points0[..., 2].min())]
    return {"position": [round(v, 3) for v in position], "heading": [math.cos(psi), math.sin(psi)]}


def _frame(observer: dict, theta: float, labels, items: list[dict], pairs: dict, index_of: dict,
           points0: np.ndarray, judged: bool) -> dict:
    q, gt = _scores(items, pairs, index_of, judged)
    return {"yaw": observer["yaw_deg"], "theta": theta, "judged_directional": judged,
            "observer": _observer(observer, points0, theta), "labels": [list(x) for x in labels], "q": q, "gt": gt}


def _encode_pairs(pairs: dict[tuple[int, int], int]) -> str:
    """base64 of the (pairs, 2) little-endian uint16 object indices, in row order."""
    return base64.b64encode(np.array(list(pairs), np.dtype("<u2")).reshape(-1, 2).tobytes()).decode("ascii")


def _objects(ids: list[int], points0: np.ndarray) -> list[dict]:
    mm = np.rint(np.asarray(points0, np.float64) * MM).astype(np.int64)
    return [{"id": int(i), "x": p[:, 0].tolist(), "y": p[:, 1].tolist(), "z": p[:, 2].tolist()}
            for i, p in zip(ids, mm)]


MAX_OBJECTS = 65535  # the page holds object indices as uint16 (pairs, and the room's owners as index + 1)


def _finite_array(path, f, name: str, shape: tuple, kind: str = "f"):
    """Dataset ``name`` of ``f`` read and checked: of numpy kind ``kind`` ("f" float, "iu" integer) and ``shape``
    (None: any length); floats finite and within ±MAX_COORD m (their millimetres become the page's integers);
    else ExportFileError naming the file and the dataset."""
    import h5py

    from oar_data.ply import COORD_EXPECTED, MAX_COORD

    d = f.get(name)
    if not isinstance(d, h5py.Dataset):
        raise ExportFileError(path, f"dataset /{name} missing", "what `oar predict` of this version writes")
    a = d[()]
    wanted = "floats" if kind == "f" else "integers"
    if (np.ndim(a) != len(shape) or any(w is not None and n != w for n, w in zip(np.shape(a), shape))
            or np.asarray(a).dtype.kind not in kind):
        shown = tuple("N" if w is None else w for w in shape)
        raise ExportFileError(path, f"/{name} of dtype {np.asarray(a).dtype}, shape {np.shape(a)}",
                              f"{wanted} of shape {shown}")
    if kind == "f" and not (np.isfinite(a) & (np.abs(a) <= MAX_COORD)).all():
        at = tuple(int(i) for i in np.argwhere(~(np.isfinite(a) & (np.abs(a) <= MAX_COORD)))[0])
        raise ExportFileError(path, f"/{name}{list(at)} = {a[at].item()!r}", COORD_EXPECTED)
    return a


def _room(path, f, ids: list[int]) -> dict | None:
    """The scan's own vertices of graph.h5 (`oar predict` writes at most SCAN_VERTICES_MAX), for the page: base64
    of little-endian uint16 millimetres from ``origin`` (in steps of ``step`` mm when the room spans more than
    65 m), uint8 RGB, and uint16 owners (the object's index + 1; 0: no object shown). None for an older file."""
    from pipelines.graphs.graph_format import SCAN_COLORS, SCAN_INSTANCES, SCAN_VERTICES, read_attr

    if SCAN_VERTICES not in f:
        return None
    xyz = _finite_array(path, f, SCAN_VERTICES, (None, 3))
    n = len(xyz)
    colors = _finite_array(path, f, SCAN_COLORS, (n, 3), "iu")
    if len(colors) and not (0 <= colors.min() and colors.max() <= 255):  # np.uint8 would wrap 300 to 44
        raise ExportFileError(path, f"/{SCAN_COLORS} values {colors.min()} to {colors.max()}", "RGB in 0 to 255")
    instances = _finite_array(path, f, SCAN_INSTANCES, (n,), "iu")
    attrs = f[SCAN_VERTICES].attrs
    vertices = read_attr(path, f[SCAN_VERTICES], f"/{SCAN_VERTICES}", "vertices", "int") if "vertices" in attrs else n
    shown = read_attr(path, f[SCAN_VERTICES], f"/{SCAN_VERTICES}", "colors", "str") if "colors" in attrs else ""
    xyz = np.rint(np.asarray(xyz, np.float64) * MM).astype(np.int64)
    origin = xyz.min(axis=0) if len(xyz) else np.zeros(3, np.int64)
    step = max(1, -(-int((xyz - origin).max(initial=0)) // 65535))
    index = {i: k + 1 for k, i in enumerate(ids)}
    owner = np.array([index.get(int(i), 0) for i in instances.tolist()], "<u2")
    b64 = lambda a: base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")  # noqa: E731
    return {"n": n, "origin": origin.tolist(), "step": step, "xyz": b64(((xyz - origin) // step).astype("<u2")),
            "rgb": b64(np.asarray(colors, np.uint8)), "owner": b64(owner), "vertices": vertices, "colors": shown}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _entry_problem(entry) -> tuple[str, str] | None:
    """What graph.json's ``entry`` lacks of what the page uses, as (item, expected); None when it has it all."""
    from oar_data.ply import MAX_COORD

    if not isinstance(entry, dict):
        return "", "an object (one scans entry)"
    checks = (("scan", lambda v: isinstance(v, str), "a string"),
              ("frame", _is_number, "a finite number (the frame θ in degrees)"),
              ("objects", lambda v: isinstance(v, dict) and all(isinstance(x, str) for x in v.values()),
               "an object of id -> class name"),
              ("object_classes", lambda v: isinstance(v, dict) and all(isinstance(x, str) for x in v.values()),
               "an object of id -> class name"),
              ("predicted_class_used", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
               "a list of object ids"),
              ("observer", lambda v: isinstance(v, dict), "an object (the observer's pose)"))
    for key, ok, expected in checks:
        if key not in entry or not ok(entry[key]):
            return (key if key in entry else f"{key} missing"), expected
    observer = entry["observer"]
    if not _is_number(observer.get("yaw_deg")):
        return "observer.yaw_deg", "a finite number (degrees)"
    position = observer.get("position")
    if position is not None and not (isinstance(position, list) and len(position) == 3
                                     and all(_is_number(v) and abs(v) <= MAX_COORD for v in position)):
        return "observer.position", f"null or [x, y, z], numbers within ±{MAX_COORD:g} m"
    return None


def read_graph_json(path: Path) -> list[dict]:
    """graph.json's ``scans`` entries through the checked JSON reader (a BOM dropped; bad bytes or JSON named),
    every number finite (Python's json reads NaN, which would become a NaN literal the page cannot parse), every
    entry holding what the page uses; else a named error (file, entry, what was expected)."""
    from oar_data.errors import NonFiniteError
    from oar_data.jsonio import load_json
    from pipelines.inspect_shards import non_finite

    doc = load_json(path, ExportFileError)
    bad = non_finite(doc)
    if bad:
        raise NonFiniteError(path, bad, "finite numbers (`oar predict` writes strict JSON)")
    entries = doc.get("scans") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise ExportFileError(path, "scans", "a non-empty list of entries, one per frame (docs/export-format.md)")
    for k, entry in enumerate(entries):
        problem = _entry_problem(entry)
        if problem is not None:
            raise ExportFileError(path, f"scans[{k}] {problem[0]}".rstrip(), problem[1] + " (docs/export-format.md)")
    return entries


def _predict_item(path: Path, frame) -> dict:
    """The one sub-graph of a frame of graph.h5 (`oar predict` writes the whole scan as one), checked by
    graph_format.read_h5_items; an unreadable file is an ExportFileError naming it."""
    from pipelines.graphs.graph_format import frame_tag, read_h5_items

    try:
        items = read_h5_items(path, frame)
    except OSError as e:  # not HDF5, truncated
        raise ExportFileError(path, f"file ({e})", "an HDF5 file `oar predict` wrote") from None
    if len(items) != 1:
        raise ExportFileError(path, f"frame {frame_tag(frame)}: {len(items)} sub-graph groups",
                              "one (`oar predict` writes the whole scan as one sub-graph)")
    return items[0]


def predict_scene(folder: Path) -> dict:
    """The scene of an `oar predict` folder: its objects, and per frame its graph (no ground truth). Both files
    are read through the checked readers (read_graph_json; graph_format's attributes and arrays)."""
    import h5py

    from pipelines.graphs.graph_format import POINTS, frame_tag, read_file_attrs
    from pipelines.graphs.graph_pictures import given_class_labels

    paths = {n: folder / n for n in (GRAPH_JSON, GRAPH_H5)}
    for name, path in paths.items():
        if not path.is_file():
            raise MissingFileError(path, name, "an `oar predict --out` folder (graph.json and graph.h5)")
    entries = read_graph_json(paths[GRAPH_JSON])
    ids = [int(i) for i in _predict_item(paths[GRAPH_H5], entries[0]["frame"])["object_ids"]]
    if len(ids) > MAX_OBJECTS:
        raise ExportFileError(paths[GRAPH_H5], f"{len(ids)} objects",
                              f"at most {MAX_OBJECTS} (the page's uint16 object indices)")
    with h5py.File(paths[GRAPH_H5], "r") as f:  # readable: _predict_item read it
        attrs = read_file_attrs(paths[GRAPH_H5], f)
        predicates, threshold = attrs["relationships"][1:], attrs["threshold"]
        if POINTS not in f:
            raise ExportFileError(paths[GRAPH_H5], f"dataset /{POINTS}",
                                  "the sampled points an `oar predict` of this version writes (predict again)")
        points0 = _finite_array(paths[GRAPH_H5], f, POINTS, (len(ids), None, 3))
        room = _room(paths[GRAPH_H5], f, ids)
    frames = []
    for k, entry in enumerate(entries):
        item = _predict_item(paths[GRAPH_H5], entry["frame"])
        keys = [str(i) for i in ids]
        if item["object_ids"].tolist() != ids or sorted(entry["objects"]) != sorted(keys):
            raise ExportFileError(paths[GRAPH_JSON], f"frame {frame_tag(entry['frame'])} objects",
                                  f"the {len(ids)} objects of the first frame, in the order of {paths[GRAPH_H5]}")
        missing = [i for i in keys if i not in entry["object_classes"]]
        if missing:
            raise ExportFileError(paths[GRAPH_JSON], f"scans[{k}] object_classes: object {missing[0]} missing",
                                  "the class used for every object")
        item["predicates"] = predicates
        index_of = {i: k for k, i in enumerate(ids)}
        pairs = _pairs([item], index_of)
        frames.append(_frame(entry["observer"], float(entry["frame"]), given_class_labels(item, entry), [item],
                             pairs, index_of, points0, judged=False))
    return {"scan": entries[0]["scan"], "source": "oar predict", "has_gt": False, "threshold": threshold,
            "objects": _objects(ids, points0), "pairs": _encode_pairs(pairs), "frames": frames,
            "predicates": predicates, "room": room}


def _export_groups(path: Path, f, tags: list[str], scan: str) -> tuple[list[int], list[str]]:
    """The shard indices of ``scan``'s sub-graphs in the first frame of an open graphs.h5, and every scan it holds;
    each group's attributes checked (graph_format.read_attr)."""
    import h5py

    from pipelines.graphs.graph_format import read_attr

    indices, scans = [], set()
    for name, g in f[tags[0]].items():
        if not isinstance(g, h5py.Group):
            raise ExportFileError(path, f"/{tags[0]}/{name}: not a group", "one group per sub-graph")
        s = read_attr(path, g, f"/{tags[0]}/{name}", "scan", "str")
        scans.add(s)
        if s == scan:
            indices.append(read_attr(path, g, f"/{tags[0]}/{name}", "index", "int"))
    return indices, sorted(scans)


def export_scene(folder: Path, scan: str, shards: str | None) -> dict:
    """The scene of one scan of an `oar export-graphs` folder: its sub-graphs merged (objects in first-seen order,
    per pair and predicate the best score), per exported frame, with ground truth; points from the shards."""
    import h5py

    from oar_data.schema import SPLITS
    from oar_data.stream import ShardSet
    from pipelines.graphs.graph_format import read_attr, read_file_attrs, read_h5_items
    from pipelines.graphs.graph_pictures import subgraph_labels
    from pipelines.inputs.observer import normalize_yaw

    path = folder / EXPORT_H5
    if not path.is_file():
        raise MissingFileError(path, EXPORT_H5, "an `oar export-graphs --out` folder written with --format h5")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ExportFileError(path, f"file ({e})", "an HDF5 file `oar export-graphs` wrote") from None
    with f:
        attrs = read_file_attrs(path, f)
        classes, predicates = tuple(attrs["classes"]), attrs["relationships"][1:]
        tags, threshold, split = attrs["frames"], attrs["threshold"], attrs["set"]
        shards = shards or read_attr(path, f, "/", "shards", "str")
        for tag in tags:
            try:
                float(tag)
            except ValueError:
                raise ExportFileError(path, f"/ attribute frames: {tag!r}", "frame angles in degrees") from None
        indices, scans = _export_groups(path, f, tags, scan)
    if split not in SPLITS:
        raise ExportFileError(path, f"/ attribute set = {split!r}", f"one of {', '.join(SPLITS)}")
    if not indices:
        shown = ", ".join(scans[:10]) + (", ..." if len(scans) > 10 else "")
        raise ExportFileError(path, f"scan {scan}", f"a scan of the export: {shown}")
    shard_set = ShardSet(shards, split)
    outside = [i for i in indices if not 0 <= i < len(shard_set)]
    if outside:
        raise ExportFileError(path, f"scan {scan}: sub-graph index {outside[0]}",
                              f"an index of the {len(shard_set)} sub-graphs of {shards} ({split})")
    shard_items = shard_set.items(indices, 0)
    ids: list[int] = []
    points: dict[int, np.ndarray] = {}
    for index, it in zip(indices, shard_items):
        if it["scan"] != scan:
            raise ExportFileError(path, f"scan {scan}: sub-graph index {index} is of scan {it['scan']} in {shards}",
                                  "the shards the export was made from (--shards)")
        for i, p in zip(it["object_ids"].tolist(), it["points"]):
            if i not in points:
                ids.append(i)
                points[i] = p
    points0 = np.stack([points[i] for i in ids])
    index_of = {i: k for k, i in enumerate(ids)}
    frames, pairs = [], None
    for tag in tags:
        theta = float(tag)
        items = [it for it in read_h5_items(path, theta) if it["scan"] == scan]
        unknown = sorted({int(i) for it in items for i in it["object_ids"]} - set(ids))
        if sorted(it["index"] for it in items) != sorted(indices) or unknown:
            what = f"object {unknown[0]}, not in its shards" if unknown else "other sub-graphs than the first frame"
            raise ExportFileError(path, f"frame {tag} scan {scan}: {what}",
                                  "the same sub-graphs of the same objects in every frame")
        frame_pairs = _pairs(items, index_of)
        if pairs is not None and set(frame_pairs) != set(pairs):
            raise ExportFileError(path, f"frame {tag} scan {scan}: edges", "the pairs of the first frame")
        pairs = pairs or frame_pairs  # every frame holds the same sub-graphs
        labels: dict[int, tuple[str, bool]] = {}
        for it in items:
            labels.update(zip(it["object_ids"].tolist(), subgraph_labels(it, classes)))
            it["predicates"] = predicates
        observer = {"yaw_deg": normalize_yaw(90.0 - theta), "position": None}  # θ = 90° − ψ
        frames.append(_frame(observer, theta, [labels[i] for i in ids], items, pairs, index_of, points0,
                             bool(items[0]["cardinal"])))
    return {"scan": scan, "source": "oar export-graphs", "has_gt": True, "threshold": threshold,
            "objects": _objects(ids, points0), "pairs": _encode_pairs(pairs), "frames": frames,
            "predicates": predicates}


# Inside <script type="application/json"> the HTML parser ends the element at "</script" and enters its
# double-escape state at "<!--<script": none of these characters may appear raw in the JSON. As \u escapes they
# are the same JSON strings; U+2028 / U+2029 too (line ends to a JavaScript reader of the text).
_SCRIPT_JSON = str.maketrans({c: f"\\u{ord(c):04x}" for c in "<>&\u2028\u2029"})


def script_json(value) -> str:
    """``value`` as JSON text safe inside a <script> element (see _SCRIPT_JSON): JSON.parse of the element's text
    gives ``value`` back, whatever its strings hold."""
    return json.dumps(value, separators=(",", ":")).translate(_SCRIPT_JSON)


def page(scene: dict) -> str:
    """The HTML text: the scene as JSON and the page's script, style and three.js inlined. Every string from a
    file is escaped for where it goes: the title as HTML text (html.escape), the scene as JSON inside a script
    element (``script_json``); view.js puts them into the page as text (textContent, setAttribute) only."""
    js = {name: (JS / name).read_text(encoding="utf-8") for name in PAGE_FILES}
    data = script_json(scene)
    title = html.escape(f"{scene['scan']}: {scene['source']}")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{title}</title>\n'
            f'<style>{js["view.css"]}</style></head>\n<body>\n'
            f'<script id="scene" type="application/json">{data}</script>\n'
            f'<script>{js["three-view.min.js"]}</script>\n<script>{js["view.js"]}</script>\n</body></html>\n')


def _not_an_input(folder: Path, out: Path) -> None:
    """The page must not replace what it was made from: --out naming graph.json, graph.h5 or graphs.h5 of INPUT
    (by another name too: a link, a relative path) is refused before anything is written."""
    import os

    for name in (GRAPH_JSON, GRAPH_H5, EXPORT_H5):
        source = folder / name
        if not source.is_file():
            continue
        same = os.path.samefile(out, source) if out.exists() else out.resolve() == source.resolve()
        if same:
            raise ValueError(f"--out {out}: expected a file other than the input {source} (the page would replace it)")


def run(cfg: ViewConfig) -> dict:
    """Write the view. Returns {"html": path, "bytes", "n_objects", "n_frames", "scan"}."""
    folder, out = Path(cfg.input), Path(cfg.out)
    if not folder.is_dir():
        raise MissingFileError(folder, "INPUT", "an `oar predict` or `oar export-graphs` output folder")
    if (folder / GRAPH_JSON).is_file():
        if cfg.scan is not None:
            raise ValueError(f"--scan: expected none for an `oar predict` folder ({folder}): it holds one scan")
        scene = predict_scene(folder)
    elif cfg.scan is None:
        raise ValueError(f"{folder}: expected --scan NAME for an `oar export-graphs` folder (or an `oar predict` "
                         "folder with graph.json)")
    else:
        scene = export_scene(folder, cfg.scan, cfg.shards)
    scene["directional"] = [c for c, n in enumerate(scene["predicates"]) if n in DIRECTIONAL]
    if out.is_dir():
        raise ValueError(f"{out}: is a folder: expected the name of the HTML file to write")
    _not_an_input(folder, out)
    made = make_dirs([*reversed(out.parent.parents), out.parent])
    try:
        write_text(out, page(scene))
    except BaseException:
        remove_empty(made)
        raise
    return {"html": str(out), "bytes": out.stat().st_size, "n_objects": len(scene["objects"]),
            "n_frames": len(scene["frames"]), "scan": scene["scan"]}
