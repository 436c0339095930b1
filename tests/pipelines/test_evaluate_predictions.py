"""`oar evaluate --predictions`: an export of a checkpoint scores as the checkpoint does, in HDF5 and in JSON (objects
and pairs in another order), files naming one model group as seeds, and malformed files are named errors."""
import json
import math
import shutil

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from tiny_dataset import small_model

from cli import main
from pipelines.evaluate import EvaluateConfig, run
from pipelines.export_graphs import ExportConfig
from pipelines.export_graphs import run as export
from pipelines.graphs.graph_format import read_h5_items
from pipelines.inputs.predictions_input import PredictionsError, json_subgraph, write_json

FRAMES = (0, 90, 180, 270)


@pytest.fixture(scope="module")
def checkpoint(sample_shards, tmp_path_factory):
    """A small OAR trained on the samples' shards until its metrics are far from 0 (PredCls R@50 about 17 at 0°,
    other values at 90°), so that matching them means something."""
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    out = tmp_path_factory.mktemp("pred_run")
    train(TrainConfig(shards=str(sample_shards), out=str(out), epochs=8, warmup_epochs=0, batch_size=4, lr=3e-3,
                      progress=False, precision="fp32", artefacts=False), small_model())
    return out / "best.pt"


@pytest.fixture(scope="module")
def setup(checkpoint, sample_shards, tmp_path_factory):
    """The checkpoint exported over the samples' 12 validation sub-graphs of several scans, and `oar evaluate
    --checkpoint` of it with GeoRule rows."""
    out = tmp_path_factory.mktemp("pred_export")
    export(ExportConfig(checkpoint=str(checkpoint), shards=str(sample_shards), out=str(out), formats="h5",
                        progress=False))
    ref = run(EvaluateConfig(checkpoints=(str(checkpoint),), shards=str(sample_shards), georule=True,
                             progress=False))
    return out / "graphs.h5", ref


def leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from leaves(v, f"{prefix}/{k}")
    else:
        yield prefix, tree


def assert_same_metrics(a: dict, b: dict) -> None:
    """Every metric of every frame (and the Δ rows) within 1e-9; undefined (None) in both or neither."""
    la, lb = dict(leaves({k: a[k] for k in ("frames", "delta")})), dict(leaves({k: b[k] for k in ("frames", "delta")}))
    assert la.keys() == lb.keys() and len(la) > 90  # two frames or more
    assert sum(1 for v in la.values() if v) > 40  # informative numbers, not zeros
    for key, va in la.items():
        vb = lb[key]
        assert (va is None) == (vb is None), key
        if va is not None:
            assert abs(va - vb) <= 1e-9, (key, va, vb)


def only(result: dict, path) -> dict:
    return result["checkpoints"][str(path)]


def json_doc(h5: str, shuffle: bool, **meta) -> dict:
    """The export's predictions in the JSON form (ground truth left out), objects and pairs permuted with
    ``shuffle``: what a converter of another code base writes."""
    rng = np.random.default_rng(0)
    frames = {}
    for theta in FRAMES:
        frames[theta] = []
        for it in read_h5_items(h5, theta):
            ko, ke = np.arange(len(it["object_ids"])), np.arange(len(it["edges"]))
            if shuffle:
                ko, ke = rng.permutation(ko), rng.permutation(ke)
            local = np.argsort(ko)  # old local index -> new one
            frames[theta].append(json_subgraph(it["scan"], it["sg_number"], it["object_ids"][ko], it["obj_probs"][ko],
                                               local[it["edges"][ke]], it["rel_probs"][ke]))
    return {"format_version": 1, **meta, "frames": {str(t): v for t, v in frames.items()}}


def score(path, shards, **kw) -> dict:
    return run(EvaluateConfig(checkpoints=(), predictions=(str(path),), shards=str(shards), progress=False, **kw))


def test_exported_h5_scores_as_the_checkpoint(setup, checkpoint, sample_shards):
    h5, ref = setup
    res = score(h5, sample_shards, georule=True)
    assert res["n_subgraphs"] == ref["n_subgraphs"] == 12
    assert_same_metrics(only(res, h5), only(ref, checkpoint))
    assert_same_metrics(only(res, f"{h5} + GeoRule-Hybrid"), only(ref, f"{checkpoint} + GeoRule-Hybrid"))
    entry = only(res, h5)
    assert entry["predictions"] and entry["label"] == str(h5) and entry["seed"] is None
    assert entry["model"] == {"encoder": "fsoe", "specialize": True, "oage": True, "augment": None}  # model_cfg attr


def test_a_dense_export_scores_as_the_checkpoints_dense_sweep(checkpoint, sample_shards, tmp_path):
    """--dense reads every angle of the sweep from the file (an export at every 30°), cardinal or not."""
    angles = tuple(range(0, 360, 30))
    export(ExportConfig(checkpoint=str(checkpoint), shards=str(sample_shards), out=str(tmp_path), frames=angles,
                        formats="h5", progress=False))
    kw = {"dense": True, "frames": (0, 90), "shards": str(sample_shards), "progress": False}
    ref = only(run(EvaluateConfig(checkpoints=(str(checkpoint),), **kw)), checkpoint)
    mine = only(run(EvaluateConfig(checkpoints=(), predictions=(str(tmp_path / "graphs.h5"),), **kw)),
                tmp_path / "graphs.h5")
    assert_same_metrics(mine, ref)
    assert list(mine["dense"]) == [str(a) for a in angles] and mine["dense"]["30"]["cind_R@50"] is not None
    for a, d in ref["dense"].items():
        assert mine["dense"][a].keys() == d.keys()
        for k, v in d.items():
            assert (v is None and mine["dense"][a][k] is None) or abs(mine["dense"][a][k] - v) <= 1e-9, (a, k)


def test_json_in_another_order_scores_as_the_checkpoint(setup, checkpoint, sample_shards, tmp_path):
    h5, ref = setup
    path = tmp_path / "p.json"
    path.write_text(json.dumps(json_doc(str(h5), shuffle=True, model="elsewhere", seed=3)))
    res = score(path, sample_shards, frames=FRAMES)
    assert_same_metrics(only(res, path), only(ref, checkpoint))
    assert only(res, path)["label"] == "elsewhere" and list(res["groups"]) == ["elsewhere"]


def test_the_files_probabilities_are_what_is_scored(setup, checkpoint, sample_shards, tmp_path):
    """Another model's predictions (the export's with every probability p made 1 - p) get other numbers."""
    h5, ref = setup
    doc = json_doc(str(h5), shuffle=False)
    for sgs in doc["frames"].values():
        for sg in sgs:
            sg["obj_probs"] = (1 - np.array(sg["obj_probs"])).tolist()
            sg["rel_probs"] = (1 - np.array(sg["rel_probs"])).tolist()
    path = tmp_path / "flipped.json"
    path.write_text(json.dumps(doc))
    mine, theirs = only(score(path, sample_shards), path)["frames"]["0"], only(ref, checkpoint)["frames"]["0"]
    assert mine["predcls"]["R@50"] != theirs["predcls"]["R@50"] and mine["object"]["R@1"] < theirs["object"]["R@1"]


def test_files_of_one_model_group_as_seeds_beside_a_checkpoint(setup, checkpoint, sample_shards, tmp_path):
    h5, ref = setup
    paths = []
    for seed in (1, 0):
        doc = json_doc(str(h5), shuffle=False)
        paths.append(tmp_path / f"s{seed}.json")
        write_json(paths[-1], {int(t): v for t, v in doc["frames"].items()}, model="VL-SAT", seed=seed)
    res = run(EvaluateConfig(checkpoints=(str(checkpoint),), predictions=tuple(map(str, paths)),
                             shards=str(sample_shards), progress=False, out=str(tmp_path / "out")))
    group = res["groups"]["VL-SAT"]
    assert group["n"] == 2 and group["seeds"] == [0, 1] and group["members"] == [str(paths[1]), str(paths[0])]
    assert group["std"]["frames"]["0"]["predcls"]["R@50"] == 0.0  # the same predictions twice
    mean = group["mean"]["frames"]["90"]["dep_mR@50"]
    assert mean == pytest.approx(only(ref, checkpoint)["frames"]["90"]["dep_mR@50"], abs=1e-9)
    assert "VL-SAT" in (tmp_path / "out" / "tables.txt").read_text()
    assert len(res["groups"]) == 2


def test_the_command_line_scores_predictions_without_a_checkpoint(setup, sample_shards, tmp_path):
    h5, _ = setup
    result = CliRunner().invoke(main, ["evaluate", "--predictions", str(h5), "--shards", str(sample_shards),
                                       "--frames", "0,90", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert "Table 3" in result.output
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert list(metrics["checkpoints"]) == [str(h5)] and metrics["predictions"] == [str(h5)]
    result = CliRunner().invoke(main, ["evaluate", "--shards", str(sample_shards)])
    assert result.exit_code == 1 and "expected one or more distinct files" in result.output
    result = CliRunner().invoke(main, ["evaluate", "--predictions", str(h5), "--shards", str(sample_shards),
                                       "--frame-average"])
    assert result.exit_code == 1 and "frame_average: not with predictions" in result.output


# ----------------------------------------------------------------------------------------------- malformed files
def _drop_subgraph(doc):
    del doc["frames"]["90"][4]


def _class_count(doc):
    sg = doc["frames"]["0"][2]
    sg["obj_probs"] = [row[:-1] for row in sg["obj_probs"]]


def _outside(doc):
    doc["frames"]["180"][1]["rel_probs"][3][5] = 1.5


def _nan(doc):
    doc["frames"]["0"][0]["obj_probs"][1][7] = math.nan


def _duplicated_pair(doc):
    sg = doc["frames"]["270"][3]
    sg["edges"].append(sg["edges"][2])
    sg["rel_probs"].append(sg["rel_probs"][2])


def _missing_pair(doc):
    sg = doc["frames"]["0"][5]
    del sg["edges"][0], sg["rel_probs"][0]


def _self_pair(doc):
    sg = doc["frames"]["0"][5]
    sg["edges"][0] = [1, 1]


def _other_object(doc):
    doc["frames"]["90"][0]["object_ids"][0] = 999999


def _missing_frame(doc):
    del doc["frames"]["270"]


def _extra_subgraph(doc):
    doc["frames"]["0"].append(dict(doc["frames"]["0"][0], split=77))


def _logits(doc):
    doc["frames"]["0"][0]["rel_probs"][0][0] = -2.0


def _missing_array(doc):
    del doc["frames"]["0"][0]["rel_probs"]


@pytest.mark.parametrize("break_it, item, expected", [
    (_drop_subgraph, "frame 90: sub-graph", "missing: expected every one of the 12 validation sub-graphs"),
    (_class_count, "['0'][2]", "obj_probs of shape"),
    (_outside, "['180'][1]", "rel_probs[3, 5] = 1.5 (1 outside [0, 1])"),
    (_nan, "['0'][0]", "obj_probs[1, 7] = nan (1 not finite)"),
    (_duplicated_pair, "['270'][3]", "expected each ordered (subject, object) pair once"),
    (_missing_pair, "['0'][5]", "missing: expected the shards'"),
    (_self_pair, "edges[0] = [1, 1]", "two distinct objects"),
    (_other_object, "object ids [", "expected the shards' objects of"),
    (_missing_frame, "frames['270'] missing", "a list of sub-graphs per --frames"),
    (_extra_subgraph, "_77, not in the shards", "only the 12 validation sub-graphs"),
    (_logits, "= -2 (1 outside [0, 1])", "not logits"),
    (_missing_array, "rel_probs missing", "the arrays object_ids, obj_probs, edges, rel_probs"),
])
def test_malformed_json_is_a_named_error(setup, sample_shards, tmp_path, break_it, item, expected):
    h5, _ = setup
    doc = json_doc(str(h5), shuffle=False)
    break_it(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))  # NaN written as NaN, as Python's json does
    with pytest.raises(PredictionsError) as e:
        score(path, sample_shards)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and item in msg and expected in msg and "docs/export-format.md" in msg, msg


def test_the_shards_vocabulary_and_split_are_checked(setup, sample_shards, tmp_path):
    h5, _ = setup
    doc = json_doc(str(h5), shuffle=False)
    path = tmp_path / "v.json"
    path.write_text(json.dumps(doc | {"classes": ["wall", "floor"]}))
    with pytest.raises(PredictionsError, match=r"classes\[0\] = 'wall'.*expected .* as in the shards' 160 classes"):
        score(path, sample_shards)
    path.write_text(json.dumps(doc | {"set": "train"}))
    with pytest.raises(PredictionsError, match="set 'train': expected predictions of the validation split"):
        score(path, sample_shards)
    path.write_text(json.dumps(doc | {"format_version": 2}))
    with pytest.raises(PredictionsError, match="format_version 2: expected format_version 1"):
        score(path, sample_shards)


def test_malformed_h5_is_a_named_error(setup, sample_shards, tmp_path):
    h5, _ = setup
    bad = tmp_path / "bad.h5"
    shutil.copy(h5, bad)
    with h5py.File(bad, "a") as f:
        name = list(f["90"])[3]
        del f["90"][name]
    with pytest.raises(PredictionsError, match=rf"frame 90: sub-graph {name} missing: expected every one of the 12"):
        score(bad, sample_shards)
    shutil.copy(h5, bad)
    with h5py.File(bad, "a") as f:
        g = f["0"][list(f["0"])[2]]
        probs = g["rel_probs"][()]
        probs[4, 1] = np.nan
        g["rel_probs"][...] = probs
    with pytest.raises(PredictionsError, match=r"/0/.*: rel_probs\[4, 1\] = nan \(1 not finite\): expected finite"):
        score(bad, sample_shards)
    with pytest.raises(PredictionsError, match="frame 30 missing: expected a group /30"):
        score(h5, sample_shards, dense=True)
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(PredictionsError, match="neither HDF5 nor JSON"):
        score(bad, sample_shards)


# ----------------------------------------------------------------------------------------------- VL-SAT converter
def test_a_vlsat_dump_converted_scores_as_the_checkpoint(setup, checkpoint, sample_shards, tmp_path):
    """A dump in VL-SAT's order (its sub-graphs, objects and pairs, bench/tools/convert_vlsat.py), holding the
    export's probabilities, converted: the same scores as the checkpoint; a dump of the wrong length is refused."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("convert_vlsat", root / "bench" / "tools" / "convert_vlsat.py")
    vlsat = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vlsat)
    h5, ref = setup
    samples = root / "samples"
    sgs = vlsat.subgraphs(samples / "3DSSG_subset", samples / "3RScan", vlsat.V2_LABELS)
    args = ["--ssg", str(samples / "3DSSG_subset"), "--rscan", str(samples / "3RScan"), "--obj", "probs"]
    for theta in FRAMES:
        items = {f"{it['scan']}_{it['sg_number']}": it for it in read_h5_items(h5, theta)}
        folder = tmp_path / f"dump_{theta}"
        folder.mkdir()
        for n, sg in enumerate(sgs):
            it = items[f"{sg['scan']}_{sg['split']}"]
            pos = {int(i): k for k, i in enumerate(it["object_ids"])}
            rows = {(int(s), int(o)): r for r, (s, o) in enumerate(it["edges"])}
            ids = sg["object_ids"]
            obj = it["obj_probs"][[pos[i] for i in ids]]
            rel = it["rel_probs"][[rows[(pos[ids[s]], pos[ids[o]])] for s, o in sg["edges"]]]
            np.savez(folder / f"{n:06d}.npz", obj=obj, rel=rel)
        args += ["--dump", f"{theta}={folder}"]
    assert len(sgs) == 12
    vlsat.main(args + ["--out", str(tmp_path / "vlsat.json"), "--seed", "2"])
    res = score(tmp_path / "vlsat.json", sample_shards)
    assert_same_metrics(only(res, tmp_path / "vlsat.json"), only(ref, checkpoint))
    assert res["groups"]["VL-SAT"]["seeds"] == [2]
    (tmp_path / "dump_0" / "000003.npz").unlink()
    with pytest.raises(SystemExit, match="11 .npz files: expected one per VL-SAT validation sub-graph, 12"):
        vlsat.main(args + ["--out", str(tmp_path / "v2.json")])
