"""encoder.pt, what `oar pretrain` hands to `oar train --init`: its contents, its trusted reading, and the check
that it fits the model to be trained. Both stages import it (neither imports the other for it)."""
from __future__ import annotations

from pathlib import Path

from oar_data.layout import ENCODER_FILE
from pipelines.training.checkpoint import load
from pipelines.training.run_folder import recorded

ENCODER_KIND = "oar-pretrained-encoder"
# The ModelConfig fields the encoder's weights depend on (what ENCODER_BUILDERS in oar_model/oar.py reads, and
# the points per object, which the patch counts are checked against): an init must agree on all of them.
ENCODER_FIELDS = ("encoder", "hidden", "n_points", "fsoe_patches", "fsoe_k", "fsoe_dim", "fsoe_layers",
                  "fsoe_heads")


def encoder_payload(encoder, model_cfg, manifest: dict, pretrain_cfg: dict, epoch: int) -> dict:
    """encoder.pt: the student encoder's weights, the model config it was built from, and where it came from (the
    shards' vocabularies, schema and config hash, the pretraining options and epoch). Plain values only."""
    return {"kind": ENCODER_KIND, "model": encoder.state_dict(), "model_cfg": recorded("model", model_cfg.to_dict()),
            "classes": manifest["classes"], "relationships": manifest["relationships"],
            "schema_version": manifest["schema_version"], "shards_config_hash": manifest["config_hash"],
            "pretrain_cfg": pretrain_cfg, "epoch": epoch}


def load_encoder(path: str | Path, model_cfg) -> dict:
    """encoder.pt of `oar pretrain`, read as a trusted checkpoint (no code in it runs), and checked against the
    model to be trained: ENCODER_FIELDS must be equal. Raises CheckpointError naming the file and each field."""
    from pipelines.common.errors import CheckpointError

    ck = load(path)
    if ck.get("kind") != ENCODER_KIND:
        raise CheckpointError(path, f"kind {ck.get('kind', '(absent: a checkpoint of oar train)')!r}",
                              f"{ENCODER_FILE} written by `oar pretrain` (kind {ENCODER_KIND!r})")
    now = model_cfg.to_dict()
    diff = [f"{n}: {ck['model_cfg'].get(n)!r} in the encoder, {now[n]!r} in the model" for n in ENCODER_FIELDS
            if ck["model_cfg"].get(n) != now[n]]
    if diff:
        raise CheckpointError(path, "encoder configuration differs: " + "; ".join(diff),
                              "an encoder pretrained with the model's encoder sizes and points per object")
    return ck


def init_record(path: str | Path, model_cfg) -> tuple[dict, dict]:
    """(encoder weights, the record a run started from them keeps as its "init") for ``oar train --init PATH``.
    The record's sha256 of the file is the init's identity: --resume and evaluate's groups compare it."""
    import hashlib

    ck = load_encoder(path, model_cfg)
    with open(path, "rb") as f:
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    return ck["model"], {"sha256": digest, "pretrain_epochs": ck["epoch"] + 1,
                         "shards_config_hash": ck["shards_config_hash"]}
