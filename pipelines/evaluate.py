"""`oar evaluate`: the benchmark's metrics for one or more checkpoints under the cardinal observer-frame protocol.

Per checkpoint: one pass over the split that predicts each batch in every frame θ together
(pipelines.graphs.predict_shards; the ShardSet of oar_data.stream rotates the scene by θ and re-indexes the directional
labels by Π_θ), then per θ oar_eval.metrics, the Observer-Dependent / -Independent mR@50 and Δ against 0°. Options:
GeoRule-Hybrid rows (same predictions, the four directional probabilities replaced by oar_eval.georule), a dense sweep
every 30° (see ``dense_metrics``), seed groups (mean ± std over checkpoints whose configs differ only by seed).
Predictions made elsewhere (``predictions``: files of pipelines.inputs.predictions_input) are scored the same way
against the same ground truth, rows beside the checkpoints'. Outputs: see evaluate_report.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.frames import CARDINAL
from oar_data.schema import SPLITS
from oar_data.types import split_columns  # C_dep, C_ind of the predicates
from oar_eval.georule import DEFAULT_MARGIN
from oar_eval.items import GIVEN
from oar_eval.metrics import SCENE_KEYS
from pipelines.training.run_folder import identity_key, migrated, recorded

GEORULE_SUFFIX = " + GeoRule-Hybrid"
FRAME_AVERAGE_SUFFIX = " + frame average"


@dataclass(frozen=True)
class EvaluateConfig:
    """checkpoints: .pt files of `oar train`; frames: cardinal θ of the Table-3 protocol; dense: also every
    ``dense_step``° (0..360) with the scene rotated on the fly; georule: add "<model> + GeoRule-Hybrid" rows at
    ``frames`` (not in the dense sweep: they differ from the model only in C_dep, which the sweep leaves out),
    the rule's margin in metres is ``georule_margin``;
    out: folder for metrics.json / metrics.csv / tables.txt / PNGs (None: write nothing); threads: torch threads
    for the model (0: the CPUs this process may use); device: auto | cpu | cuda; frame_average: every model's
    predictions averaged over the four cardinal turns of the input (``pipelines.graphs.predict_shards.average_turns``),
    labelled "<model> + frame average"; predictions: files of predictions made elsewhere (HDF5 or JSON,
    docs/export-format.md), each one row, those naming the same model aggregated over their seeds."""

    checkpoints: tuple[str, ...]
    shards: str
    split: str = "validation"
    frames: tuple[int, ...] = CARDINAL
    dense: bool = False
    dense_step: int = 30
    georule: bool = False
    georule_margin: float = DEFAULT_MARGIN
    out: str | None = None
    batch_size: int = 32
    threads: int = 0
    device: str = "auto"
    progress: bool = True
    frame_average: bool = False
    predictions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("checkpoints", "predictions"):
            object.__setattr__(self, name, tuple(str(c) for c in getattr(self, name)))
        object.__setattr__(self, "frames", tuple(sorted(int(f) for f in self.frames)))
        files = self.checkpoints + self.predictions
        real = [os.path.realpath(c) for c in files]
        if not files or len(set(real)) != len(real):
            raise ValueError(f"checkpoints, predictions: expected one or more distinct files, got {list(files)} "
                             "(the same file under two names would count as two seeds)")
        if self.predictions and self.frame_average:
            raise ValueError("frame_average: not with predictions: averaging over the turns of the input needs the "
                             "model; average the turned copies' predictions before writing the file")
        if self.split not in SPLITS:
            raise ValueError(f"split: expected one of {SPLITS}, got {self.split!r}")
        bad = [f for f in self.frames if f not in CARDINAL]
        if not self.frames or bad or len(set(self.frames)) != len(self.frames):
            raise ValueError(f"frames: expected distinct cardinal angles from {CARDINAL}, got {list(self.frames)} "
                             "(directional labels are defined only there; use --dense for other angles)")
        if not 1 <= self.dense_step <= 360 or 360 % self.dense_step:
            raise ValueError(f"dense_step: expected a divisor of 360, got {self.dense_step}")
        if self.batch_size < 1 or self.georule_margin < 0:
            raise ValueError(f"batch_size >= 1 and georule_margin >= 0 expected, got {self.batch_size}, "
                             f"{self.georule_margin}")

    @property
    def dense_angles(self) -> tuple[int, ...]:
        return tuple(range(0, 360, self.dense_step)) if self.dense else ()


def _num(v) -> float | None:
    """JSON-ready number: NaN (a class that never occurs) becomes None."""
    return None if v is None or not np.isfinite(v) else float(v)


# An item's predicate probabilities: the model's, and those at the given classes of a model with a class-pair
# prior (oar_eval.items); a change to the columns applies to both.
PROBS = ("rel_probs", GIVEN)


def frame_metrics(items: list[dict], predicates: tuple[str, ...]) -> dict:
    """Every metric of one frame, in percent: the keys of a frame entry of metrics.json."""
    from oar_eval.metrics import evaluate_all, mean_recall_over

    m = evaluate_all(items)
    dep, ind = split_columns(predicates)
    per = m["predcls"]["per_predicate_R@50"]
    return {"predcls": {k: _num(m["predcls"][k]) for k in SCENE_KEYS},
            "sgcls": {k: _num(m["sgcls"][k]) for k in SCENE_KEYS},
            "object": {k: _num(m["object"][k]) for k in ("R@1", "R@5")},
            "predicate": {k: _num(m["predicate"][k]) for k in ("R@1", "R@3")},
            "triplet": {k: _num(m["triplet"][k]) for k in ("R@50", "R@100", "mR@50")},
            "dep_mR@50": _num(mean_recall_over(per, dep)), "ind_mR@50": _num(mean_recall_over(per, ind)),
            "per_predicate_R@50": {name: _num(v) for name, v in zip(predicates, per)}}


def table3_metrics(items: list[dict], predicates: tuple[str, ...]) -> dict:
    """Only what ``dense_metrics`` reads of a cardinal frame (PredCls R@50, dep_mR@50, ind_mR@50), for a cardinal
    angle the dense sweep visits but ``frames`` does not ask for: one graph-constrained PredCls ranking instead of
    every metric (the same values as ``frame_metrics``: recall at one K does not depend on the others)."""
    from oar_eval.metrics import mean_recall_over, scene_recall

    r = scene_recall(items, "predcls", (50,), 1)
    dep, ind = split_columns(predicates)
    per = r["per_predicate_R@50"]
    return {"predcls": {"R@50": _num(r["R@50"])}, "dep_mR@50": _num(mean_recall_over(per, dep)),
            "ind_mR@50": _num(mean_recall_over(per, ind))}


def ind_restricted_items(items: list[dict], predicates: tuple[str, ...]) -> list[dict]:
    """Items cut to the 22 C_ind columns in both rel_probs and gt_rel (objects and edges unchanged)."""
    _, ind = split_columns(predicates)
    return [dict(it, gt_rel=np.asarray(it["gt_rel"])[:, ind],
                 **{key: np.asarray(it[key])[:, ind] for key in PROBS if key in it}) for it in items]


def dense_metrics(items: list[dict], predicates: tuple[str, ...], full: dict | None) -> dict:
    """Observer-independent metrics defined at any angle, plus the directional ones where θ is cardinal.

    cind_R@50 / cind_mR@50: graph-constrained PredCls on the C_ind restriction — rel_probs and gt_rel keep only
    the 22 C_ind columns, so each edge's one candidate is its best non-directional predicate, GT pairs are the
    edges with at least one C_ind predicate, and mR@50 averages the C_ind classes that occur. Directional labels
    are undefined off the cardinal frames, so nothing directional may enter (not even as the candidate that
    hides a C_ind one). ``full``: frame_metrics at a cardinal θ -> adds R@50, dep_mR@50, ind_mR@50 (Table 3).
    Where a generated benchmark's rule labels the angle: rule_R@50, rule_dep_mR@50 (oar_eval.dense).
    """
    from oar_eval.dense import rule_metrics
    from oar_eval.metrics import scene_recall

    r = scene_recall(ind_restricted_items(items, predicates), "predcls", (50,), 1)
    out = {"cind_R@50": _num(r["R@50"]), "cind_mR@50": _num(r["mR@50"])}
    out |= {k: _num(v) for k, v in rule_metrics(items, split_columns(predicates)[0]).items()}
    if full is not None:
        out |= {"R@50": full["predcls"]["R@50"], "dep_mR@50": full["dep_mR@50"], "ind_mR@50": full["ind_mR@50"]}
    return out


def dense_labels(shardset, cfg: EvaluateConfig) -> dict:
    """{"dense_labels": what the dense sweep scores directional metrics against}: "rule" where the shards hold a
    generated benchmark's rule labels, "none" (C_ind only: real data); {} without --dense."""
    return {"dense_labels": "rule" if shardset.has_rule else "none"} if cfg.dense else {}


def georule_items(items: list[dict], predicates: tuple[str, ...], margin: float) -> list[dict]:
    """GeoRule-Hybrid predictions: each item's directional columns replaced by the rule on its points."""
    from oar_eval.georule import hybrid_rel_probs

    dep, _ = split_columns(predicates)
    return [dict(it, **{key: hybrid_rel_probs(it[key], it["points"], it["edges"], dep, margin)
                        for key in PROBS if key in it}) for it in items]


def deltas(frames: dict) -> dict:
    """{θ: PredCls R@50, dep_mR@50, ind_mR@50 minus their 0° values} for θ ≠ 0 (empty without frame 0)."""
    ref = frames.get("0")
    if ref is None:
        return {}
    pick = lambda f: {"R@50": f["predcls"]["R@50"], "dep_mR@50": f["dep_mR@50"], "ind_mR@50": f["ind_mR@50"]}  # noqa: E731
    base = pick(ref)
    return {t: {k: (None if v is None or base[k] is None else v - base[k]) for k, v in pick(f).items()}
            for t, f in frames.items() if t != "0"}


def angle_metrics(items: list[dict], theta: int, predicates: tuple[str, ...], cfg: EvaluateConfig) -> dict:
    """Everything computed from one angle's predictions: {"full", "dense", "georule", "seconds"}."""
    t0 = time.perf_counter()
    full = frame_metrics(items, predicates) if theta in cfg.frames else None
    dense = None
    if cfg.dense:
        table3 = full if full is not None or theta not in CARDINAL else table3_metrics(items, predicates)
        dense = dense_metrics(items, predicates, table3)
    t1 = time.perf_counter()
    rule = None
    if cfg.georule and theta in cfg.frames:
        rule = frame_metrics(georule_items(items, predicates, cfg.georule_margin), predicates)
    return {"full": full, "dense": dense, "georule": rule,
            "seconds": {"metrics": t1 - t0, "georule": time.perf_counter() - t1}}


def evaluate_model(model, shardset, cfg: EvaluateConfig, timing: dict, bar=None, source: str = "the model") -> dict:
    """One model over ``shardset``: {"frames", "georule" (or None), "dense" (or None)}; adds seconds to timing.

    One prediction pass over the sub-graphs for all angles of frames ∪ dense angles together
    (``predict_batches``: what the model's switches make frame-invariant is computed once per batch, not once per
    angle); GeoRule rows reuse that pass's outputs. Then the metrics of the angles, side by side in threads.
    Non-finite probabilities stop it (NonFiniteError naming ``source``, the checkpoint, and the sub-graph).
    """
    from pipelines.graphs.predict_shards import predict_batches
    from pipelines.training.checkpoint import check_finite_outputs

    angles = all_angles(cfg)
    t0 = time.perf_counter()
    items: dict[int, list[dict]] = {theta: [] for theta in angles}
    for batch in predict_batches(model, shardset, angles, cfg.batch_size, keep_points=cfg.georule,
                                 frame_average=cfg.frame_average):
        for theta in angles:
            for item in batch[theta]:
                check_finite_outputs(item, source, f"sub-graph {item['scan']}_{item['sg_number']} at {theta}°")
            items[theta] += batch[theta]
        if bar is not None:
            bar.update(len(batch[angles[0]]))
    timing["predict"] = timing.get("predict", 0.0) + time.perf_counter() - t0
    return angle_results(items, shardset.predicates, cfg, timing)


def all_angles(cfg: EvaluateConfig) -> list[int]:
    return sorted(set(cfg.frames) | set(cfg.dense_angles))


def angle_results(items: dict[int, list[dict]], preds: tuple[str, ...], cfg: EvaluateConfig, timing: dict) -> dict:
    """{"frames", "georule", "dense"} from the items of every angle (``items`` is emptied); adds to timing."""
    from concurrent.futures import ThreadPoolExecutor

    from pipelines.common.threads import usable_cpus

    angles = sorted(items)
    out = {"frames": {}, "georule": {} if cfg.georule else None, "dense": {} if cfg.dense else None}
    # The angles' metrics are independent and mostly numpy work that releases the GIL: one thread per usable CPU.
    with ThreadPoolExecutor(max_workers=min(len(angles), usable_cpus())) as pool:
        results = dict(zip(angles, pool.map(lambda t: angle_metrics(items.pop(t), t, preds, cfg), angles)))
    for theta in angles:
        res = results[theta]
        if theta in cfg.frames:
            out["frames"][str(theta)] = res["full"]
            if res["georule"] is not None:
                out["georule"][str(theta)] = res["georule"]
        if res["dense"] is not None:
            out["dense"][str(theta)] = res["dense"]
        for phase, dt in res["seconds"].items():
            timing[phase] = timing.get(phase, 0.0) + dt
    return out


def model_label(model_cfg: dict, train_cfg: dict, init: dict | None = None) -> str:
    """"OAR" for the paper's full model; ablations and --pair-prior name their switches; "(aug)" for cardinal-augmented
    training, "(yaw aug)" for --augment yaw; "bf16" when trained with --precision bf16; "pretrained" when the encoder
    started from ``init`` (the checkpoint's, see pipelines.training.encoder_init.init_record); "10% scans" when
    trained with --train-fraction 0.1."""
    model_cfg, train_cfg = migrated("model", model_cfg), migrated("train", train_cfg)  # records of any version
    parts = ([] if model_cfg.get("encoder", "fsoe") == "fsoe" else [model_cfg["encoder"]]) \
        + ([] if model_cfg.get("specialize", True) else ["no-spec"]) \
        + ([] if model_cfg.get("oage", True) else ["no-oage"]) \
        + ([] if model_cfg["dep_head"] == "plain" else [model_cfg["dep_head"]]) \
        + (["pair prior"] if model_cfg["pair_prior"] else [])
    label = "OAR" if not parts else f"OAR[{', '.join(parts)}]"
    precision, augment, fraction = train_cfg["precision"], train_cfg.get("augment", "none"), train_cfg["train_fraction"]
    return label + ("" if augment == "none" else " (yaw aug)" if augment == "yaw" else " (aug)") \
        + ("" if precision == "fp32" else f" {precision}") + (" pretrained" if init else "") \
        + ("" if fraction == 1 else f" {100 * fraction:g}% scans")


def checkpoint_entries(path: str, ck: dict, res: dict, frame_average: bool = False) -> dict:
    """The metrics.json entries of one checkpoint: its own and, with GeoRule, "<path> + GeoRule-Hybrid" (both
    "<path> + frame average…" when the predictions are frame-averaged)."""
    mc, tc = ck["model_cfg"], ck.get("train_cfg", {})
    suffix = FRAME_AVERAGE_SUFFIX if frame_average else ""
    model = {"encoder": mc.get("encoder"), "specialize": mc.get("specialize"), "oage": mc.get("oage"),
             "augment": tc.get("augment", "none")}
    # Keys of later options only where they are recorded: earlier metrics.json files keep their layout.
    model |= ({"dep_head": mc["dep_head"]} if "dep_head" in recorded("model", mc) else {}) \
        | ({"pair_prior": True} if mc.get("pair_prior") else {}) \
        | ({"frame_average": True} if frame_average else {})
    base = {"label": model_label(mc, tc, ck.get("init")) + suffix, "model": model, "seed": tc.get("seed"),
            "georule": False}
    return entries_of(path + suffix, base, res)


def predictions_entries(pred, res: dict) -> dict:
    """The metrics.json entries of one predictions file (pipelines.inputs.predictions_input.Predictions): as a
    checkpoint's, its label and seed those the file names, "predictions": true."""
    base = {"label": pred.label, "model": pred.model, "seed": pred.seed, "georule": False, "predictions": True}
    return entries_of(pred.path, base, res)


def entries_of(path: str, base: dict, res: dict) -> dict:
    """{path: base + frames, delta (and dense)}, and with GeoRule "<path> + GeoRule-Hybrid" likewise."""
    out = {path: base | {"frames": res["frames"], "delta": deltas(res["frames"])}}
    if res["dense"] is not None:
        out[path]["dense"] = res["dense"]
    if res["georule"] is not None:
        out[path + GEORULE_SUFFIX] = base | {"label": base["label"] + GEORULE_SUFFIX, "georule": True,
                                             "frames": res["georule"], "delta": deltas(res["georule"])}
    return out


def _stack(trees: list):
    """Leaves of equal-shaped trees gathered into lists (dicts recurse; numbers and None are leaves)."""
    if isinstance(trees[0], dict):
        return {k: _stack([t[k] for t in trees]) for k in trees[0]}
    return trees


def _reduce(tree, fn):
    if isinstance(tree, dict):
        return {k: _reduce(v, fn) for k, v in tree.items()}
    values = np.array([v for v in tree if v is not None], dtype=np.float64)
    return _num(fn(values)) if len(values) else None


def aggregate(entries: list[dict]) -> dict:
    """mean and sample std (ddof = 1; None for a single seed) of every number of frames / delta / dense."""
    parts = [k for k in ("frames", "delta", "dense") if k in entries[0]]
    stacked = _stack([{k: e[k] for k in parts} for e in entries])
    def std(v):
        return v.std(ddof=1) if len(v) > 1 else np.nan

    return {"mean": _reduce(stacked, np.mean), "std": _reduce(stacked, std)}


def build_groups(entries: dict, keys: dict) -> dict:
    """{group label: members, seeds, model, georule, n, mean, std}, in first-seen order. Two configurations with
    the same switches (other sizes, epochs, ...) get "#2", "#3" on the model's name ("OAR #2 + GeoRule-Hybrid")."""
    by_key: dict[str, list[str]] = {}
    for path in entries:
        by_key.setdefault(keys[path], []).append(path)
    names: dict[str, str] = {}  # base identity key -> unique model name
    groups = {}
    for key, members in by_key.items():
        first = entries[members[0]]
        base_key, base = key.removesuffix("|georule"), first["label"].removesuffix(GEORULE_SUFFIX)
        if base_key not in names:
            taken = sum(1 for n in names.values() if n == base or n.startswith(base + " #"))
            names[base_key] = base if not taken else f"{base} #{taken + 1}"
        label = names[base_key] + (GEORULE_SUFFIX if first["georule"] else "")
        members = sorted(members, key=lambda p: (entries[p]["seed"] is None, entries[p]["seed"] or 0))
        groups[label] = {"members": members, "seeds": [entries[p]["seed"] for p in members],
                         "model": first["model"], "georule": first["georule"], "n": len(members),
                         **aggregate([entries[p] for p in members])}
    return groups


def run(cfg: EvaluateConfig) -> dict:
    """Evaluate every checkpoint; returns the metrics.json object (and writes the outputs when cfg.out is set,
    holding cfg.out for the whole run: one writer per folder, its outputs checked before any work)."""
    from oar_data.atomic import check_file_targets
    from oar_data.folders import owned_folder
    from pipelines.reports.evaluate_report import output_names

    if cfg.out is None:
        return evaluate(cfg)
    with owned_folder(cfg.out, "oar evaluate") as out:
        check_file_targets(out / n for n in output_names(cfg.dense))
        return evaluate(cfg)


def evaluate(cfg: EvaluateConfig) -> dict:
    """``run`` once cfg.out, if any, is held."""
    from tqdm import tqdm

    from oar_data.stream import ShardSet
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads
    from pipelines.reports.evaluate_report import write_outputs
    from pipelines.training.checkpoint import check_compatible, load, model_from

    set_threads(cfg.threads)
    device = resolve_device(cfg.device)
    shardset = ShardSet(cfg.shards, cfg.split)
    if len(shardset) == 0:
        raise ValueError(f"{cfg.shards}: no {cfg.split} sub-graphs; expected shards made with --split {cfg.split} "
                         "or all")
    timing: dict[str, float] = {}
    entries, keys = {}, {}
    t_start = time.perf_counter()
    predicted = predictions_results(shardset, cfg, timing)  # their faults stop the run before any model runs
    checkpoints = {path: load(path) for path in cfg.checkpoints}  # read once; all checked before any work starts
    models = {}
    for path, ck in checkpoints.items():
        check_compatible(ck, path, shardset.manifest, shardset.root)
        models[path] = model_from(ck, path).to(device)  # weights that do not fit model_cfg stop the run here
    timing["load"] = time.perf_counter() - t_start
    bar = tqdm(total=len(cfg.checkpoints) * len(shardset), desc="evaluate", unit="sub-graph", disable=not cfg.progress)
    for path, ck in checkpoints.items():
        model = models.pop(path)
        res = evaluate_model(model, shardset, cfg, timing, bar, path)
        for name, entry in checkpoint_entries(path, ck, res, cfg.frame_average).items():
            entries[name] = entry
            keys[name] = identity_key(ck) + ("|fa" if cfg.frame_average else "") \
                + ("|georule" if entry["georule"] else "")
    bar.close()
    for pred, res in predicted:
        for name, entry in predictions_entries(pred, res).items():
            entries[name] = entry
            keys[name] = f"predictions|{pred.label}" + ("|georule" if entry["georule"] else "")
    timing["wall"] = time.perf_counter() - t_start
    result = {"split": cfg.split, "shards": str(cfg.shards), "n_subgraphs": len(shardset), "frames": list(cfg.frames),
              "dense_angles": list(cfg.dense_angles), **dense_labels(shardset, cfg), "checkpoints": entries,
              **({"predictions": list(cfg.predictions)} if cfg.predictions else {}),
              "groups": build_groups(entries, keys), "timing_s": timing}
    if cfg.out is not None:
        t0 = time.perf_counter()
        write_outputs(result, Path(cfg.out))
        timing["report"] = time.perf_counter() - t0
    return result


def predictions_results(shardset, cfg: EvaluateConfig, timing: dict) -> list[tuple]:
    """[(Predictions, angle_results)] of every predictions file: all files read and checked first, then the shards'
    ground truth read once for all of them, then each file matched to it and scored."""
    from pipelines.inputs.predictions_input import matched_items, read_predictions, truth_items

    if not cfg.predictions:
        return []
    t0 = time.perf_counter()
    angles = all_angles(cfg)
    m = shardset.manifest
    preds = [read_predictions(p, angles, m["classes"], m["relationships"], cfg.split) for p in cfg.predictions]
    truth = truth_items(shardset, angles, cfg.batch_size, cfg.georule)
    items = [{theta: matched_items(p, theta, truth[theta]) for theta in angles} for p in preds]
    timing["read_predictions"] = time.perf_counter() - t0
    return [(p, angle_results(it, shardset.predicates, cfg, timing)) for p, it in zip(preds, items)]
