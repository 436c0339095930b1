"""The learning-rate schedule of `oar train` (and `oar pretrain`): the paper's setting (`--paper-schedule`), the peak
rate scaled with the global batch, a linear warm-up and a cosine decay to 0 at the last step."""
from __future__ import annotations

import math

# The paper's training setting (its Experiments section), which `oar train --paper-schedule` pins; TrainConfig's
# defaults are these but for the precision (auto: pipelines.training.precision) and DEFAULT_CHANGES.
PAPER_SCHEDULE = {"epochs": 100, "batch_size": 8, "lr": 1e-4, "lr_scaling": "none", "warmup_epochs": 5.0,
                  "warmup_steps": 0, "precision": "fp32"}
# Where `oar train`'s defaults leave the paper: a 12-epoch run on a generated benchmark scored on real scans
# (docs/results/sim-to-real) is trained with these; at the paper's rate a short run spends its first five
# epochs warming up.
DEFAULT_CHANGES = {"lr": 1e-3, "warmup_epochs": 1.0}
# The batch the paper trains with: --lr-scaling scales --lr by the global batch relative to this one.
REFERENCE_BATCH = PAPER_SCHEDULE["batch_size"]


def schedule_options(options: dict, given: set[str], paper: bool) -> dict:
    """`oar train`'s PAPER_SCHEDULE options as the command line sets them (``given``: the names it was given).
    With --paper-schedule (``paper``): PAPER_SCHEDULE, refusing any of them given with another value. Else
    ``options``, where a warm-up given in steps alone sets warmup_epochs to 0 (both given is refused by
    pipelines.training.config.TrainConfig)."""
    if not paper:
        return options | ({"warmup_epochs": 0.0} if options["warmup_steps"] and "warmup_epochs" not in given else {})
    for name in sorted(given & set(PAPER_SCHEDULE)):
        if options[name] != PAPER_SCHEDULE[name]:
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"--paper-schedule sets {flag} {PAPER_SCHEDULE[name]}; got {flag} {options[name]} (drop "
                             "one of the two)")
    return dict(PAPER_SCHEDULE)


def scaled_lr(cfg, world: int = 1) -> float:
    """The peak learning rate: ``cfg.lr`` times (global batch / REFERENCE_BATCH) for "linear", its square root for
    "sqrt", 1 for "none"; the global batch is ``batch_size`` x ``world`` ranks (DDP averages their gradients)."""
    ratio = cfg.batch_size * world / REFERENCE_BATCH
    return cfg.lr * {"none": 1.0, "linear": ratio, "sqrt": math.sqrt(ratio)}[cfg.lr_scaling]


def lr_factor(step: int, steps_per_epoch: int, epochs: int, warmup_epochs: float, warmup_steps: int = 0) -> float:
    """Linear warm-up over ``warmup_steps`` optimiser steps when > 0, else over ``warmup_epochs`` (rounded to whole
    steps), then cosine decay to 0 at the last step."""
    warm = warmup_steps or (max(1, round(warmup_epochs * steps_per_epoch)) if warmup_epochs > 0 else 0)
    total = max(1, epochs * steps_per_epoch)
    if step < warm:
        return (step + 1) / warm
    span = max(1, total - warm)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warm) / span)))


def warmup_note(lr: float, steps_per_epoch: int, epochs: int, warmup_epochs: float,
                warmup_steps: int = 0) -> str | None:
    """What to tell a run whose warm-up is longer than the run (its learning rate never reaches ``lr``), else None."""
    total = steps_per_epoch * epochs
    if not (warmup_epochs > epochs or warmup_steps > total):
        return None
    peak = lr * lr_factor(total - 1, steps_per_epoch, epochs, warmup_epochs, warmup_steps)
    warm = f"{warmup_steps} steps" if warmup_steps else f"{warmup_epochs:g} epochs"
    return (f"note: warm-up ({warm}) is longer than the run ({epochs} epochs, {total} steps): the learning rate peaks "
            f"at {peak:.3g} instead of {lr:g} (set --warmup-epochs or --warmup-steps)")
