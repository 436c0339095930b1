"""Issue 36 item 6: what an input may make oar allocate is bounded before it is allocated (a scan's pair count,
a checkpoint's n_points), and every checkpoint field is checked before use (the vocabularies against the model's
outputs; last.pt's epoch, best, history, optimiser, schedule and init record on --resume). Each defect of the
audit is a test here, with variants of its own."""
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cli import main
from pipelines.common.errors import CheckpointError
from pipelines.predict_scan import MAX_PAIRS, PredictConfig, check_pair_count
from pipelines.predict_scan import run as predict
from pipelines.training.checkpoint import MAX_N_POINTS, load, load_model, save


# ----------------------------------------------------------------------------------------------- pair count
def many_objects_scan(tmp_path: Path, k: int) -> tuple[Path, Path]:
    """A point cloud of ``k`` tiny objects (4 points each, 1 m apart) and its instance ids file."""
    import trimesh

    corners = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]])
    grid = np.stack(np.meshgrid(np.arange(int(np.ceil(k ** 0.5))), np.arange(int(np.ceil(k ** 0.5))),
                                indexing="ij"), -1).reshape(-1, 2)[:k]
    vertices = np.concatenate([corners + [x, y, 0] for x, y in grid.tolist()])
    ids = np.repeat(np.arange(1, k + 1), len(corners))
    trimesh.PointCloud(vertices).export(tmp_path / "many.ply")
    (tmp_path / "ids.txt").write_text("\n".join(map(str, ids.tolist())))
    return tmp_path / "many.ply", tmp_path / "ids.txt"


def test_a_scan_of_4000_tiny_objects_is_refused_before_allocating_naming_objects(tiny_checkpoint, tmp_path):
    ply, ids = many_objects_scan(tmp_path, 4000)
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["predict", "--checkpoint", str(tiny_checkpoint), "--scan", str(ply),
                                    "--instances", str(ids), "--out", str(out)])
    assert res.exit_code != 0 and "Traceback" not in res.output and "MemoryError" not in res.output, res.output
    for words in ("4000 objects make 15996000 ordered pairs", f"at most {MAX_PAIRS}", "--objects", "--context"):
        assert words in res.output, res.output
    assert not (out / "graph.json").exists()


def test_variants_the_bound_is_exact_and_objects_is_the_way_out(tiny_checkpoint, tmp_path):
    most = max(k for k in range(2, 2000) if k * (k - 1) <= MAX_PAIRS)
    check_pair_count(most, "scan", "whole")  # at the bound: accepted
    for k, context in ((most + 1, "whole"), (most + 1, "subgraphs"), (10**6, "whole")):
        with pytest.raises(ValueError, match=f"scan: {k} objects make {k * (k - 1)} ordered pairs.*{most} objects"):
            check_pair_count(k, "scan", context)
    ply, ids = many_objects_scan(tmp_path, most + 1)
    with pytest.raises(ValueError, match=str(ply)):
        predict(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(ply), instances=str(ids),
                              out=str(tmp_path / "a"), progress=False, context="subgraphs"))
    res = predict(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(ply), instances=str(ids),
                                out=str(tmp_path / "b"), progress=False, objects="1,2,3"))
    assert res["n_objects"] == 3  # the same scan, three of its objects chosen: predicted


# ----------------------------------------------------------------------------------------------- model fields
def edited(tiny_checkpoint, tmp_path, change) -> Path:
    ck = load(tiny_checkpoint)
    change(ck)
    save(tmp_path / "edited.pt", ck)
    return tmp_path / "edited.pt"


def test_a_checkpoint_with_two_million_points_per_object_is_refused(tiny_checkpoint, tmp_path):
    path = edited(tiny_checkpoint, tmp_path, lambda ck: ck["model_cfg"].update(n_points=2_000_000))
    with pytest.raises(CheckpointError, match=f"model_cfg.n_points = 2000000: expected at most {MAX_N_POINTS}"):
        load_model(path)


@pytest.mark.parametrize("change, words", [
    (lambda ck: ck["model_cfg"].update(n_points=MAX_N_POINTS + 1), f"n_points = {MAX_N_POINTS + 1}"),
    (lambda ck: ck["classes"].pop(), "classes: expected"),
    (lambda ck: ck.update(classes=ck["classes"][:1]), "1 classes: expected"),
    (lambda ck: ck["relationships"].pop(), "relationships: expected"),
    (lambda ck: ck["classes"].append("extra"), "classes: expected"),
])
def test_variants_model_fields_the_weights_do_not_fix(tiny_checkpoint, tmp_path, change, words):
    path = edited(tiny_checkpoint, tmp_path, change)
    with pytest.raises(CheckpointError, match=words):
        load_model(path)


def test_a_classes_list_shorter_than_the_outputs_is_named_by_predict(tiny_checkpoint, tiny_shards, tmp_path):
    from tiny_dataset import REF

    path = edited(tiny_checkpoint, tmp_path, lambda ck: ck["classes"].pop())
    scan = Path(tiny_shards).parent / "3RScan" / REF
    res = CliRunner().invoke(main, ["predict", "--checkpoint", str(path), "--scan", str(scan),
                                    "--out", str(tmp_path / "o")])
    assert res.exit_code != 0 and "IndexError" not in res.output and "Traceback" not in res.output, res.output
    assert str(path) in res.output and "the model's outputs" in res.output


# ----------------------------------------------------------------------------------------------- --resume
@pytest.fixture(scope="module")
def run_folder(tiny_shards, tmp_path_factory):
    """A finished 2-epoch run (last.pt), its options."""
    from oar_model import ModelConfig
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    out = tmp_path_factory.mktemp("resume") / "run"
    cfg = TrainConfig(shards=str(tiny_shards), out=str(out), epochs=2, warmup_epochs=1, progress=False,
                      precision="fp32")
    train(cfg, ModelConfig())
    return cfg


def resumed(run_folder, tmp_path, change):
    """--resume from a copy of the run whose last.pt went through ``change``."""
    import dataclasses
    import shutil

    from oar_model import ModelConfig
    from pipelines.train import run as train

    out = Path(shutil.copytree(run_folder.out, tmp_path / "run"))
    ck = load(out / "last.pt")
    change(ck)
    save(out / "last.pt", ck)
    return train(dataclasses.replace(run_folder, out=str(out), resume=True), ModelConfig())


def test_resume_from_an_empty_scheduler_state_is_named(run_folder, tmp_path):
    with pytest.raises(CheckpointError, match=r"last.pt: scheduler \[\]: expected the schedule state"):
        resumed(run_folder, tmp_path, lambda ck: ck.update(scheduler={}))


@pytest.mark.parametrize("change, words", [
    (lambda ck: ck.update(epoch=1.5), "epoch = 1.5: expected the integer epoch"),
    (lambda ck: ck.update(epoch=True), "epoch = True"),
    (lambda ck: ck.update(epoch=-1), "epoch = -1"),
    (lambda ck: ck.update(epoch=7), "epoch = 7: expected the integer epoch (0 to 1"),
    (lambda ck: ck.update(best=float("nan")), "best = nan"),
    (lambda ck: ck.update(best="high"), "best = 'high'"),
    (lambda ck: ck.update(history={"a": 1}), "history of type dict"),
    (lambda ck: ck.pop("optimizer"), "optimizer of type NoneType"),
    (lambda ck: ck["optimizer"].update(param_groups=[]), "0 parameter groups"),
    (lambda ck: ck["optimizer"]["param_groups"][0].update(lr=float("inf")), "param_groups[0].lr = inf"),
    (lambda ck: ck["optimizer"]["param_groups"][0].update(params=[0, 1]), "param_groups[0]"),
    (lambda ck: ck["optimizer"]["state"][0].update(exp_avg=torch.zeros(3, 3, 3)), "optimizer state 0.exp_avg"),
    (lambda ck: ck["scheduler"].update(last_epoch="10"), "scheduler last_epoch = '10'"),
    (lambda ck: ck["scheduler"].update(base_lrs=[]), "scheduler base_lrs = []"),
    (lambda ck: ck.update(init="encoder.pt"), "init = encoder.pt"),
])
def test_variants_every_resume_field_is_checked_before_use(run_folder, tmp_path, change, words):
    with pytest.raises(CheckpointError) as e:
        resumed(run_folder, tmp_path, change)
    assert "last.pt" in str(e.value) and words in str(e.value), str(e.value)


def test_a_good_last_pt_still_resumes(run_folder, tmp_path):
    res = resumed(run_folder, tmp_path, lambda ck: None)
    assert res is not None


@pytest.mark.parametrize("init", ["encoder.pt", {"sha": "x"}, {"sha256": 5}])
def test_variants_an_init_record_that_is_not_one_is_named_by_identity_key(tiny_checkpoint, init):
    from pipelines.training.run_folder import identity_key

    ck = load(tiny_checkpoint)
    key = identity_key(ck, tiny_checkpoint)
    with pytest.raises(CheckpointError, match=f"{tiny_checkpoint}: init = "):
        identity_key(ck | {"init": init}, tiny_checkpoint)
    assert identity_key(ck | {"init": None}, tiny_checkpoint) == key  # a scratch run's key: no init record
