"""`oar train --shards`: stream the shards and train OAR. A linear loop, top to bottom: ``setup`` (check, build,
restore), ``train_epoch`` (the steps), ``end_epoch`` (validate, log, save), ``run`` (the epochs).

Runs as one process or under ``torchrun --nproc_per_node=N`` (gloo): each epoch's shuffled sub-graphs are dealt to
the ranks in turn, equal batch counts per rank (``oar_data.stream.epoch_order``); rank 0 validates, logs and
checkpoints. The run folder (never overwritten; ``--resume`` continues only the same run, to the uninterrupted
result) and the checkpoints it holds: pipelines.training.run_folder.
"""
from __future__ import annotations

import math
import os
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from oar_data.atomic import append_line, dumps
from oar_data.errors import NonFiniteError
from oar_data.folders import owned_folder
from oar_data.layout import BEST, CURVES, LAST, LOG
from oar_data.registry import AUTO_PRECISION
from pipelines.training.checkpoint import check_finite_weights, load, load_weights, plot_curves, save
from pipelines.training.config import TrainConfig
from pipelines.training.lr_schedule import lr_factor, scaled_lr, warmup_note
from pipelines.training.run_folder import (
    check_run_folder,
    keep_log_before,
    restore,
    run_precision,
    training_payload,
)

# curves.png is redrawn after an epoch only when this many seconds have passed since it was last drawn, and after
# the last epoch: a drawing costs a sizeable share of a short epoch (the demo's).
CURVES_EVERY_S = 10.0
DIVERGED = "finite values: the run diverged (try a lower --lr); last.pt, if any, holds the last finished epoch"


def _dist():
    import torch.distributed as dist

    if "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    if dist.is_initialized():
        return dist, dist.get_rank(), dist.get_world_size()
    return None, 0, 1


@dataclass
class Run:
    """One training run's state, built by ``setup`` and advanced by ``train_epoch`` / ``end_epoch``."""

    cfg: TrainConfig
    model_cfg: object
    dist: object
    rank: int
    stream: object
    manifest: dict
    model: object
    ddp: object
    opt: object
    sched: object
    val_set: object
    steps_per_epoch: int
    out: Path
    log_path: Path  # out/log.jsonl
    start_epoch: int = 0
    best: float = -1.0
    history: list = field(default_factory=list)
    step: int = 0
    plotted: float = -math.inf  # time.perf_counter() of the last curves.png
    init: dict | None = None    # what the encoder started from (pipelines.training.encoder_init.init_record), or None


def setup(cfg: TrainConfig, model_cfg) -> Run:
    """Check everything (shards against the model, the run folder), then build the model, optimiser and schedule,
    restoring them from last.pt when resuming. Nothing is written before the checks pass. ``model_cfg``: see ``run``."""
    import torch

    from oar_data.stream import ShardSet, StreamConfig, SubgraphStream, augment_frame, scan_subset
    from oar_model import ModelConfig, build_model
    from pipelines.common.device import resolve_device
    from pipelines.common.threads import set_threads
    from pipelines.training.encoder_init import init_record
    from pipelines.training.pair_prior import fill_pair_prior
    from pipelines.training.precision import check_precision

    dist, rank, world = _dist()
    set_threads(cfg.threads, share=world)
    device = resolve_device(cfg.device)
    if cfg.precision != AUTO_PRECISION:
        check_precision(cfg.precision, device)
    stream = SubgraphStream(StreamConfig(cfg.shards, "train", cfg.batch_size, cfg.seed, True,
                                         augment_frame(cfg.augment), rank, world, cfg.artefacts))
    if cfg.train_fraction < 1:
        stream.set.keep_scans(scan_subset(stream.set, cfg.train_fraction, cfg.seed))
    if len(stream.set) == 0:
        raise ValueError(f"{cfg.shards}: no train sub-graphs; expected shards made with --split train or all")
    manifest = stream.set.manifest  # read once: the model config, the checks and the validation set use it
    if isinstance(model_cfg, ModelConfig):
        model_cfg.check_vocabulary(manifest, cfg.shards)
    else:
        model_cfg = ModelConfig.from_manifest(manifest, **model_cfg)
    init_state, init = init_record(cfg.init, model_cfg) if cfg.init else (None, None)
    resumed = check_run_folder(cfg, model_cfg, manifest, init)
    cfg = replace(cfg, precision=run_precision(cfg, device, resumed, dist))  # as recorded: never "auto"
    if dist:
        dist.barrier()  # every rank has checked the folder before rank 0 writes to it
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    model = build_model(model_cfg).to(device)
    if model_cfg.pair_prior and resumed is None:  # a resumed run restores it with the weights
        fill_pair_prior(model, stream.set, model_cfg)
    if init_state is not None:
        load_weights(model.encoder, init_state, cfg.init)
    steps_per_epoch = len(stream) if not cfg.max_steps_per_epoch else min(len(stream), cfg.max_steps_per_epoch)
    # fused: one kernel for all parameters instead of several per tensor (python bench/step.py speed)
    lr = scaled_lr(cfg, world)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=cfg.weight_decay, fused=True)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, steps_per_epoch, cfg.epochs, cfg.warmup_epochs, cfg.warmup_steps))
    val_set = ShardSet(cfg.shards, "validation", manifest=manifest) if rank == 0 else None
    run = Run(cfg, model_cfg, dist, rank, stream, manifest, model,
              torch.nn.parallel.DistributedDataParallel(model) if dist else model, opt, sched,
              val_set, steps_per_epoch, out, out / LOG,
              init=init)
    if resumed is not None:
        run.start_epoch, run.best, run.history = restore(resumed, model, opt, sched, out / LAST)
    run.step = run.start_epoch * steps_per_epoch
    if rank == 0:
        keep_log_before(run.log_path, run.start_epoch)  # a resumed run redoes start_epoch: its old lines go
        if run.start_epoch == 0 and (note := warmup_note(lr, steps_per_epoch, cfg.epochs, cfg.warmup_epochs,
                                                         cfg.warmup_steps)):
            print(note, flush=True)
    return run


def train_step(model, batch: dict, model_cfg, opt=None, precision: str = "fp32", device=None) -> tuple[float, dict]:
    """One training step as `oar train` takes it (the bench scripts time this function): the forward of ``model``
    (the DDP wrapper under torchrun) under ``precision``, the loss, the backward and, with ``opt``, its step;
    without, fresh gradients only. ``device``: where it runs (default: its parameters'). Returns the loss and parts."""
    from oar_model import compute_loss
    from pipelines.training.precision import as_float, forward_context

    device = device if device is not None else next(model.parameters()).device
    with forward_context(precision, device):
        outputs = model(batch)
    loss, parts = compute_loss(as_float(outputs), batch, model_cfg)
    (opt if opt is not None else model).zero_grad(set_to_none=True)
    loss.backward()
    value = float(loss.detach())
    if opt is not None:
        opt.step()
    return value, parts


def train_epoch(run: Run, epoch: int) -> dict:
    """One epoch of steps; logs each step (rank 0). Returns the epoch's timing record."""
    import torch
    from tqdm import tqdm

    cfg = run.cfg
    device = next(run.model.parameters()).device
    # Dropout draws come from (seed, epoch): a resumed run repeats an uninterrupted one exactly.
    torch.manual_seed(cfg.seed * 100003 + epoch)
    run.stream.set_epoch(epoch)
    run.ddp.train()
    bar = tqdm(total=run.steps_per_epoch, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch",
               disable=not cfg.progress or run.rank != 0)
    wait, compute, items, t_last = 0.0, 0.0, 0, time.perf_counter()
    for b, batch in enumerate(run.stream):
        if b >= run.steps_per_epoch:
            break
        t_data = time.perf_counter()
        lr_used = run.opt.param_groups[0]["lr"]
        loss_value, parts = train_step(run.ddp, batch, run.model_cfg, run.opt, cfg.precision, device)
        if not math.isfinite(loss_value):  # stopped before any checkpoint holds the weights of this step
            raise NonFiniteError(run.log_path, f"loss {loss_value} at step {run.step + 1} (epoch {epoch + 1})",
                                 DIVERGED)
        run.sched.step()
        t_done = time.perf_counter()
        wait, compute, t_last = wait + (t_data - t_last), compute + (t_done - t_data), t_done
        items += int(batch["obj_batch"].max()) + 1
        run.step += 1
        if run.rank == 0:
            append_line(run.log_path, dumps({"kind": "step", "epoch": epoch, "step": run.step, "loss": loss_value,
                                             **parts, "lr": lr_used}, run.log_path))
            bar.set_postfix(loss=f"{loss_value:.3f}", items_s=f"{items / max(wait + compute, 1e-9):.1f}")
            bar.update(1)
    bar.close()
    return {"kind": "epoch", "epoch": epoch, "data_wait_share": wait / max(wait + compute, 1e-9),
            "items_per_s": items / max(wait + compute, 1e-9), "seconds": wait + compute}


def validate(model, val_set, batch_size: int) -> dict:
    """Reference-frame metrics that select the checkpoint (rotated frames never do)."""
    from oar_eval.metrics import evaluate_all
    from pipelines.graphs.predict_shards import predict_items
    from pipelines.training.checkpoint import check_finite_outputs

    items = predict_items(model, val_set, 0, batch_size)  # with a class-pair prior: what the model will output
    for it in items:
        check_finite_outputs(it, "the model", f"validation sub-graph {it['scan']}_{it['sg_number']}")
    m = evaluate_all(items)
    # float(): plain numbers, not numpy scalars, which a checkpoint may not hold (see pipelines.training.checkpoint)
    return {"sgcls_mR@50": float(m["sgcls"]["mR@50"]), "sgcls_R@50": float(m["sgcls"]["R@50"]),
            "predcls_R@50": float(m["predcls"]["R@50"]), "predcls_mR@50": float(m["predcls"]["mR@50"]),
            "object_R@1": float(m["object"]["R@1"])}


def end_epoch(run: Run, epoch: int, rec: dict) -> None:
    """Rank 0: validate when due, log, keep best.pt (reference-frame SGCls mR@50) and last.pt, redraw the curves
    (the first epoch of a process, then after CURVES_EVERY_S and after the last epoch)."""
    cfg = run.cfg
    if run.dist:
        run.dist.barrier()
    if run.rank == 0:
        # a step can make the weights non-finite with a finite loss (its last one): checked before saving them
        check_finite_weights(run.model.state_dict(), run.log_path, f"after step {run.step} (epoch {epoch + 1})",
                             DIVERGED)
        if len(run.val_set) and ((epoch + 1) % cfg.val_every == 0 or epoch + 1 == cfg.epochs):
            try:
                rec |= {"kind": "val", **validate(run.model, run.val_set, cfg.batch_size)}
            except NonFiniteError as e:  # finite weights whose outputs overflow
                raise NonFiniteError(run.log_path, f"validation after step {run.step} (epoch {epoch + 1}): {e.item}",
                                     DIVERGED) from None
        run.history.append(rec)
        append_line(run.log_path, dumps(rec, run.log_path))
        payload = training_payload(run.model, run.opt, run.sched, epoch, run.best, run.history, asdict(cfg),
                                   run.model_cfg, run.manifest) | ({"init": run.init} if run.init else {})
        score = rec.get("sgcls_mR@50")
        if score is not None and score > run.best:
            run.best = payload["best"] = score
            save(run.out / BEST, payload | {"best_epoch": epoch})
        save(run.out / LAST, payload)
        if epoch + 1 == cfg.epochs or time.perf_counter() - run.plotted >= CURVES_EVERY_S:
            plot_curves(run.log_path, run.out / CURVES)
            run.plotted = time.perf_counter()
    if run.dist:
        run.dist.barrier()


def run(cfg: TrainConfig, model_cfg) -> dict:
    """Train ``model_cfg`` as ``cfg`` says; returns the run folder and the best score. ``model_cfg``: a ModelConfig
    (checked against the shards' vocabulary), or the switches (ModelConfig fields) of one built for the shards from
    the manifest the stream read (what `oar train` passes). Rank 0 holds the run folder throughout (one writer per
    folder, no write through a link in it)."""
    _, rank, _ = _dist()
    with owned_folder(cfg.out, "oar train") if rank == 0 else nullcontext():
        r = setup(cfg, model_cfg)
        for epoch in range(r.start_epoch, cfg.epochs):
            end_epoch(r, epoch, train_epoch(r, epoch))
        if r.rank == 0 and not (r.out / BEST).exists():  # no validation split: keep the last one
            save(r.out / BEST, load(r.out / LAST))
    if r.dist:
        r.dist.destroy_process_group()
    return {"out": str(r.out), "best_sgcls_mR@50": r.best, "history": r.history, "rank": r.rank, "steps": r.step}
