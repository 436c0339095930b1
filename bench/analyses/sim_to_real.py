"""Sim-to-real: models trained on generated data, and a class-pair prior, scored on generated and on real shards.

    python bench/analyses/sim_to_real.py --checkpoint runs/oar/best.pt --checkpoint runs/base/best.pt \\
        --generated SHARDS --real dev=DEV_SHARDS [--real NAME=SHARDS ...] \\
        [--prior-rows REAL/3DSSG_subset/relationships_train.json] [--out DIR]

SHARDS: `oar preprocess` output of an `oar make-samples` set (its train split fits the prior, its validation split
is the set labelled "generated": results on generated data). DEV_SHARDS: the same preprocess run on real 3RScan +
3DSSG folders; each ``--real NAME=SHARDS`` is a set labelled NAME. Every set is scored on its ``--split``
(validation by default). Checkpoints: `oar train` runs; each must fit every set's vocabulary and shard schema.

Tables (printed; with --out also DIR/sim_to_real.md and DIR/sim_to_real.json, written atomically inside DIR):
  1. per cardinal frame (0, 90, 180, 270°), one row per set: per model PredCls R@50, Object R@1, observer-
     independent mR@50, directional (observer-dependent) mR@50 and SGCls R@50; then the same for the class-pair
     prior fitted on the generated TRAINING labels and, with --prior-rows (a real 3DSSG relationships JSON), the
     prior fitted on those rows;
  2. per set at 0°: per-predicate PredCls R@50 (the per-class recalls mR@50 averages), models and priors;
  3. per set at 0°: Object R@1 per class family (oar_samplegen.catalog categories), models only.

Models are predicted and scored as `oar evaluate` does (pipelines.graphs.predict_shards.predict_batches, the reader
re-indexing the labels by Π_θ, pipelines.evaluate.frame_metrics). The prior (oar_eval.pair_prior) has no geometry:
its items hold the GT classes as one-hot object probabilities and p(r | s, o) per edge, scored by the same PredCls;
it has no Object R@1 or SGCls ("–": it takes the objects as given). In turned frames its directional columns are
re-indexed by Π_θ as the labels are: a prior fitted in the reference frame and told the turn, so its 90/180/270°
figures repeat its 0° ones (up to ties between directional columns); see oar_eval/pair_prior.py.
Fitted on rows, the prior counts every object of the JSON in the 160 classes, with the vocabulary beside the file
(classes.txt, relationships.txt) or else the bundled one; preprocess also drops objects without vertices.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.frames import CARDINAL
from oar_data.schema import SPLITS
from oar_data.stream import ShardSet
from oar_data.types import Vocabulary

GENERATED = "generated"
FAMILIES = ("structure", "opening", "furniture", "small", "soft", "wallitem")
OUTPUTS = ("sim_to_real.md", "sim_to_real.json")
# (key in a frame entry, sub-key, column name) of the main table, in its column order
MAIN_COLUMNS = (("predcls", "R@50", "PredCls R@50"), ("object", "R@1", "Obj R@1"),
                ("ind_mR@50", None, "ind mR@50"), ("dep_mR@50", None, "dir mR@50"), ("sgcls", "R@50", "SGCls R@50"))
PRIOR_GENERATED, PRIOR_ROWS = "prior (generated train)", "prior (real rows)"


@dataclass(frozen=True)
class EvalSet:
    """One evaluated set: its label in every table, its shard folder, and whether it is generated data."""

    name: str
    shards: str
    generated: bool

    @property
    def kind(self) -> str:
        return "generated data" if self.generated else "real data"


def _num(v) -> float | None:
    """JSON-ready number: NaN (a class that never occurs) becomes None."""
    return None if v is None or not math.isfinite(v) else float(v)


# ----------------------------------------------------------------------------------------------- options
def real_set(spec: str) -> EvalSet:
    """``NAME=SHARDS`` -> a real set; the name labels its figures, so it must not pass for the generated one."""
    name, sep, shards = spec.partition("=")
    if not sep or not name or not shards:
        raise argparse.ArgumentTypeError(f"--real {spec!r}: expected NAME=SHARDS")
    if name == GENERATED:
        raise argparse.ArgumentTypeError(f"--real {spec!r}: the name {GENERATED!r} labels the generated set")
    return EvalSet(name, shards, generated=False)


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True, help="best.pt of `oar train` (repeatable)")
    p.add_argument("--generated", required=True, help="shards of an `oar make-samples` set (train: the prior)")
    p.add_argument("--real", action="append", required=True, type=real_set, help="NAME=SHARDS (repeatable)")
    p.add_argument("--prior-rows", default=None, help="a real 3DSSG relationships JSON to fit a second prior on")
    p.add_argument("--split", default="validation", choices=SPLITS, help="the split every set is scored on")
    p.add_argument("--out", default=None, help="folder for sim_to_real.md and sim_to_real.json")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: the CPUs this process may use)")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    args = p.parse_args(argv)
    names = [s.name for s in args.real]
    if len(set(names)) != len(names):
        p.error(f"--real: expected distinct names, got {names}")
    return args


# ----------------------------------------------------------------------------------------------- inputs
def open_set(s: EvalSet, split: str) -> ShardSet:
    shardset = ShardSet(s.shards, split)
    if not len(shardset):
        raise SystemExit(f"{s.shards}: no {split} sub-graphs for the set {s.name!r} (preprocess with --split "
                         f"{split} or all, or choose another --split)")
    return shardset


def vocabulary(manifest: dict) -> Vocabulary:
    """The shards' vocabulary: what their class ids and predicate columns mean."""
    return Vocabulary(classes=tuple(manifest["classes"]), relationships=tuple(manifest["relationships"]))


def check_same_vocabulary(vocab: Vocabulary, other: Vocabulary, where: str, reference: str) -> None:
    """Class ids and predicate columns must mean the same on every set, or one prior would score other classes."""
    if (vocab.classes, vocab.relationships) != (other.classes, other.relationships):
        raise SystemExit(f"{where}: its classes / predicates differ from those of {reference} (the same vocabulary, "
                         "in the same order, expected)")


def load_models(paths: list[str], sets: dict[str, ShardSet], device) -> dict[str, tuple[str, object]]:
    """{label: (checkpoint path, model)}, each checkpoint checked against every set; labels of pipelines.evaluate,
    "#2", "#3" on a repeated one (two runs of the same switches)."""
    from pipelines.evaluate import model_label
    from pipelines.training.checkpoint import check_compatible, load, model_from

    out: dict[str, tuple[str, object]] = {}
    for path in paths:
        ck = load(path)
        for shardset in sets.values():
            check_compatible(ck, path, shardset.manifest, shardset.root)
        base = model_label(ck["model_cfg"], ck.get("train_cfg", {}), ck.get("init"))
        label, k = base, 1
        while label in out:
            k += 1
            label = f"{base} #{k}"
        out[label] = (path, model_from(ck, path).to(device))
    return out


def fit_generated_prior(shards: str, vocab: Vocabulary):
    """The class-pair prior of the generated set's training labels."""
    from oar_eval.pair_prior import fit, shard_arrays

    train = ShardSet(shards, "train")
    if not len(train):
        raise SystemExit(f"{shards}: no train sub-graphs to fit the class-pair prior on (preprocess with --split all)")
    return fit(shard_arrays(train), vocab.n_classes, vocab.n_predicates)


def rows_vocabulary(path: Path) -> Vocabulary:
    """The vocabulary preprocess would read for this JSON: the 3DSSG_subset folder's, else the bundled one."""
    from oar_data.layout import CLASSES_TXT, RELATIONSHIPS_TXT
    from oar_data.vocab import bundled_vocabulary, read_vocabulary

    folder = path.parent
    if (folder / CLASSES_TXT).is_file() and (folder / RELATIONSHIPS_TXT).is_file():
        return read_vocabulary(folder)
    return bundled_vocabulary()


def fit_rows_prior(path: str, vocab: Vocabulary):
    """The class-pair prior of a relationships JSON, its objects restricted to the 160 classes as preprocess does."""
    from oar_data.ssg import filter_to_classes, read_relationships
    from oar_eval.pair_prior import fit, relationships_arrays

    rows_vocab = rows_vocabulary(Path(path))
    check_same_vocabulary(rows_vocab, vocab, path, "the shards")
    sgs = [filter_to_classes(sg, rows_vocab)[0] for sg in read_relationships(path, rows_vocab)]
    return fit(relationships_arrays(sgs, rows_vocab), vocab.n_classes, vocab.n_predicates)


# ----------------------------------------------------------------------------------------------- scoring
def label_items(shardset: ShardSet, theta: int) -> list[dict]:
    """Each sub-graph's edges, GT classes and labels at θ (re-indexed by Π_θ by the reader, as for a model)."""
    return [{"edges": it["edges"], "gt_obj": it["obj_labels"], "gt_rel": it["rel_labels"].astype(np.int64)}
            for it in shardset.items(range(len(shardset)), theta)]


def prior_metrics(items: list[dict], predicates: tuple[str, ...]) -> dict:
    """The prior's entry of one frame: graph-constrained PredCls at K = 50, as in frame_metrics (recall at one K
    does not depend on the others); no Object R@1 or SGCls (objects are given)."""
    from oar_eval.metrics import mean_recall_over, scene_recall
    from pipelines.evaluate import split_columns

    r = scene_recall(items, "predcls", (50,), 1)
    dep, ind = split_columns(predicates)
    per = r["per_predicate_R@50"]
    return {"predcls": {"R@50": _num(r["R@50"])}, "object": {"R@1": None}, "sgcls": {"R@50": None},
            "dep_mR@50": _num(mean_recall_over(per, dep)), "ind_mR@50": _num(mean_recall_over(per, ind)),
            "per_predicate_R@50": {name: _num(v) for name, v in zip(predicates, per)}}


def score_prior(prior, labels: dict[int, list[dict]], predicates: tuple[str, ...]) -> dict:
    """{"frames": {θ: prior_metrics}} of the prior on a set's ``labels`` ({θ: label_items})."""
    from oar_eval.pair_prior import prior_item

    return {"frames": {str(t): prior_metrics([prior_item(prior, it, t, predicates) for it in labels[t]], predicates)
                       for t in CARDINAL}}


def model_items(model, shardset: ShardSet, batch_size: int, source: str) -> dict[int, list[dict]]:
    """{θ: items} of one prediction pass in the cardinal frames, as pipelines.evaluate.evaluate_model makes them
    (non-finite probabilities stop it, naming the checkpoint and the sub-graph)."""
    from pipelines.graphs.predict_shards import predict_batches
    from pipelines.training.checkpoint import check_finite_outputs

    items: dict[int, list[dict]] = {t: [] for t in CARDINAL}
    for batch in predict_batches(model, shardset, CARDINAL, batch_size):
        for theta in CARDINAL:
            for item in batch[theta]:
                check_finite_outputs(item, source, f"sub-graph {item['scan']}_{item['sg_number']} at {theta}°")
            items[theta] += batch[theta]
    return items


def family_recall(items: list[dict], classes: tuple[str, ...]) -> dict:
    """{family: {"objects": n, "R@1": Object R@1 of its objects}}: oar_eval's pooled Object R@1 on one item of
    only that family's objects (no edges: Object R@k reads objects only)."""
    from oar_eval.metrics import object_recall
    from oar_samplegen.catalog import family

    probs = np.concatenate([it["obj_probs"] for it in items])
    gt = np.concatenate([it["gt_obj"] for it in items]).astype(np.int64)
    fam = np.array([family(classes[c]) for c in gt])
    out = {}
    for name in (*FAMILIES, "other"):
        mask = fam == name
        if not mask.any():
            if name != "other":
                out[name] = {"objects": 0, "R@1": None}
            continue
        n_pred = items[0]["rel_probs"].shape[1]
        item = {"obj_probs": probs[mask], "gt_obj": gt[mask], "edges": np.zeros((0, 2), np.int64),
                "rel_probs": np.zeros((0, n_pred)), "gt_rel": np.zeros((0, n_pred), np.int64)}
        out[name] = {"objects": int(mask.sum()), "R@1": _num(object_recall([item], (1,))["R@1"])}
    return out


def score_model(model, shardset: ShardSet, batch_size: int, source: str) -> dict:
    """{"frames": {θ: frame_metrics}, "families": family_recall at 0°} of one model on the set."""
    from pipelines.evaluate import frame_metrics

    items = model_items(model, shardset, batch_size, source)
    return {"frames": {str(t): frame_metrics(items[t], shardset.predicates) for t in CARDINAL},
            "families": family_recall(items[0], vocabulary(shardset.manifest).classes)}


def predicate_pairs(items: list[dict], predicates: tuple[str, ...]) -> dict[str, int]:
    """GT pairs of each predicate in ``items`` (how many edges its PredCls recall is over)."""
    total = np.sum([it["gt_rel"].sum(0) for it in items], axis=0)
    return dict(zip(predicates, total.astype(int).tolist()))


# ----------------------------------------------------------------------------------------------- tables
def fmt(v) -> str:
    return "–" if v is None else f"{v:.1f}"


def cell(entry: dict, key: str, sub: str | None):
    return entry[key] if sub is None else entry[key][sub]


def main_table(result: dict, theta: int) -> list[str]:
    preds = list(result["predictors"])
    head = [f"{p} · {name}" for p in preds for *_, name in MAIN_COLUMNS]
    turned = "" if theta == 0 else f"; labels re-indexed by Π_{theta}, the prior's columns too"
    lines = [f"## Main table at {theta}°: one row per set, each figure on the set its row names{turned}", "",
             "| set | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for name, s in result["sets"].items():
        frame = {p: s["scores"][p]["frames"][str(theta)] for p in preds}
        cells = [fmt(cell(frame[p], key, sub)) for p in preds for key, sub, _ in MAIN_COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def predicate_table(result: dict, name: str) -> list[str]:
    s, preds = result["sets"][name], list(result["predictors"])
    lines = [f"## Per-predicate PredCls R@50 at 0° on {name} ({s['kind']}, {s['split']})", "",
             "| predicate | GT pairs | " + " | ".join(preds) + " |", "|---|---|" + "---|" * len(preds)]
    for pred, n in s["gt_pairs"].items():
        cells = [fmt(s["scores"][p]["frames"]["0"]["per_predicate_R@50"][pred]) for p in preds]
        lines.append(f"| {pred} | {n} | " + " | ".join(cells) + " |")
    return lines


def family_table(result: dict, name: str) -> list[str]:
    s = result["sets"][name]
    models = [p for p, d in result["predictors"].items() if d["kind"] == "model"]
    lines = [f"## Object R@1 per class family at 0° on {name} ({s['kind']}, {s['split']})", "",
             "| family | objects | " + " | ".join(models) + " |", "|---|---|" + "---|" * len(models)]
    first = s["scores"][models[0]]["families"]
    for fam, entry in first.items():
        cells = [fmt(s["scores"][m]["families"][fam]["R@1"]) for m in models]
        lines.append(f"| {fam} | {entry['objects']} | " + " | ".join(cells) + " |")
    return lines


def markdown(result: dict) -> str:
    lines = ["# Sim-to-real", "", "Sets (every figure is on the set its row or table names):"]
    lines += [f"- {n}: `{s['shards']}`, {s['split']}, {s['n_subgraphs']} sub-graphs ({s['kind']})"
              for n, s in result["sets"].items()]
    lines += ["", "Predictors:"]
    lines += [f"- {p}: {d['source']}" for p, d in result["predictors"].items()]
    lines += ["", "PredCls and SGCls are graph-constrained; ind mR@50: the 22 observer-independent predicates; dir "
              "mR@50: the directional, observer-dependent ones (left, right, front, behind); \"–\": none (a prior "
              "has no Object R@1 or SGCls, a predicate that never occurs no recall)."]
    for theta in CARDINAL:
        lines += ["", *main_table(result, theta)]
    for name in result["sets"]:
        lines += ["", *predicate_table(result, name), "", *family_table(result, name)]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------- run
def prior_source(prior, where: str, kind: str) -> str:
    return (f"class-pair prior fitted on {prior.subgraphs} sub-graphs, {prior.n_pairs} ordered pairs of {where} "
            f"({kind}); no Object R@1 or SGCls")


def evaluate(args: argparse.Namespace) -> dict:
    """The result object (what sim_to_real.json holds)."""
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads

    set_threads(args.threads)
    sets = [EvalSet(GENERATED, args.generated, generated=True), *args.real]
    shardsets = {s.name: open_set(s, args.split) for s in sets}
    vocab = vocabulary(shardsets[GENERATED].manifest)
    for s in sets[1:]:
        check_same_vocabulary(vocabulary(shardsets[s.name].manifest), vocab, f"{s.shards}/manifest.json",
                              f"{args.generated}/manifest.json")
    models = load_models(args.checkpoint, shardsets, resolve_device(args.device))
    priors = {PRIOR_GENERATED: fit_generated_prior(args.generated, vocab)}
    predictors = {label: {"kind": "model", "source": f"`{path}`"} for label, (path, _) in models.items()}
    predictors[PRIOR_GENERATED] = {"kind": "prior",
                                   "source": prior_source(priors[PRIOR_GENERATED], f"`{args.generated}` train",
                                                          "generated data")}
    if args.prior_rows:
        priors[PRIOR_ROWS] = fit_rows_prior(args.prior_rows, vocab)
        predictors[PRIOR_ROWS] = {"kind": "prior",
                                  "source": prior_source(priors[PRIOR_ROWS], f"`{args.prior_rows}`", "real labels")}
    out = {"split": args.split, "frames": list(CARDINAL), "predictors": predictors, "sets": {}}
    for s in sets:
        shardset = shardsets[s.name]
        preds = shardset.predicates
        scores = {label: score_model(model, shardset, args.batch_size, path) for label, (path, model) in models.items()}
        labels = {t: label_items(shardset, t) for t in CARDINAL}  # read once for every prior
        scores |= {label: score_prior(prior, labels, preds) for label, prior in priors.items()}
        out["sets"][s.name] = {"shards": s.shards, "split": args.split, "kind": s.kind, "n_subgraphs": len(shardset),
                               "gt_pairs": predicate_pairs(labels[0], preds), "scores": scores}
    return out


def main(argv: list[str] | None = None) -> dict:
    """Print the tables (and write them with --out); returns the result object."""
    from oar_data.atomic import check_file_targets, write_json, write_text
    from oar_data.folders import owned_folder

    args = parse(argv)
    if args.out is None:
        result = evaluate(args)
        print(markdown(result), end="")
        return result
    # As `oar evaluate`: the folder is held for the whole run and its outputs are checked before any work.
    with owned_folder(args.out, "sim_to_real") as folder:
        check_file_targets(folder / n for n in OUTPUTS)
        result = evaluate(args)
        text = markdown(result)
        write_text(folder / OUTPUTS[0], text)
        write_json(folder / OUTPUTS[1], result, indent=1)
    print(text, end="")
    return result


if __name__ == "__main__":
    main()
