"""Turn VL-SAT's validation outputs into an `oar evaluate --predictions` JSON file (docs/export-format.md).

    python bench/tools/convert_vlsat.py --ssg 3DSSG_subset --rscan 3RScan \
        --dump 0=dump_0 --dump 90=dump_90 --dump 180=dump_180 --dump 270=dump_270 --out vlsat.json \
        [--model VL-SAT] [--seed 0] [--obj logits|log-probs|probs] [--rel probs|logits] [--label-file NAME]

Code base: VL-SAT (https://github.com/wz7in/CVPR2023-VLSAT). These files of it were read to learn what its
evaluation sees (nothing is taken from them; this script only reads its outputs and the dataset):

- ``src/model/model.py``, ``MMGNet.validation``: the validation loader runs with batch size 1, unshuffled, over
  ``dataset_valid``, so call i of ``process_val`` is sub-graph ``dataset_valid.scans[i]``. What it saves with EVAL
  set (``topk_*_list.npy``, ``cls_matrix_list.npy``, ``sub/obj/rel_scores_list.npy``) is one row per ground-truth
  triplet: no sub-graph or object ids and nothing for `none` pairs, not enough to rebuild the probabilities of a
  sub-graph. Hence the one-line hook below.
- ``src/model/SGFN_MMG/model.py``, ``Mmgnet.process_val``: its forward gives ``obj_logits_3d`` (K, 160), which
  ``evaluate_triplet_topk`` (``src/utils/eva_utils_acc.py``, use_clip=True) turns into probabilities by a softmax,
  and ``rel_cls_3d`` (E, 26), per-predicate probabilities (multi_rel_outputs: compared with 0.5 as they are).
- ``src/dataset/dataset_3dssg.py``, ``SSGDatasetGraph``: ``scans`` are ``<scan>_<split>`` of
  ``relationships_validation.json`` in file order, those of scans listed in ``validation_scans.txt``
  (fa79392f-7766-2d5c-869a-f5d6cfb62fc6 skipped with the v2 labels PLY); a sub-graph's objects are its
  ``objects`` ids, in the JSON's order, that occur in the scan's labels PLY (0, the background, never); its pairs
  all ordered pairs (i, j), i != j, i-major; the predicate columns ``relationships.txt`` less ``none``: ours.

The hook, in ``Mmgnet.process_val`` right after the forward (a counter ``n`` kept on the model):
``np.savez(f"{DUMP}/{n:06d}.npz", obj=obj_logits_3d.detach().cpu().numpy(), rel=rel_cls_3d.detach().cpu().numpy())``.
Run VL-SAT's evaluation once per frame θ on the copy `oar turn-dataset` wrote for θ, each into its own DUMP (the
objects and their order are the same in every copy: the turn moves points, not instance ids). Then score with
``oar evaluate --predictions vlsat.json --shards SHARDS``; sub-graphs whose objects our preprocessing filtered
differently are named there, not dropped here.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from oar_data.layout import ALIGNED  # noqa: E402
from oar_data.ply import read_ply  # noqa: E402
from oar_data.ssg import read_split_list  # noqa: E402
from pipelines.inputs.predictions_input import json_subgraph, write_json  # noqa: E402

SKIPPED_WITH_V2 = "fa79392f-7766-2d5c-869a-f5d6cfb62fc6"  # VL-SAT leaves it out: its v2 PLY and segments disagree
V2_LABELS = ALIGNED


def subgraphs(ssg: Path, rscan: Path, label_file: str) -> list[dict]:
    """VL-SAT's validation sub-graphs in its order: {"scan", "split", "object_ids", "edges"} (see the docstring)."""
    data = json.loads((ssg / "relationships_validation.json").read_text(encoding="utf-8"))
    listed = ssg / "validation_scans.txt"
    keep = set(read_split_list(listed)) if listed.is_file() else None
    present: dict[str, set] = {}  # scan -> instance ids in its labels PLY, read once per scan
    out = []
    for entry in data["scans"]:
        scan = entry["scan"]
        if (keep is not None and scan not in keep) or (scan == SKIPPED_WITH_V2 and label_file == V2_LABELS):
            continue
        if scan not in present:
            present[scan] = set(np.unique(read_ply(rscan / scan / label_file).object_ids).tolist()) - {0}
        ids = [int(i) for i in entry["objects"] if int(i) in present[scan]]
        edges = [(i, j) for i in range(len(ids)) for j in range(len(ids)) if i != j]
        out.append({"scan": scan, "split": int(entry["split"]), "object_ids": ids,
                    "edges": np.array(edges, dtype=np.int64).reshape(-1, 2)})
    return out


def probabilities(a: np.ndarray, kind: str, axis_softmax: bool) -> np.ndarray:
    """logits -> softmax (objects) or sigmoid (predicates); log-probs -> exp; probs as they are."""
    a = np.asarray(a, dtype=np.float64)
    if kind == "logits" and axis_softmax:
        e = np.exp(a - a.max(axis=1, keepdims=True))  # shifted: large logits do not overflow
        return e / e.sum(axis=1, keepdims=True)
    if kind == "logits":
        return 1 / (1 + np.exp(-a))
    return np.exp(a) if kind == "log-probs" else a


def convert(sgs: list[dict], dump: Path, obj_kind: str, rel_kind: str) -> list[dict]:
    """One frame's dump folder (``NNNNNN.npz`` per process_val call, in call order) -> its JSON sub-graphs."""
    files = sorted(dump.glob("*.npz"))
    if len(files) != len(sgs):
        raise SystemExit(f"{dump}: {len(files)} .npz files: expected one per VL-SAT validation sub-graph, {len(sgs)}")
    out = []
    for sg, path in zip(sgs, files):
        with np.load(path) as z:
            obj, rel = z["obj"], z["rel"]
        k, e = len(sg["object_ids"]), len(sg["edges"])
        if obj.ndim != 2 or len(obj) != k or rel.ndim != 2 or len(rel) != e:
            raise SystemExit(f"{path}: obj {obj.shape}, rel {rel.shape}: expected ({k}, C) and ({e}, R) for "
                             f"{sg['scan']}_{sg['split']} (is the dump in VL-SAT's validation order?)")
        out.append(json_subgraph(sg["scan"], sg["split"], sg["object_ids"], probabilities(obj, obj_kind, True),
                                 sg["edges"], probabilities(rel, rel_kind, False)))
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ssg", type=Path, required=True, help="the 3DSSG folder VL-SAT read (relationships_validation."
                   "json, validation_scans.txt)")
    p.add_argument("--rscan", type=Path, required=True, help="the 3RScan folder VL-SAT read (its labels PLYs)")
    p.add_argument("--dump", action="append", required=True, metavar="THETA=DIR",
                   help="a frame and the folder its hooked VL-SAT run wrote; repeat per frame")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--model", default="VL-SAT", help="the row's name; files of one name are aggregated as seeds")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--obj", choices=("logits", "log-probs", "probs"), default="logits",
                   help="what the dump's obj holds (logits: VL-SAT's Mmgnet, softmaxed in its evaluation)")
    p.add_argument("--rel", choices=("probs", "logits"), default="probs",
                   help="what the dump's rel holds (probs: VL-SAT's multi-label sigmoid outputs)")
    p.add_argument("--label-file", default=V2_LABELS, help="the labels PLY VL-SAT's config names (dataset.label_file)")
    args = p.parse_args(argv)
    sgs = subgraphs(args.ssg, args.rscan, args.label_file)
    frames = {}
    for spec in args.dump:
        theta, _, folder = spec.partition("=")
        if not folder or not theta.lstrip("-").isdigit():
            raise SystemExit(f"--dump {spec!r}: expected THETA=DIR, such as 90=dump_90")
        frames[int(theta)] = convert(sgs, Path(folder), args.obj, args.rel)
    write_json(args.out, frames, model=args.model, seed=args.seed)
    print(f"{len(sgs)} sub-graphs in {len(frames)} frames -> {args.out}")


if __name__ == "__main__":
    main()
