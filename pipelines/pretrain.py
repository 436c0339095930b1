"""`oar pretrain --shards S --out P`: pretrain FSOE without labels on the train split's objects (oar_model/pretrain.py).

The data are the unique objects (scan, instance) of the train sub-graphs, points only. The run folder is the
trainer's (pipelines.training.run_folder): ``check_run_folder`` refuses to overwrite a run or to resume another one,
last.pt (student, teacher, predictor, optimiser, schedule) is written at the end of each epoch with the trainer's
trusted-checkpoint code, and ``--resume`` continues at the next epoch boundary with the result of an uninterrupted
run. Each epoch also writes P/encoder.pt, the student encoder that ``oar train --init`` starts from.

Labels are read in one place only, ``object_labels``, for the linear probe: after each epoch a logistic regression
on the frozen encoder's features of the train objects, scored on the validation objects. The probe never selects
what is saved (encoder.pt is always the last epoch's), so labels shape nothing that is pretrained.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from oar_data.atomic import append_line, dumps
from oar_data.layout import CURVES, ENCODER_FILE, LAST, LOG
from oar_data.registry import DEVICES, OBJECTIVES, PRECISIONS
from pipelines.training.checkpoint import plot_curves, save
from pipelines.training.encoder_init import encoder_payload
from pipelines.training.lr_schedule import lr_factor
from pipelines.training.run_folder import (
    check_run_folder,
    keep_log_before,
    restore,
    training_payload,
)

RUN_KIND = "oar-pretrain-run"
# Logistic-regression probe: L-BFGS iterations on the full train set and its L2 weight (on standardised features).
PROBE_ITERATIONS = 100
PROBE_L2 = 1e-3


@dataclass(frozen=True)
class PretrainConfig:
    shards: str
    out: str
    epochs: int = 10
    seed: int = 0
    batch_size: int = 32           # objects per step
    lr: float = 1e-3
    weight_decay: float = 0.05
    warmup_epochs: float = 3.0
    mask_ratio: float = 0.75
    objective: str = "latent"      # a name of OBJECTIVES (oar_data.registry)
    resume: bool = False
    threads: int = 0               # 0: all cores of this process's share
    device: str = "auto"
    progress: bool = True
    precision: str = "fp32"

    def __post_init__(self) -> None:
        for name, low in (("epochs", 1), ("batch_size", 1), ("seed", 0), ("threads", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"pretrain: {name} = {value!r}; expected an integer >= {low}")
        for name, low, high in (("lr", 0, math.inf), ("weight_decay", 0, math.inf), ("warmup_epochs", 0, math.inf),
                                ("mask_ratio", 0, 1)):
            value = getattr(self, name)
            ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
            if not ok or not low <= value < high or (name in ("lr", "mask_ratio") and value == 0):
                raise ValueError(f"pretrain: {name} = {value!r}; expected a finite number in "
                                 f"{'(' if name in ('lr', 'mask_ratio') else '['}{low}, {high})")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"pretrain: objective = {self.objective!r}; expected one of {OBJECTIVES}")
        if self.device not in DEVICES:
            raise ValueError(f"pretrain: device = {self.device!r}; expected one of {DEVICES}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"pretrain: precision = {self.precision!r}; expected one of {PRECISIONS}")


def split_objects(shards: str | Path, split: str, field: str = "obj_points",
                  manifest: dict | None = None) -> np.ndarray:
    """``field`` (a per-object shard array) of every unique object (scan, instance) of the split's sub-graphs, in
    the shards' order (first occurrence): (N, P, 3) points by default. ``manifest``: the shards' one, if read."""
    from oar_data.stream import ShardSet

    set_ = ShardSet(shards, split, manifest=manifest)
    seen, rows = set(), []
    for s, j in set_.index:
        a = set_.arrays(s)
        scan = set_.shards[s]["scans"][a["sg_scan"][j]]
        for k in range(a["obj_ptr"][j], a["obj_ptr"][j + 1]):
            key = (scan, int(a["obj_instance"][k]))
            if key not in seen:
                seen.add(key)
                rows.append(a[field][k])
    if not rows:
        return np.zeros((0,), np.float32)
    return np.stack(rows)


def object_labels(shards: str | Path, split: str, manifest: dict | None = None) -> np.ndarray:
    """Class ids of ``split_objects(shards, split)``, in its order: the probe's labels, read nowhere else."""
    return split_objects(shards, split, "obj_class", manifest).astype(np.int64)


def encode(encoder, points: np.ndarray, batch_size: int):
    """Frozen features (N, hidden) of ``points`` (N, P, 3), in eval mode, without autograd."""
    import torch

    device = next(encoder.parameters()).device
    encoder.eval()
    with torch.no_grad():
        out = [encoder(torch.from_numpy(points[k:k + batch_size]).float().to(device)).float().cpu()
               for k in range(0, len(points), batch_size)]
    return torch.cat(out) if out else torch.zeros(0)


def probe_accuracy(train_x, train_y, val_x, val_y) -> float:
    """Object accuracy (%) on (val_x, val_y) of a multinomial logistic regression fitted on (train_x, train_y):
    features standardised with the train statistics, L-BFGS from zero weights (deterministic). A validation class
    absent from train counts as wrong."""
    import torch

    classes, y = torch.unique(torch.as_tensor(train_y), return_inverse=True)
    mean, std = train_x.mean(dim=0), train_x.std(dim=0).clamp_min(1e-6)
    x, xv = (train_x - mean) / std, (val_x - mean) / std
    w = torch.zeros(x.shape[1], len(classes), requires_grad=True)
    b = torch.zeros(len(classes), requires_grad=True)
    opt = torch.optim.LBFGS([w, b], max_iter=PROBE_ITERATIONS, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(x @ w + b, y) + PROBE_L2 * w.square().sum()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        predicted = classes[(xv @ w + b).argmax(dim=1)]
    return 100.0 * float((predicted == torch.as_tensor(val_y)).float().mean()) if len(val_y) else float("nan")


def linear_probe(encoder, probe: dict, batch_size: int) -> float:
    """``probe_accuracy`` of the encoder's features; ``probe`` holds the train and validation points and labels."""
    if not len(probe["val_points"]):
        return float("nan")
    return probe_accuracy(encode(encoder, probe["train_points"], batch_size), probe["train_labels"],
                          encode(encoder, probe["val_points"], batch_size), probe["val_labels"])


def _setup(cfg: PretrainConfig, model_cfg):
    """Check the shards and the run folder, then build the pretrainer, optimiser and schedule (restored when
    resuming) and read the objects. Nothing is written before the checks pass."""
    import torch

    from oar_data.manifest import read_manifest
    from oar_model import ModelConfig, build_model
    from oar_model.pretrain import LatentPretrainer, visible_count
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads
    from pipelines.training.precision import check_precision

    set_threads(cfg.threads)
    device = resolve_device(cfg.device)
    check_precision(cfg.precision, device)
    manifest = read_manifest(cfg.shards)  # read once: the model config and every split's objects use it
    if not isinstance(model_cfg, ModelConfig):
        model_cfg = ModelConfig.from_manifest(manifest, **model_cfg)
    if model_cfg.encoder != "fsoe":
        raise ValueError(f"pretrain: encoder {model_cfg.encoder!r}; expected 'fsoe' (the yaw-invariant encoder)")
    visible_count(model_cfg.fsoe_patches, cfg.mask_ratio)
    points = split_objects(cfg.shards, "train", manifest=manifest)
    if len(points) == 0:
        raise ValueError(f"{cfg.shards}: no train objects; expected shards made with --split train or all")
    resumed = check_run_folder(cfg, model_cfg, manifest)
    if resumed is not None and resumed.get("kind") != RUN_KIND:
        from pipelines.common.errors import CheckpointError

        raise CheckpointError(Path(cfg.out) / LAST, f"kind {resumed.get('kind', '(absent)')!r}",
                              f"last.pt of `oar pretrain` (kind {RUN_KIND!r}), not of another stage")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    pre = LatentPretrainer(build_model(model_cfg).encoder, cfg.mask_ratio, cfg.objective).to(device)
    steps = math.ceil(len(points) / cfg.batch_size)
    opt = torch.optim.AdamW(pre.trained_parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, steps, cfg.epochs, cfg.warmup_epochs))
    state = {"start_epoch": 0, "best": -1.0, "history": []}
    if resumed is not None:
        start, best, history = restore(resumed, pre, opt, sched, out / LAST)
        state = {"start_epoch": start, "best": best, "history": history}
    probe = {"train_points": points, "train_labels": object_labels(cfg.shards, "train", manifest),
             "val_points": split_objects(cfg.shards, "validation", manifest=manifest)}
    probe["val_labels"] = object_labels(cfg.shards, "validation", manifest) if len(probe["val_points"]) \
        else np.zeros(0)
    keep_log_before(out / LOG, state["start_epoch"])
    if state["start_epoch"] == 0:  # the probe of the random encoder: what pretraining is measured against
        acc = linear_probe(pre.encoder, probe, cfg.batch_size)
        append_line(out / LOG, dumps({"kind": "val", "epoch": -1, "probe_acc": acc}))
        print(f"linear probe before pretraining: {acc:.1f} % object accuracy on validation", flush=True)
    return model_cfg, pre, opt, sched, points, probe, steps, manifest, state


def _epoch(cfg: PretrainConfig, pre, opt, sched, points: np.ndarray, steps: int, epoch: int, log: Path) -> dict:
    """One epoch of latent-prediction steps over the train objects in a (seed, epoch) order; logs each step."""
    import torch
    from tqdm import tqdm

    from oar_model.pretrain import ema_momentum
    from pipelines.training.precision import forward_context

    device = next(pre.parameters()).device
    torch.manual_seed(cfg.seed * 100003 + epoch)  # the masks of an epoch: a resumed run draws the same ones
    order = np.random.default_rng([cfg.seed, epoch]).permutation(len(points))
    pre.train()
    t0 = time.perf_counter()
    total = steps * cfg.epochs
    with tqdm(total=steps, desc=f"pretrain {epoch + 1}/{cfg.epochs}", unit="batch", disable=not cfg.progress) as bar:
        for b in range(steps):
            step = epoch * steps + b
            batch = torch.from_numpy(points[order[b * cfg.batch_size:(b + 1) * cfg.batch_size]]).float().to(device)
            with forward_context(cfg.precision, device):
                loss = pre.loss(batch)
            opt.zero_grad(set_to_none=True)
            loss.float().backward()
            lr_used = opt.param_groups[0]["lr"]
            opt.step()
            sched.step()
            momentum = ema_momentum(step, total)
            pre.update_teacher(momentum)
            value = float(loss.detach())
            append_line(log, dumps({"kind": "step", "epoch": epoch, "step": step + 1, "loss": value,
                                         "lr": lr_used, "momentum": momentum}))
            bar.set_postfix(loss=f"{value:.4f}")
            bar.update(1)
    return {"kind": "val", "epoch": epoch, "seconds": time.perf_counter() - t0}


def run(cfg: PretrainConfig, model_cfg) -> dict:
    """Pretrain ``model_cfg``'s encoder as ``cfg`` says (a ModelConfig, or the switches of one built from the shards'
    manifest: ``oar_model.ModelConfig.from_manifest``); returns the run folder, the probe accuracy of each epoch
    and the history. The run folder is held throughout (one writer, no
    write through a link in it: oar_data.folders)."""
    from oar_data.folders import owned_folder

    with owned_folder(cfg.out, "oar pretrain"):
        return _run(cfg, model_cfg)


def _run(cfg: PretrainConfig, model_cfg) -> dict:
    model_cfg, pre, opt, sched, points, probe, steps, manifest, state = _setup(cfg, model_cfg)
    out, history = Path(cfg.out), state["history"]
    for epoch in range(state["start_epoch"], cfg.epochs):
        rec = _epoch(cfg, pre, opt, sched, points, steps, epoch, out / LOG)
        rec["probe_acc"] = linear_probe(pre.encoder, probe, cfg.batch_size)
        history.append(rec)
        append_line(out / LOG, dumps(rec))
        print(f"epoch {epoch + 1}/{cfg.epochs}: linear probe {rec['probe_acc']:.1f} % object accuracy on validation",
              flush=True)
        state["best"] = max(state["best"], rec["probe_acc"])
        save(out / ENCODER_FILE, encoder_payload(pre.encoder, model_cfg, manifest, asdict(cfg), epoch))
        save(out / LAST, training_payload(pre, opt, sched, epoch, state["best"], history, asdict(cfg), model_cfg,
                                          manifest) | {"kind": RUN_KIND})
        plot_curves(out / LOG, out / CURVES, parts=(), metrics=("probe_acc",),
                    title="linear probe on validation")
    return {"out": str(out), "objects": len(points), "history": history,
            "probe_acc": [r["probe_acc"] for r in history]}
