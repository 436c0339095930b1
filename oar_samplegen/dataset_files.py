"""Write what a user of the real datasets has on disk: 3RScan scan folders and metadata, the 3DSSG_subset files."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from oar_data.atomic import dumps, write_text
from oar_data.frames import rotation_z
from oar_data.layout import (
    ALIGNED,
    CLASSES_TXT,
    RELATIONSHIPS_TXT,
    SEGS,
    SEMSEG,
    UNALIGNED,
    encode_transform,
    relationships_file,
    scans_file,
)
from oar_data.vocab import BUNDLED
from oar_samplegen.meshing import ScanMesh, instance_colors, vertex_labels
from oar_samplegen.ply_writer import write_ply
from oar_samplegen.rooms import Obj, linear


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """transform: (4, 4), points: (N, 3) -> (N, 3) float64."""
    return linear(transform[:3, :3], points) + transform[:3, 3]


def write_ply_file(path: Path, vertices: np.ndarray, mesh: ScanMesh) -> None:
    """One labels.instances PLY (ASCII) of mesh with the given (N, 3) vertex positions."""
    gid, nyu, eig, rio = vertex_labels(mesh.object_ids, mesh.labels)
    write_ply(path, vertices.astype(np.float32), instance_colors(mesh.object_ids), mesh.object_ids.astype(np.uint16),
              gid.astype(np.uint16), nyu.astype(np.uint8), eig.astype(np.uint8), rio.astype(np.uint8), mesh.faces)


def write_scan(folder: Path, scan_id: str, mesh: ScanMesh, objects: list[Obj], room_to_aligned: np.ndarray,
               room_to_own: np.ndarray, is_reference: bool) -> None:
    """A scan folder: aligned and own-frame PLY (a byte copy for a reference), semseg and segments."""
    folder.mkdir(parents=True, exist_ok=True)
    write_ply_file(folder / ALIGNED, apply(room_to_aligned, mesh.vertices), mesh)
    if is_reference:
        shutil.copyfile(folder / ALIGNED, folder / UNALIGNED)
    else:
        write_ply_file(folder / UNALIGNED, apply(room_to_own, mesh.vertices), mesh)
    write_text(folder / SEMSEG, dumps(semseg(scan_id, mesh, objects, room_to_own)))
    write_text(folder / SEGS, dumps({"segIndices": mesh.segments.tolist()}))


def semseg(scan_id: str, mesh: ScanMesh, objects: list[Obj], room_to_own: np.ndarray) -> dict:
    """semseg.v2.json content: one segGroup per labelled object, oriented boxes in the scan's own frame."""
    groups = []
    for index, obj in enumerate(o for o in objects if o.oid in mesh.labels):
        axes = room_to_own[:3, :3] @ rotation_z(obj.yaw, radians=True)  # box axes as columns
        centre = apply(room_to_own, obj.to_room(((obj.lo + obj.hi) / 2)[None]))[0]
        segs = np.unique(mesh.segments[mesh.object_ids == obj.oid])
        groups.append({"id": obj.oid, "objectId": obj.oid, "partId": obj.oid, "index": index, "label": obj.label,
                       "segments": segs.tolist(),
                       "obb": {"centroid": _floats(centre), "axesLengths": _floats(np.maximum(obj.hi - obj.lo, 0.01)),
                               "normalizedAxes": _floats(axes.T.ravel())}})
    return {"scan_id": scan_id, "segGroups": groups}


def _floats(a: np.ndarray) -> list[float]:
    return [round(float(v), 6) for v in a]


def write_rscan_json(path: Path, environments: list[dict]) -> None:
    """3RScan.json: the real file's layout (sorted keys, 2-space indent)."""
    write_text(path, dumps(environments, path, indent=2, sort_keys=True) + "\n")


def environment_entry(reference: str, split: str, rescans: list[dict]) -> dict:
    return {"ambiguity": [], "reference": reference, "scans": rescans, "type": split}


def rescan_entry(rescan_id: str, transform: np.ndarray, removed: tuple, moved: dict, room_to_ref: np.ndarray) -> dict:
    """One rescan of 3RScan.json; rigid: moved instances with their motion in the reference frame."""
    inv = np.linalg.inv(room_to_ref)
    rigid = [{"instance_reference": oid, "instance_rescan": oid, "symmetry": 0,
              "transform": encode_transform(room_to_ref @ motion @ inv)} for oid, motion in sorted(moved.items())]
    return {"nonrigid": [], "reference": rescan_id, "removed": list(removed), "rigid": rigid,
            "transform": encode_transform(transform)}


def subgraph_entry(scan_id: str, split: int, members: list[int], labels: dict, rows: list[list]) -> dict:
    """One relationships_*.json entry, keys in the official file's order."""
    return {"split": split, "objects": {str(m): labels[m] for m in members}, "relationships": rows, "scan": scan_id}


def write_ssg(folder: Path, entries: dict[str, list[dict]], split_ids: dict[str, list[str]]) -> None:
    """3DSSG_subset: vocabularies (byte copies), relationships_{train,validation}.json and the split lists."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in (CLASSES_TXT, RELATIONSHIPS_TXT):
        shutil.copyfile(BUNDLED / name, folder / name)
    for split in ("train", "validation"):
        write_text(folder / relationships_file(split), dumps({"scans": entries[split]}))
        write_text(folder / scans_file(split), "".join(f"{s}\n" for s in split_ids[split]))
