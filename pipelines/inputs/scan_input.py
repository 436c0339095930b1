"""Reading one scan for `oar predict`: which folder or file makes a scan, its labelled vertices in the reference
frame, the given classes, the objects to relate and their sampled points.

Each input format is a pair of small functions in FORMATS: ``resolve`` (the path -> a ScanSource: the scan's id,
its 3RScan.json transforms; cheap, so a bad input fails before the checkpoint is read) and ``read`` (the
ScanSource -> a Scan, the one in-memory scan every format gives). The first format whose ``claims`` accepts the
path reads it. Today: "scannet" (a ScanNet v2 scene folder, oar_data/scannet.py, its raw categories mapped to the
classes by oar_data/label_map.py), "3rscan" (a 3RScan scan folder) and "mesh" (any mesh or point cloud file with
per-vertex instances). The points are sampled exactly as `oar preprocess` samples them
(oar_data.convert.sample_scan_objects: same function, same seed rule keyed by the scan id), whatever the format.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oar_data.errors import InstanceError, MissingFileError, UnknownObjectError
from oar_data.layout import ALIGNED, RSCAN_JSON, SEMSEG, UNALIGNED
from oar_data.mesh import MeshScan, has_object_id, mesh_scan_id, read_instances, read_labels, read_mesh


@dataclass(frozen=True)
class ScanRequest:
    """What the options name: the scan (``scan``: a folder or file) and the files and objects that complete it.
    ``objects`` None: every object with vertices."""

    scan: str
    rscan_json: str | None = None
    instances: str | None = None
    labels: str | None = None
    objects: tuple[int, ...] | None = None


@dataclass(frozen=True)
class ScanSource:
    """Where the scan comes from, resolved before anything heavy is read.

    kind: the FORMATS entry that reads it; scan_id keys the seed rule and names the graph;
    to_reference: the scan's rescan -> reference (4, 4) transform from 3RScan.json (identity for a reference
    scan), None when no 3RScan.json lists it; rscan_json: the file it came from."""

    kind: str
    path: Path
    scan_id: str
    rscan_json: Path | None = None
    transforms: dict = field(default_factory=dict)

    @property
    def to_reference(self) -> np.ndarray | None:
        return self.transforms.get(self.scan_id)


@dataclass(frozen=True)
class Scan:
    """One scan in memory, whatever its format. geometry: its labelled vertices in the reference frame (a
    oar_data PlyScan or MeshScan: vertices, faces, object_ids, path); given: instance id -> the given class name
    (None: unknown, the model's prediction is used); object_ids: the objects to relate, in output order;
    colors: (N, 3) uint8 recorded RGB per vertex where the format has it (ScanNet), else None; notes: what
    graph.json adds about the labels (the raw labels, and those the label map left unknown)."""

    source: ScanSource
    geometry: object
    given: dict[int, str | None]
    object_ids: list[int]
    colors: np.ndarray | None = None
    notes: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ScanFormat:
    claims: Callable[[Path], bool]                              # an existing path: is it a scan of this format?
    resolve: Callable[[Path, ScanRequest], ScanSource]
    read: Callable[[ScanSource, ScanRequest, tuple[str, ...]], Scan]


def resolve_source(request: ScanRequest) -> ScanSource:
    """The scan folder or file, its id and its 3RScan.json transforms."""
    path = Path(request.scan)
    if not path.exists():
        raise MissingFileError(path, "--scan", "a ScanNet v2 scene folder, a 3RScan scan folder or a mesh / point "
                               "cloud file")
    kind = next(k for k, f in FORMATS.items() if f.claims(path))
    return FORMATS[kind].resolve(path, request)


def read_scan(src: ScanSource, request: ScanRequest, classes: tuple[str, ...]) -> Scan:
    """The scan's geometry, given classes (--labels names ``classes``, the checkpoint's) and objects."""
    return FORMATS[src.kind].read(src, request, classes)


def sample_points(scan: Scan, n_points: int, seed: int) -> np.ndarray:
    """(K, P, 3) float32 points of the scan's objects in the reference frame, in the order of ``object_ids``."""
    from oar_data.convert import sample_scan_objects

    pts = sample_scan_objects(scan.geometry, scan.source.scan_id, scan.object_ids, n_points, seed)
    return np.stack([pts[i] for i in scan.object_ids])


# ----------------------------------------------------------------------------------------------- every format
def _transforms(request: ScanRequest, beside: Path | None) -> tuple[Path | None, dict]:
    """(the 3RScan.json read, its transforms by scan id): --rscan-json, else ``beside`` when it is a file."""
    from oar_data.rscan import read_3rscan_json, transforms_by_scan

    rscan_json = Path(request.rscan_json) if request.rscan_json else (beside if beside and beside.is_file()
                                                                       else None)
    return rscan_json, transforms_by_scan(read_3rscan_json(rscan_json)) if rscan_json else {}


def _scan(src: ScanSource, geometry, given: dict[int, str | None], request: ScanRequest,
          colors: np.ndarray | None = None, raw: dict[int, str] | None = None) -> Scan:
    """The common end of every reader: the objects to relate, and --labels checked against the scan's ids.
    ``raw``: the scan's own labels where a label map gave ``given`` (listed, and the unmapped ones, in notes)."""
    ids = choose_objects(geometry, request.objects)
    if request.labels is not None:
        have = set(np.unique(geometry.object_ids).tolist())
        unknown = [i for i in given if i not in have]
        if unknown:
            raise UnknownObjectError(request.labels, f"instance ids {unknown[:10]}",
                                     f"ids of objects with vertices in {geometry.path}")
    notes = {}
    if raw is not None:
        from oar_data.label_map import SCANNET_MAP

        notes = {"label_map": SCANNET_MAP.name, "raw_labels": {str(i): raw.get(i) for i in ids},
                 "unmapped_labels": {str(i): raw.get(i) for i in ids if given.get(i) is None}}
    return Scan(src, geometry, given, ids, colors, notes)


def choose_objects(geometry, wanted: tuple[int, ...] | None) -> list[int]:
    """The object ids to predict: ``wanted`` in its order (each must have vertices), else every id >= 1 with
    vertices, ascending."""
    present = [int(i) for i in np.unique(np.asarray(geometry.object_ids)) if i >= 1]
    if wanted is None:
        if len(present) < 2:
            raise InstanceError(geometry.path, f"{len(present)} object(s) with vertices", "at least 2 objects "
                                "(instance ids >= 1) to relate")
        return present
    have = set(present)
    missing = [i for i in wanted if i not in have]
    if missing:
        shown = ", ".join(map(str, present[:20])) + (", ..." if len(present) > 20 else "")
        raise UnknownObjectError(geometry.path, f"--objects {', '.join(map(str, missing))}",
                                 f"object ids with vertices in the scan: {shown}")
    return list(wanted)


def _semseg_labels(semseg: Path) -> dict[int, str | None]:
    """The raw labels of a 3RScan semseg.v2.json (those outside the checkpoint's classes are unknown later)."""
    from oar_data.rscan import read_semseg

    return {i: g.label for i, g in read_semseg(semseg).items()}


# ----------------------------------------------------------------------------------------------- 3RScan folder
def _resolve_3rscan(path: Path, request: ScanRequest) -> ScanSource:
    """A scan folder: its name is the scan id; the 3RScan.json beside it (or --rscan-json) moves a rescan."""
    from oar_data.ids import check_scan_id

    path = path.resolve()
    if request.instances is not None:
        raise ValueError(f"--instances: expected none for a 3RScan scan folder ({path}): its PLY holds objectId")
    scan_id = check_scan_id(path, "scan folder name", path.name)
    return ScanSource("3rscan", path, scan_id, *_transforms(request, path.parent / RSCAN_JSON))


def _read_3rscan(src: ScanSource, request: ScanRequest, classes: tuple[str, ...]) -> Scan:
    """--labels or the folder's semseg.v2.json (read first: it is small and must be there), then the aligned PLY,
    else the unaligned one moved by the scan's 3RScan.json transform."""
    from oar_data.scan import check_rigid, load_scan

    semseg = src.path / SEMSEG
    if request.labels is not None:
        given = read_labels(request.labels, classes)
    elif not semseg.is_file():
        raise MissingFileError(semseg, "instance labels", f"{SEMSEG} in the scan folder, or --labels FILE")
    else:
        given = _semseg_labels(semseg)
    if not (src.path / ALIGNED).is_file() and (src.path / UNALIGNED).is_file():
        meta = src.rscan_json or src.path.parent / RSCAN_JSON
        if src.to_reference is None:
            raise MissingFileError(meta, f"scan {src.scan_id} transform",
                                   f"an entry with a transform for a scan that has only {UNALIGNED} "
                                   "(give the 3RScan.json with --rscan-json)")
        check_rigid(meta, src.scan_id, src.to_reference)
    geometry = load_scan(src.path.parent, src.scan_id, {src.scan_id: src.to_reference})
    return _scan(src, geometry, given, request)


# ----------------------------------------------------------------------------------------------- mesh file
def _resolve_mesh(path: Path, request: ScanRequest) -> ScanSource:
    """A mesh or point cloud file: its stem is the scan id; a 3RScan.json only with --rscan-json (for a pose)."""
    return ScanSource("mesh", path, mesh_scan_id(path), *_transforms(request, None))


def _read_mesh(src: ScanSource, request: ScanRequest, classes: tuple[str, ...]) -> Scan:
    """The instances: a 3RScan labels PLY's own objectId, else --instances (one id per vertex; it also overrides
    objectId). The classes: --labels, else the semseg.v2.json beside a labels PLY read with its own objectId, else
    none (every class predicted)."""
    semseg = src.path.parent / SEMSEG
    if request.labels is not None:
        given = read_labels(request.labels, classes)
    elif (request.instances is None and semseg.is_file() and src.path.suffix.lower() == ".ply"
          and has_object_id(src.path)):
        given = _semseg_labels(semseg)
    else:
        given = {}
    return _scan(src, _mesh_geometry(src.path, request.instances), given, request)


def _mesh_geometry(path: Path, instances: str | None):
    """A PlyScan for a labels PLY read with its own objectId, else a MeshScan with the --instances ids."""
    if path.suffix.lower() == ".ply" and has_object_id(path):
        from oar_data.ply import read_ply

        ply = read_ply(path)
        if instances is None:
            return ply
        return MeshScan(str(path), ply.vertices, ply.faces, read_instances(instances, path, len(ply.vertices)))
    vertices, faces = read_mesh(path)
    if instances is None:
        raise InstanceError(path, "per-vertex instance ids",
                            "--instances FILE (one instance id per vertex, .npy or text) for a mesh without the "
                            "3RScan objectId property")
    return MeshScan(str(path), vertices, faces, read_instances(instances, path, len(vertices)))


# ----------------------------------------------------------------------------------------------- ScanNet folder
def _is_scannet(path: Path) -> bool:
    from oar_data.scannet import scene_id

    return path.is_dir() and scene_id(path) is not None


def _resolve_scannet(path: Path, request: ScanRequest) -> ScanSource:
    """A ScanNet v2 scene folder: its scene id (the folder's name, else its files' prefix) is the scan id; every
    required file must be there (the first missing one is named before the checkpoint is read)."""
    from oar_data.ids import check_scan_id
    from oar_data.scannet import check_layout, scene_id

    path = path.resolve()
    for option, value in (("--instances", request.instances), ("--rscan-json", request.rscan_json)):
        if value is not None:
            raise ValueError(f"{option}: expected none for a ScanNet scene folder ({path}): its aggregation.json "
                             "and segs.json give the instances, its .txt the alignment")
    scene = check_scan_id(path, "ScanNet scene id", scene_id(path))
    check_layout(path, scene)
    return ScanSource("scannet", path, scene)


def _read_scannet(src: ScanSource, request: ScanRequest, classes: tuple[str, ...]) -> Scan:
    """The aligned mesh with its instances; the classes: --labels, else the raw categories through the shipped
    label map (oar_data/vocab/scannet_to_3dssg.txt): one it does not hold, or one outside the checkpoint's
    classes, stays unknown and is predicted."""
    from oar_data.label_map import read_label_map
    from oar_data.scannet import read_scene

    scene = read_scene(src.path, src.scan_id)
    geometry = MeshScan(scene.path, scene.vertices, scene.faces, scene.object_ids)
    if request.labels is not None:
        return _scan(src, geometry, read_labels(request.labels, classes), request, scene.colors)
    table = read_label_map()
    given = {i: (c if (c := table.of_raw(label)) in classes else None) for i, label in scene.labels.items()}
    return _scan(src, geometry, given, request, scene.colors, scene.labels)


# Tried in order: a folder of ScanNet's files is a ScanNet scene, another folder a 3RScan scan; anything else a
# mesh file.
FORMATS = {
    "scannet": ScanFormat(_is_scannet, _resolve_scannet, _read_scannet),
    "3rscan": ScanFormat(Path.is_dir, _resolve_3rscan, _read_3rscan),
    "mesh": ScanFormat(lambda path: not path.is_dir(), _resolve_mesh, _read_mesh),
}
