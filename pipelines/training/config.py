"""What `oar train` is told: TrainConfig, the training options (checked when made), and model_config, the model
config of a shard folder. Stages that plan, hash or name runs (pipelines.experiment, bench) import them from here;
pipelines.train is the training loop."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from oar_data.registry import AUGMENTS, AUTO_PRECISION, DEVICES, LR_SCALINGS, PRECISIONS
from pipelines.training.lr_schedule import DEFAULT_CHANGES, PAPER_SCHEDULE


@dataclass(frozen=True)
class TrainConfig:
    shards: str
    out: str
    epochs: int = PAPER_SCHEDULE["epochs"]
    seed: int = 0
    batch_size: int = PAPER_SCHEDULE["batch_size"]
    lr: float = DEFAULT_CHANGES["lr"]
    weight_decay: float = 1e-4
    warmup_epochs: float = DEFAULT_CHANGES["warmup_epochs"]
    augment: str = "none"          # a name of AUGMENTS (its stream frame option: stream.augment_frame)
    val_every: int = 1
    resume: bool = False
    threads: int = 0               # 0: all cores of this process's share
    max_steps_per_epoch: int = 0   # 0: the whole epoch (a cap is for smoke runs and benchmarks)
    device: str = "auto"           # auto: CUDA when torch sees a GPU, else the CPU
    progress: bool = True
    precision: str = AUTO_PRECISION  # bf16: the forward under bfloat16 autocast; auto: pipelines.training.precision
    init: str = ""                 # encoder.pt of `oar pretrain` to start the encoder from ("": random weights)
    train_fraction: float = 1.0    # train on this share of the train scans (oar_data.stream.scan_subset)
    lr_scaling: str = PAPER_SCHEDULE["lr_scaling"]  # a name of LR_SCALINGS: as given, or scaled (scaled_lr)
    warmup_steps: int = 0          # > 0: the warm-up in optimiser steps, instead of warmup_epochs (then 0)
    artefacts: bool = True         # redraw training objects as a scanner leaves them (oar_data.artefacts)

    def __post_init__(self) -> None:
        for name, low in (("epochs", 1), ("batch_size", 1), ("val_every", 1), ("seed", 0), ("threads", 0),
                          ("max_steps_per_epoch", 0), ("warmup_steps", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"train: {name} = {value!r}; expected an integer >= {low}")
        for name, positive in (("lr", True), ("weight_decay", False), ("warmup_epochs", False)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0 or (positive and value == 0):
                raise ValueError(f"train: {name} = {value!r}; expected a finite number {'>' if positive else '>='} 0")
        for name, names in (("augment", AUGMENTS), ("device", DEVICES), ("precision", (AUTO_PRECISION, *PRECISIONS)),
                            ("lr_scaling", LR_SCALINGS)):
            if getattr(self, name) not in names:
                raise ValueError(f"train: {name} = {getattr(self, name)!r}; expected one of {names}")
        if self.warmup_steps and self.warmup_epochs:
            raise ValueError(f"train: warmup_steps = {self.warmup_steps} and warmup_epochs = {self.warmup_epochs!r}; "
                             "expected one of them 0 (the warm-up is given in steps or in epochs)")
        f = self.train_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 < f <= 1:
            raise ValueError(f"train: train_fraction = {f!r}; expected a number in (0, 1]")


def model_config(shards: str | os.PathLike, **switches):
    """The model config for a shard folder, read from its manifest: the vocabulary's class and predicate counts and
    observer-dependent columns, the points per object, plus ``switches`` (for a caller without the manifest in
    hand; the trainer builds it with ``ModelConfig.from_manifest`` from the manifest its stream read)."""
    from oar_data.manifest import read_manifest
    from oar_model import ModelConfig

    return ModelConfig.from_manifest(read_manifest(shards), **switches)
