"""A run (one row at one seed) and its identity: the config hash that says whether a finished run is still the
one the plan asks for. The hash digests the shards' contents, every model and training option that changes what
the run computes, the options of the pretraining its encoder starts from, and the evaluation options, so the same
run hashes the same on any machine. A pretraining (PretrainSpec) has an identity of its own, shared by the runs
that start from it."""
from __future__ import annotations

from dataclasses import dataclass

from oar_data.hashing import digest
from pipelines.experiment.plan import ExperimentPlan, Row, Scale


@dataclass(frozen=True)
class PretrainSpec:
    """One `oar pretrain` of the benchmark's train objects, which every run whose row names the same options starts
    from. ``options``: the PretrainConfig fields that change what it computes; ``model``: the ModelConfig it
    pretrains the encoder of (the default model with the row's encoder fields: the encoder is built first, so its
    weights depend on those alone); ``hash`` digests the data, the encoder's fields and the options."""

    options: dict
    model: dict
    hash: str

    @property
    def key(self) -> str:
        return f"pretrain-{self.hash[:8]}"


@dataclass(frozen=True)
class RunSpec:
    """One training + evaluation: a row's switches at one seed. ``config`` is what ``hash`` digests."""

    row: str
    seed: int
    model: dict
    train: dict
    evaluate: dict
    config: dict
    hash: str
    source: tuple[str, str] | None = None  # an evaluation-only run: the (row, hash) of the run it evaluates
    pretrain: PretrainSpec | None = None   # the pretraining its encoder starts from (None: random weights)

    @property
    def key(self) -> str:
        return f"{self.row}/seed{self.seed}"

    @property
    def views(self) -> int:
        """Sub-graph views per item and epoch, as the training stream counts them (4 for the "(aug)" rows)."""
        from oar_data.stream import augment_views

        return augment_views(self.train.get("augment", "none"))


def shards_fingerprint(manifest: dict) -> str:
    """The shards' contents: their config hash and every shard's checksum (the same on any machine); the data
    digest `oar inspect` shows and runs record (oar_data.manifest.data_digest)."""
    from oar_data.manifest import data_digest

    return data_digest(manifest)


def manifest_vocabulary(manifest: dict):
    from oar_data.types import Vocabulary

    return Vocabulary(classes=tuple(manifest["classes"]), relationships=tuple(manifest["relationships"]))


def plan_runs(plan: ExperimentPlan, scale: Scale, selection: list[tuple[Row, tuple[int, ...]]], vocab, points: int,
              data: str, precision: str = "fp32") -> list[RunSpec]:
    """The runs of (row, seeds) pairs, in that order; a derived row adds its source's runs (deduplicated), and a
    frame-average row also its own evaluation-only run of each (after it: ``RunSpec.source``).

    vocab: the shards' Vocabulary; points: per object; data: shards_fingerprint (all three go into the hash);
    precision: the trainings' (a later field: in the hash only when it is not fp32, run_folder.MIGRATIONS).
    The TrainConfig fields that do not change what a run computes (run_folder.FREE_ON_RESUME) stay out of the hash.
    With ``scale.equal_steps`` a row that shows each item in 4 frames per epoch trains a quarter of the epochs
    (and of the warm-up): every row makes the same number of optimiser steps. A row that trains on a fraction F of
    the train scans makes about F times the batches per epoch: at every scale it trains 1/F times the epochs and the
    warm-up, and validates every 1/F epochs, so that it makes about the optimiser steps of a full-label run and
    chooses its checkpoint among as many validations (exactly the same steps as every other row of that F at one
    seed, which trains on the same scans: scratch and pretrained runs are compared at equal fine-tuning steps).
    A row with ``pretrain`` starts from the PretrainSpec of its options (its own step: pretraining.py); the
    pretraining's epochs are the scale's ``pretrain_epochs``."""
    specs: dict[str, RunSpec] = {}
    for row, seeds in selection:
        source = plan.rows[row.derive] if row.derive else row
        for seed in seeds:
            spec = _spec(plan, scale, source, seed, vocab, points, data, precision)
            specs.setdefault(spec.key, spec)
            if row.frame_average:
                config = spec.config | {"evaluate": spec.evaluate | {"frame_average": True}}
                specs.setdefault(f"{row.name}/seed{seed}", RunSpec(row.name, seed, spec.model, spec.train,
                                                                   config["evaluate"], config, digest(config),
                                                                   (spec.row, spec.hash), spec.pretrain))
    return list(specs.values())


def _spec(plan: ExperimentPlan, scale: Scale, row: Row, seed: int, vocab, points: int, data: str,
          precision: str) -> RunSpec:
    from dataclasses import asdict

    from oar_data.stream import augment_views
    from oar_model import ModelConfig
    from pipelines.training.config import TrainConfig
    from pipelines.training.run_folder import identity_configs

    model = ModelConfig.from_vocabulary(vocab, n_points=points, **row.model)
    views = augment_views(row.train.get("augment", "none")) if scale.equal_steps else 1
    epochs, warmup, stretch = scale.epochs // views, scale.warmup_epochs / views, {}
    fraction = row.train.get("train_fraction", 1.0)
    if fraction < 1:  # the full-label steps (see plan_runs); full-label rows keep the expressions they hashed with
        epochs, warmup = round(epochs / fraction), warmup / fraction
        stretch = {"val_every": max(1, round(1 / fraction))}
    # artefacts: off unless a row asks, as every published run trained (a default changed since cannot move them)
    train = TrainConfig(shards="-", out="-", epochs=epochs, seed=seed, lr=scale.lr, warmup_epochs=warmup,
                        precision=precision, **({"artefacts": False} | stretch | row.train))
    evaluate = {"split": "validation", "frames": list(plan.frames), "dense": row.dense,
                "dense_step": scale.dense_step or plan.dense_step, "georule": row.georule}
    model_d, train_d = identity_configs(model.to_dict(), asdict(train))
    config = {"data": data, "model": model_d, "train": train_d, "evaluate": evaluate}
    pretrain = _pretrain_spec(scale, row, vocab, points, data, precision)
    if pretrain is not None:  # absent for scratch runs: their hashes stay those from before pretraining
        config["pretrain"] = pretrain.options
    return RunSpec(row.name, seed, model_d, train_d, evaluate, config, digest(config), pretrain=pretrain)


def _pretrain_spec(scale: Scale, row: Row, vocab, points: int, data: str, precision: str) -> PretrainSpec | None:
    """The pretraining ``row`` starts from (None without ``pretrain``), at the scale's pretrain_epochs and the
    trainings' precision (in the options only when it is not fp32, as for the trainings)."""
    if row.pretrain is None:
        return None
    from dataclasses import asdict

    from oar_model import ModelConfig
    from pipelines.pretrain import PretrainConfig
    from pipelines.training.encoder_init import ENCODER_FIELDS
    from pipelines.training.run_folder import FREE_ON_RESUME, recorded

    model = ModelConfig.from_vocabulary(vocab, n_points=points,
                                        **{k: v for k, v in row.model.items() if k in ENCODER_FIELDS})
    cfg = PretrainConfig(shards="-", out="-", epochs=scale.pretrain_epochs, precision=precision, **row.pretrain)
    options = {k: v for k, v in asdict(cfg).items()
               if k not in FREE_ON_RESUME and not (k == "precision" and v == "fp32")}
    model_d = {k: v for k, v in recorded("model", model.to_dict()).items() if k != "device"}
    identity = {"data": data, "encoder": {k: model_d[k] for k in ENCODER_FIELDS}, "pretrain": options}
    return PretrainSpec(options, model_d, digest(identity))

