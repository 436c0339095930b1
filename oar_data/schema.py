"""The shard schema, in one place: every array's name, dtype and shape, and the schema version.

A shard is a zarr v3 group holding several sub-graphs concatenated along their first axis, with CSR offsets:
sub-graph s owns objects ``obj_ptr[s]:obj_ptr[s+1]`` and edges ``edge_ptr[s]:edge_ptr[s+1]``.
Shapes use S (sub-graphs), K (objects), E (edges), P (points per object), F = 4 cardinal frames, A = the 24
angles of oar_data.rule_labels. An optional array is written only when its input exists; manifest.json lists the
arrays a folder's shards hold, and says so under its own key (``rule_labels``), which the readers check.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oar_data.descriptors import D_DEP, D_ETA, D_IND, D_UNI
from oar_data.frames import CARDINAL
from oar_data.registry import SPLITS as SPLITS  # the split codes of sg_split, re-exported for the readers
from oar_data.rule_labels import RULE_ANGLES
from oar_data.types import DIRECTIONAL
from oar_data.vocab import N_PREDICATES

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class ArraySpec:
    name: str
    dtype: str
    axis: str            # which count the first axis runs over: "S+1", "S", "K" or "E"
    tail: tuple          # trailing shape; "P" is the points per object
    doc: str
    optional: bool = False  # written only when its input exists (see RULE_ARRAY)


ARRAYS = (
    ArraySpec("obj_ptr", "int64", "S+1", (), "CSR offsets of each sub-graph's objects"),
    ArraySpec("edge_ptr", "int64", "S+1", (), "CSR offsets of each sub-graph's edges"),
    ArraySpec("sg_split", "uint8", "S", (), "0 = train, 1 = validation"),
    ArraySpec("sg_scan", "int32", "S", (), "index into the shard's scan list in manifest.json"),
    ArraySpec("sg_number", "int32", "S", (), "the sub-graph's `split` key in the 3DSSG JSON"),
    ArraySpec("obj_class", "int16", "K", (), "class id 0..159 (classes.txt line)"),
    ArraySpec("obj_instance", "int32", "K", (), "3RScan objectId"),
    ArraySpec("obj_points", "float32", "K", ("P", 3), "sampled points, reference-aligned scan frame (θ = 0)"),
    ArraySpec("obj_eta", "float32", "K", (D_ETA,), "η: yaw-invariant shape/scale statistics"),
    ArraySpec("edge_pairs", "int16", "E", (2,), "(subject, object) local object indices, all ordered pairs"),
    ArraySpec("edge_labels", "uint8", "E", (N_PREDICATES,), "multi-hot in the reference frame (θ = 0)"),
    ArraySpec("d_ind", "float32", "E", (D_IND,), "observer-independent descriptor (same in every frame)"),
    ArraySpec("d_dep", "float32", "E", (len(CARDINAL), D_DEP), "observer-dependent descriptor per frame"),
    ArraySpec("d_uni", "float32", "E", (len(CARDINAL), D_UNI), "anchors' unified descriptor per frame"),
    ArraySpec("rule_dir", "uint8", "E", (len(RULE_ANGLES), len(DIRECTIONAL)),
              "directional labels (left, right, front, behind) of a generated benchmark's rule at every 15°; "
              "only from an oar_directional_rule.json", optional=True),
)
BY_NAME = {a.name: a for a in ARRAYS}
RULE_ARRAY = "rule_dir"
REQUIRED = tuple(a for a in ARRAYS if not a.optional)


def present(arrays) -> tuple[ArraySpec, ...]:
    """The specs of ``arrays`` (a dict or names): every required one, and the optional ones it holds."""
    return tuple(a for a in ARRAYS if not a.optional or a.name in arrays)


def shape_of(spec: ArraySpec, counts: dict[str, int], points: int) -> tuple[int, ...]:
    """Full shape from the counts {"S": .., "K": .., "E": ..}."""
    n = counts["S"] + 1 if spec.axis == "S+1" else counts[spec.axis]
    return (n,) + tuple(points if t == "P" else t for t in spec.tail)


def check_arrays(arrays: dict[str, np.ndarray], points: int) -> dict[str, int]:
    """Internal invariant: the writer's arrays follow the schema; returns the counts."""
    counts = {"S": len(arrays["sg_split"]), "K": len(arrays["obj_class"]), "E": len(arrays["edge_pairs"])}
    for spec in present(arrays):
        a = arrays[spec.name]
        assert a.dtype == np.dtype(spec.dtype), (spec.name, a.dtype)
        assert a.shape == shape_of(spec, counts, points), (spec.name, a.shape)
    return counts
