"""--frame-average: any checkpoint's predictions averaged over the four cardinal turns of the input are exactly
C4-equivariant: at θ + 90° they are Π_90 of those at θ, objects unchanged; evaluate reports Δ = 0 at every
cardinal frame and export writes what predict_items gives."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_dataset import REF, small_model

from oar_data.frames import column_permutation
from oar_data.stream import ShardSet
from oar_model import build_model
from pipelines.evaluate import EvaluateConfig, evaluate_model
from pipelines.export_graphs import ExportConfig, run
from pipelines.graphs.graph_format import read_h5_items
from pipelines.graphs.predict_shards import predict_items

MODELS = {"oar": {}, "baseline": dict(encoder="pointnet", specialize=False, oage=False)}


@pytest.fixture(scope="module")
def val_set(tiny_shards):
    return ShardSet(tiny_shards, "validation")


def model_of(name: str):
    torch.manual_seed(0)
    return build_model(small_model(**MODELS[name])).eval()


def worst_turn_error(model, shardset, theta: float, frame_average: bool) -> tuple[float, float]:
    """Largest |p(θ + 90) - Π_90 p(θ)| over the split, for predicates and for objects."""
    a = predict_items(model, shardset, theta, frame_average=frame_average)
    b = predict_items(model, shardset, theta + 90, frame_average=frame_average)
    perm = column_permutation(90, shardset.predicates)
    rel = max(np.abs(y["rel_probs"][:, perm] - x["rel_probs"]).max() for x, y in zip(a, b))
    obj = max(np.abs(y["obj_probs"] - x["obj_probs"]).max() for x, y in zip(a, b))
    return float(rel), float(obj)


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("theta", [0, 90, 180, 270, 15])
def test_frame_averaged_predictions_turn_exactly(val_set, name, theta):
    rel, obj = worst_turn_error(model_of(name), val_set, theta, frame_average=True)
    assert rel <= 1e-6 and obj <= 1e-6


def test_without_averaging_the_baseline_does_not_turn_exactly(val_set):
    """The check above can fail: a PointNet baseline's predictions are not equivariant."""
    rel, obj = worst_turn_error(model_of("baseline"), val_set, 0, frame_average=False)
    assert rel > 1e-4 and obj > 1e-4


def test_the_average_is_the_mean_of_the_turns_mapped_back(val_set):
    model = model_of("baseline")
    averaged = predict_items(model, val_set, 0, frame_average=True)
    turns = {t: predict_items(model, val_set, t) for t in (0, 90, 180, 270)}
    for i, item in enumerate(averaged):
        rel = np.mean([turns[t][i]["rel_probs"][:, column_permutation(t, val_set.predicates)] for t in turns], axis=0)
        obj = np.mean([turns[t][i]["obj_probs"] for t in turns], axis=0)
        assert np.allclose(item["rel_probs"], rel, atol=1e-7) and np.allclose(item["obj_probs"], obj, atol=1e-7)
        assert np.array_equal(item["gt_rel"], turns[0][i]["gt_rel"])


class FrameBound(torch.nn.Module):
    """Reads the answers from the batch, blurred by the frame's Δx: good, and not equivariant."""

    def forward(self, batch):
        obj = torch.nn.functional.one_hot(batch["obj_labels"], 160).float() * 3
        return {"obj_logits": obj + batch["points"][:, :1, 0],
                "rel_logits": (batch["rel_labels"] * 2 - 1) * 2 + 3 * batch["d_dep"][:, :1]}


def test_evaluate_reports_no_change_across_cardinal_frames(val_set):
    keys = ("predcls", "sgcls", "object", "predicate", "triplet", "dep_mR@50", "ind_mR@50")
    cfg = EvaluateConfig(checkpoints=("-",), shards="-", frame_average=True, progress=False)
    res = evaluate_model(FrameBound(), val_set, cfg, {})
    assert res["frames"]["0"]["predcls"]["R@50"] > 0
    for theta in ("90", "180", "270"):
        for key in keys:
            assert res["frames"][theta][key] == res["frames"]["0"][key], (theta, key)
    plain = evaluate_model(FrameBound(), val_set, EvaluateConfig(checkpoints=("-",), shards="-", progress=False), {})
    assert any(plain["frames"]["90"][key] != plain["frames"]["0"][key] for key in keys)


def test_export_writes_the_frame_averaged_predictions(tiny_checkpoint, tiny_shards, val_set, tmp_path):
    from pipelines.training.checkpoint import load_model

    cfg = ExportConfig(checkpoint=str(tiny_checkpoint), shards=str(tiny_shards), out=str(tmp_path), formats="h5",
                       frames="0,90", frame_average=True, progress=False)
    res = run(cfg)
    model, _ = load_model(tiny_checkpoint)
    want = predict_items(model, val_set, 90, frame_average=True)
    got = read_h5_items(res["h5"], 90)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert np.allclose(g["rel_probs"], w["rel_probs"], atol=1e-7)
    import h5py

    with h5py.File(res["h5"]) as f:
        assert bool(f.attrs["frame_average"])


@pytest.fixture(scope="module")
def lifted_run(tiny_shards, tmp_path_factory):
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    out = tmp_path_factory.mktemp("lifted")
    train(TrainConfig(shards=str(tiny_shards), out=str(out), epochs=1, warmup_epochs=0, progress=False,
                      precision="fp32"), small_model(dep_head="lifted"))  # fp32: labels name other precisions
    return out


def test_a_trained_lifted_run_turns_exactly(lifted_run, tiny_shards, val_set):
    from pipelines.evaluate import run as evaluate
    from pipelines.training.checkpoint import load_model

    model, _ = load_model(lifted_run / "best.pt")
    for theta in (0, 90, 180, 270):
        assert max(worst_turn_error(model, val_set, theta, frame_average=False)) <= 1e-6

    res = evaluate(EvaluateConfig(checkpoints=(str(lifted_run / "best.pt"),), shards=str(tiny_shards),
                                  progress=False))
    (group,) = res["groups"].values()
    (entry,) = res["checkpoints"].values()
    assert entry["label"] == "OAR[lifted]" and entry["model"]["dep_head"] == "lifted"
    for theta in ("90", "180", "270"):
        assert set(group["mean"]["delta"][theta].values()) == {0.0}, theta


def test_resume_refuses_the_other_head(lifted_run, tiny_shards):
    from oar_data.errors import OARError
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    with pytest.raises(OARError, match="dep_head"):
        train(TrainConfig(shards=str(tiny_shards), out=str(lifted_run), epochs=1, warmup_epochs=0, resume=True,
                          progress=False), small_model())


@pytest.mark.parametrize("context", ["whole", "subgraphs"])
def test_predict_with_frame_average_turns_exactly_with_the_observer(tiny_checkpoint, tiny_shards, tmp_path, context):
    """`oar predict --frame-average`: the graph for an observer turned by 90° is Π_90 of the first, at a cardinal
    heading and at 37°; without it the tiny checkpoint's probabilities move."""
    from pipelines.graphs.graph_format import read_h5_items
    from pipelines.predict_scan import PredictConfig
    from pipelines.predict_scan import run as predict

    scan = Path(tiny_shards).parent / "3RScan" / REF
    preds = tuple(ShardSet(tiny_shards, "validation").predicates)
    perm = column_permutation(90, preds)

    def probs(yaws, fa):
        out = tmp_path / f"{context}-{fa}-{'_'.join(map(str, yaws))}"
        res = predict(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(scan), out=str(out), progress=False,
                                    yaw=",".join(map(str, yaws)), context=context, frame_average=fa))
        return [read_h5_items(res["h5"], f["theta"])[0] for f in res["frames"]], res

    for yaws in ((90, 0), (53, -37)):  # the observer turned right by 90°: frame θ + 90°
        (a, b), res = probs(yaws, True)
        assert np.abs(b["rel_probs"][:, perm] - a["rel_probs"]).max() <= 1e-6
        assert np.abs(b["obj_probs"] - a["obj_probs"]).max() <= 1e-6
    assert json.loads(Path(res["json"]).read_text())["scans"][0]["frame_average"] is True
    (a, b), _ = probs((53, -37), False)
    assert np.abs(b["rel_probs"][:, perm] - a["rel_probs"]).max() > 1e-5
