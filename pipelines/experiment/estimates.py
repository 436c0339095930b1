"""How long the runs take, before and while they run: a run's seconds from the plan's measured [timing], a
scale's projected total (`oar experiment --project`), and the "run k of n" lines with the time left."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pipelines.experiment.plan import ExperimentPlan, Scale, load_plan, row_seeds, selected_rows
from pipelines.experiment.runs import PretrainSpec, RunSpec, plan_runs

if TYPE_CHECKING:
    from pipelines.experiment.config import ExperimentConfig


def encoder_of(spec_model: dict) -> str:
    return spec_model.get("encoder", "fsoe")


def model_kind(model: dict) -> str:
    """The [timing] key of a model: its encoder, "_unspecialised" with one relation pathway, "_lifted" with a
    lifted observer-dependent pathway."""
    return encoder_of(model) + ("" if model.get("specialize", True) else "_unspecialised") \
        + ("" if model.get("dep_head", "plain") == "plain" else "_lifted")


def speed(plan: ExperimentPlan, threads: int) -> float:
    """How much faster than one thread a run goes with ``threads`` (timing.speedup_2_threads for 2 or more)."""
    return plan.timing.get("speedup_2_threads", 1.0) if threads >= 2 else 1.0


def predicted_seconds(plan: ExperimentPlan, spec: RunSpec, n_train: int, n_val: int, threads: int = 2) -> float:
    """A run's seconds from the plan's measured times, alone on the machine with ``threads`` torch threads:
    per epoch its training steps (on its train_fraction of the sub-graphs) and timing.epoch_s (checkpoints,
    curves), a validation pass every val_every epochs; then the evaluation passes (the frames, and the dense angles
    of a row with the sweep) and timing.run_s (model, shards, imports); an evaluation-only run (``RunSpec.source``)
    only the latter.
    timing.cpu_step_s[model_kind]: CPU seconds of one training step (batch of 8) with one thread;
    timing.cpu_predict_s[encoder]: CPU seconds to predict and score one sub-graph in one frame."""
    t = plan.timing
    fast = speed(plan, threads)
    step = t.get("cpu_step_s", {}).get(model_kind(spec.model), 0.25) / fast
    predict = t.get("cpu_predict_s", {}).get(encoder_of(spec.model), 0.015) / fast
    n_train *= spec.train.get("train_fraction", 1.0)
    batches = math.ceil(n_train * spec.views / spec.train.get("batch_size", 8))
    angles = len(set(spec.evaluate["frames"]) | (set(range(0, 360, spec.evaluate["dense_step"]))
                                                 if spec.evaluate["dense"] else set()))
    epochs = spec.train["epochs"]
    validations = math.ceil(epochs / spec.train.get("val_every", 1))
    training = epochs * (batches * step + t.get("epoch_s", 0.0)) + validations * n_val * predict
    return (0 if spec.source else training) + angles * n_val * predict + t.get("run_s", 0.0)


def pretrain_seconds(plan: ExperimentPlan, p: PretrainSpec, n_train: int, threads: int = 2) -> float:
    """A pretraining's seconds: its epochs times timing.cpu_pretrain_s (CPU seconds of one epoch's steps per train
    sub-graph, the sub-graph's objects included, with one thread); the linear probe of each epoch is not in it."""
    return p.options["epochs"] * n_train * plan.timing.get("cpu_pretrain_s", 0.03) / speed(plan, threads)


def prepare_seconds(plan: ExperimentPlan, scale: Scale) -> float:
    """Generating and preprocessing the scale's benchmark: timing.prepare_s_per_scan per scan (measured at the
    small scale's density; real-size scans take longer)."""
    return scale.scans * plan.timing.get("prepare_s_per_scan", 0.0)


def fmt_duration(seconds: float) -> str:
    """"45 s", "12.5 min", "3.2 h"."""
    seconds = max(0.0, seconds)
    if seconds >= 7200:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.1f} min" if seconds >= 90 else f"{seconds:.0f} s"


class Progress:
    """"run k of n" lines with the time left: the predicted seconds of the runs left (predicted_seconds, with
    each run's share of the threads), scaled by how long the finished runs of this invocation took against their
    prediction, divided by the number of runs side by side."""

    def __init__(self, total: int, done: int, parallel: int):
        self.total, self.done, self.parallel = total, done, parallel
        self.predicted_done = self.actual_done = 0.0

    def left(self, predicted_left: float) -> float:
        ratio = self.actual_done / self.predicted_done if self.predicted_done > 0 else 1.0
        return predicted_left * ratio / self.parallel

    def finished(self, predicted: float, seconds: float) -> None:
        self.done += 1
        self.predicted_done += predicted
        self.actual_done += seconds


def announce(text: str) -> None:
    """One line of the experiment's progress on stdout, flushed (the lines of worker processes interleave)."""
    print(f"experiment: {text}", flush=True)


def projected(cfg: ExperimentConfig) -> dict:
    """The plan's time for cfg's scale, rows, seeds and --parallel without running anything: from the scale's
    expected sub-graph counts and the plan's measured times (what `--scale full` prints before it starts).
    {"runs", "subgraphs", "prepare_s", "pretrain_s": the pretrainings' seconds (one after another, all threads),
    "runs_s": the runs' seconds, "seconds": the total}."""
    from oar_data.vocab import bundled_vocabulary
    from pipelines.common.threads import usable_cpus

    plan = load_plan(cfg.plan)
    scale = plan.scales[cfg.scale]
    rows = selected_rows(plan, scale, cfg.only)
    seeds = cfg.seeds or scale.seeds
    counts = {"train": int(scale.expect.get("train", 0)), "validation": int(scale.expect.get("validation", 0))}
    specs = plan_runs(plan, scale, [(r, row_seeds(r, seeds)) for r in rows], bundled_vocabulary(), plan.points, "-")
    threads = max(1, (cfg.threads or usable_cpus()) // cfg.parallel)
    runs_s = sum(predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in specs)
    prepare = prepare_seconds(plan, scale) if cfg.rscan is None else 0.0
    pretrainings = {s.pretrain.hash: s.pretrain for s in specs if s.pretrain is not None}.values()
    pretrain_s = sum(pretrain_seconds(plan, p, counts["train"], threads * cfg.parallel) for p in pretrainings)
    return {"runs": len(specs), "subgraphs": counts, "prepare_s": prepare, "pretrain_s": pretrain_s,
            "runs_s": runs_s, "seconds": prepare + pretrain_s + runs_s / cfg.parallel}

