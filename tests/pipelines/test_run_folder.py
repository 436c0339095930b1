"""pipelines/training/run_folder.py: the one migration of recorded configs keeps every run's identity as it was
before each later field existed, and as it was before the migration had one table (identities pinned below)."""
import dataclasses
import hashlib

import pytest

from oar_model import ModelConfig
from pipelines.training.run_folder import LATER, MIGRATIONS, identity_key, migrated, recorded

# A checkpoint's configs as `oar train` recorded them (full train_cfg, model_cfg without its later fields at their
# earlier values), written out so that no default of today changes them.
MODEL_CFG = {"hidden": 256, "n_points": 128, "dropout": 0.4, "n_classes": 160, "n_predicates": 26,
             "dep_columns": [1, 2, 3, 4], "encoder": "fsoe", "specialize": True, "oage": True,
             "shared_relation_gnn": False, "lambda_obj": 1.0, "lambda_rel": 1.0, "lambda_orth": 0.05, "lambda_aux": 0.1,
             "beta": 1.0, "bce_reduction": "mean", "d_ind_dim": 17, "d_dep_dim": 7, "d_uni_dim": 11, "gnn_heads": 8,
             "fsoe_patches": 16, "fsoe_k": 16, "fsoe_dim": 128, "fsoe_layers": 2, "fsoe_heads": 4, "device": "cpu"}
TRAIN_CFG = {"shards": "s", "out": "o", "epochs": 100, "seed": 0, "batch_size": 8, "lr": 0.0001, "weight_decay": 0.0001,
             "warmup_epochs": 5.0, "augment": "none", "val_every": 1, "resume": False, "threads": 0,
             "max_steps_per_epoch": 0, "device": "auto", "progress": True, "precision": "fp32", "init": "",
             "train_fraction": 1.0, "lr_scaling": "none", "warmup_steps": 0, "artefacts": False}
# sha256[:16] of identity_key, computed with the code before run_folder.py (train.ADDED_FIELD_DEFAULTS,
# oar_model.config.UNRECORDED_DEFAULTS, evaluate.identity_key): a run of any version keeps its seed group.
BASE = "5c39a101e15edd56"
SET = {"precision": ("bf16", "a83d303df1516f14"), "init": ("x/encoder.pt", BASE),  # init counts by its file's digest
       "train_fraction": (0.5, "927d6113b32d1f67"), "lr_scaling": ("linear", "5961615e27c844e0"),
       "warmup_steps": (7, "af163395fb108ddf"), "artefacts": (True, "86fd7d0b0df56879")}


def checkpoint(**train) -> dict:
    return {"model_cfg": dict(MODEL_CFG), "train_cfg": TRAIN_CFG | train, "shards_config_hash": "h",
            "shards_digest": "d"}


def digest(ck: dict) -> str:
    return hashlib.sha256(identity_key(ck).encode()).hexdigest()[:16]


def test_the_table_holds_each_later_field_once_in_version_order():
    versions = [v for v, _, _ in MIGRATIONS]
    assert versions == sorted(set(versions))
    fields = [(record, k) for _, record, added in MIGRATIONS for k in added]
    assert len(fields) == len(set(fields))
    assert {k for r, k in fields if r == "train"} == set(SET)


@pytest.mark.parametrize("name", sorted(LATER["train"]))
def test_a_config_recorded_without_a_later_field_keeps_its_identity(name):
    ck = checkpoint()
    assert digest(ck) == BASE
    before = checkpoint()
    del before["train_cfg"][name]  # recorded by an oar before the field
    assert digest(before) == BASE
    assert migrated("train", before["train_cfg"]) == ck["train_cfg"]
    value, expected = SET[name]
    assert digest(checkpoint(**{name: value})) == expected  # set otherwise, it is another run


def test_the_later_model_field_and_the_shards_digest_keep_their_identities():
    ck = checkpoint()
    assert digest(ck | {"model_cfg": MODEL_CFG | {"dep_head": "plain"}}) == BASE  # recorded in full: the same run
    assert digest(ck | {"model_cfg": MODEL_CFG | {"dep_head": "lifted"}}) == "0314e16efdb48cf9"
    assert digest({k: v for k, v in ck.items() if k != "shards_digest"}) == "858826e248f69fc0"
    assert digest(ck | {"init": {"sha256": "abc"}}) == "1b63ff93f513845a"


def test_recorded_drops_what_migrated_adds():
    full = dataclasses.asdict(ModelConfig())
    full["dep_columns"] = list(full["dep_columns"])
    assert ModelConfig().to_dict() == full  # the model config itself records every field
    assert "dep_head" not in recorded("model", full)
    assert migrated("model", recorded("model", full)) == full
    assert recorded("train", migrated("train", {})) == {}


def test_a_model_config_read_without_a_later_field_gets_its_earlier_value():
    """pipelines.training.checkpoint.model_from (below run_folder) builds a checkpoint's model with
    ModelConfig.from_dict, which fills an absent field with its default: each later model field's default must be its
    earlier value."""
    defaults = {f.name: f.default for f in dataclasses.fields(ModelConfig)}
    assert {k: defaults[k] for k in LATER["model"]} == LATER["model"]
