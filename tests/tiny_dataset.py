"""A literal 4-object scene in the real 3RScan / 3DSSG layout: a reference scan and a rescan (unaligned only)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

REF, RESCAN = "00000000-0000-4000-8000-000000000001", "00000000-0000-4000-8000-000000000002"
VOCAB = Path(__file__).resolve().parents[1] / "oar_data" / "vocab"
# id: (label, centre, size); floor at z = 0, the room axis-aligned in the reference frame.
OBJECTS = {1: ("floor", (0.0, 0.0, -0.01), (4.0, 4.0, 0.02)),
           2: ("table", (0.0, 0.0, 0.375), (1.2, 0.8, 0.75)),
           3: ("chair", (-1.0, 0.1, 0.45), (0.5, 0.5, 0.9)),
           4: ("lamp", (1.2, -0.9, 0.8), (0.3, 0.3, 1.6)),
           5: ("zz not a 3dssg class", (1.5, 1.5, 0.2), (0.2, 0.2, 0.4))}
RELS = [[2, 1, 15, "standing on"], [3, 1, 15, "standing on"], [4, 1, 15, "standing on"],
        [3, 2, 2, "left"], [2, 3, 3, "right"], [3, 2, 6, "close by"],
        [4, 2, 3, "right"], [4, 2, 4, "front"], [2, 4, 2, "left"], [2, 4, 5, "behind"],
        [4, 3, 10, "higher than"], [3, 4, 11, "lower than"], [2, 3, 8, "bigger than"], [3, 2, 9, "smaller than"]]
VIEW_YAWS = (0.0, 30.0, 90.0, -90.0)  # `oar predict --yaw` of the view tests: four distinct frames
RESCAN_T = np.array([[0.0, -1.0, 0.0, 0.5], [1.0, 0.0, 0.0, -0.25], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


# The model sizes of the tests that train on shards: every part of OAR, at sizes a 2-core CPU trains in seconds.
SMALL_MODEL = {"hidden": 32, "gnn_heads": 4, "fsoe_dim": 32, "fsoe_heads": 2}


def small_model(**switches):
    """The ModelConfig of those tests (SMALL_MODEL), with ``switches`` on top."""
    from oar_model import ModelConfig

    return ModelConfig(**SMALL_MODEL, **switches)


def box(centre, size, subdiv: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box surface as a grid mesh: (V, 3) vertices, (F, 3) faces."""
    g = np.linspace(-0.5, 0.5, subdiv + 1)
    verts, faces = [], []
    for axis in range(3):
        for sign in (-0.5, 0.5):
            u, v = np.meshgrid(g, g, indexing="ij")
            p = np.zeros((u.size, 3))
            others = [a for a in range(3) if a != axis]
            p[:, axis], p[:, others[0]], p[:, others[1]] = sign, u.ravel(), v.ravel()
            base = sum(len(x) for x in verts)
            n = subdiv + 1
            for i in range(subdiv):
                for j in range(subdiv):
                    a, b = base + i * n + j, base + (i + 1) * n + j
                    c, d = a + 1, b + 1
                    faces += [[a, b, d], [a, d, c]]
            verts.append(p)
    v = np.concatenate(verts) * np.asarray(size) + np.asarray(centre)
    return v.astype(np.float32), np.asarray(faces, np.int64)


def scene_mesh(objects: dict) -> dict:
    vs, fs, ids, off = [], [], [], 0
    for oid, (_, c, s) in objects.items():
        v, f = box(c, s)
        vs.append(v)
        fs.append(f + off)
        ids.append(np.full(len(v), oid))
        off += len(v)
    v, ids = np.concatenate(vs), np.concatenate(ids).astype(np.uint16)
    n = len(v)
    return {"vertices": v, "colors": np.zeros((n, 3), np.uint8), "object_ids": ids, "global_ids": ids.copy(),
            "nyu40": np.zeros(n, np.uint8), "eigen13": np.zeros(n, np.uint8), "rio27": np.zeros(n, np.uint8),
            "faces": np.concatenate(fs)}


def write_tiny_dataset(root: Path) -> tuple[Path, Path]:
    """root/3RScan and root/3DSSG_subset; the rescan holds only the unaligned PLY (moved by RESCAN_T⁻¹)."""
    from oar_samplegen.ply_writer import write_ply

    rscan, ssg = root / "3RScan", root / "3DSSG_subset"
    mesh = scene_mesh(OBJECTS)
    for scan in (REF, RESCAN):
        (rscan / scan).mkdir(parents=True)
        seg = {"scan_id": scan, "segGroups": [
            {"id": i, "objectId": i, "partId": i, "index": i - 1, "label": lab, "segments": [i],
             "obb": {"centroid": list(c), "axesLengths": list(s), "normalizedAxes": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}
            for i, (lab, c, s) in OBJECTS.items()]}
        (rscan / scan / "semseg.v2.json").write_text(json.dumps(seg))
    write_ply(rscan / REF / "labels.instances.align.annotated.v2.ply", **mesh)
    inv = np.linalg.inv(RESCAN_T)
    moved = dict(mesh, vertices=(mesh["vertices"] @ inv[:3, :3].T + inv[:3, 3]).astype(np.float32))
    write_ply(rscan / RESCAN / "labels.instances.annotated.v2.ply", **moved)
    meta = [{"reference": REF, "type": "train", "ambiguity": [],
             "scans": [{"reference": RESCAN, "transform": RESCAN_T.T.ravel().tolist()}]}]
    (rscan / "3RScan.json").write_text(json.dumps(meta))
    ssg.mkdir(parents=True)
    for f in ("classes.txt", "relationships.txt"):
        shutil.copy(VOCAB / f, ssg / f)
    objects = {str(i): lab for i, (lab, _, _) in OBJECTS.items()}
    train = {"scans": [{"scan": REF, "split": 1, "objects": objects, "relationships": RELS}]}
    val = {"scans": [{"scan": RESCAN, "split": 1, "objects": objects, "relationships": RELS},
                     {"scan": RESCAN, "split": 2, "objects": {k: objects[k] for k in ("1", "2", "3")},
                      "relationships": [r for r in RELS if r[0] != 4 and r[1] != 4]}]}
    (ssg / "relationships_train.json").write_text(json.dumps(train))
    (ssg / "relationships_validation.json").write_text(json.dumps(val))
    (ssg / "train_scans.txt").write_text(REF + "\n")
    (ssg / "validation_scans.txt").write_text(RESCAN + "\n")
    return rscan, ssg
