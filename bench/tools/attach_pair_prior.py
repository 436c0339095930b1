"""Give a checkpoint trained without the class-pair prior the prior `oar train --pair-prior` would have given it.

    python bench/tools/attach_pair_prior.py --checkpoint runs/NAME/best.pt --shards SHARDS --out NEW.pt

The prior is a table the trainer fills from the training labels before the first step and the loss never reads
(ModelConfig.pair_prior), so every epoch's weights are the same with and without it
(tests/pipelines/test_pair_prior_model.py). A checkpoint of a run trained before the option therefore becomes, by
this tool, that epoch's checkpoint of the run the option would have made: its weights, and the table filled from
the train split of ``--shards`` (which must be the shards it was trained on: their digest is checked) by the
trainer's own ``fill_pair_prior``. One difference: a run with the prior validates the combined outputs, so its
best.pt may be another epoch than the run without it kept. A run trained with ``--train-fraction`` counts the
scans it saw, by the trainer's own rule (``oar_data.stream.scan_subset`` of its fraction and seed).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def attach(checkpoint: Path, shards: Path, out: Path) -> dict:
    """The checkpoint at ``checkpoint`` with pair_prior on and its table filled from ``shards``; written to ``out``."""
    from oar_data.manifest import data_digest, read_manifest
    from oar_data.stream import ShardSet, scan_subset
    from oar_model import ModelConfig, build_model
    from pipelines.training.checkpoint import load, load_weights, save
    from pipelines.training.pair_prior import fill_pair_prior
    from pipelines.training.run_folder import migrated, recorded

    ck = load(checkpoint)
    cfg = ModelConfig.from_dict(ck["model_cfg"], source=str(checkpoint))
    if cfg.pair_prior:
        raise SystemExit(f"{checkpoint}: already has a class-pair prior")
    if ck.get("shards_digest") is not None and ck["shards_digest"] != data_digest(read_manifest(shards)):
        raise SystemExit(f"{shards}: not the shards {checkpoint} was trained on (their data digest differs)")
    cfg = dataclasses.replace(cfg, pair_prior=True)
    model = build_model(cfg)
    weights = dict(ck["model"])
    train_set, tc = ShardSet(shards, "train"), migrated("train", ck.get("train_cfg", {}))
    if tc["train_fraction"] < 1:  # the scans the run saw, as pipelines.train.setup draws them
        train_set.keep_scans(scan_subset(train_set, tc["train_fraction"], tc["seed"]))
    fill_pair_prior(model, train_set, cfg)
    weights["pair_log_odds"] = model.pair_log_odds
    load_weights(model, weights, checkpoint)
    ck = ck | {"model": model.state_dict(), "model_cfg": recorded("model", cfg.to_dict())}
    out.parent.mkdir(parents=True, exist_ok=True)
    save(out, ck)
    return ck


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, type=Path, help="best.pt or last.pt of a run without the prior")
    p.add_argument("--shards", required=True, type=Path, help="the shards it was trained on")
    p.add_argument("--out", required=True, type=Path, help="the new checkpoint (a new file)")
    args = p.parse_args(argv)
    if args.out.exists():
        raise SystemExit(f"{args.out}: exists; give a new file")
    attach(args.checkpoint, args.shards, args.out)
    print(f"{args.out}: {args.checkpoint} with the class-pair prior of {args.shards}'s train split")


if __name__ == "__main__":
    main()
