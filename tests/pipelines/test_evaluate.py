import json

import numpy as np
import pytest
import torch
from pictures import drawn_png
from tiny_dataset import small_model

from oar_data.frames import CARDINAL, DIRECTIONS, permutation, permute_labels, rotate_points
from oar_data.stream import ShardSet
from oar_eval.georule import georule_probs
from pipelines.evaluate import EvaluateConfig, dense_metrics, evaluate_model, frame_metrics, run
from pipelines.graphs.predict_shards import predict_items

SCENE = {"R@20", "R@50", "R@100", "mR@20", "mR@50", "mR@100"}
FRAME_KEYS = {"predcls", "sgcls", "object", "predicate", "triplet", "dep_mR@50", "ind_mR@50", "per_predicate_R@50"}


class Oracle(torch.nn.Module):
    """A predictor that reads its answers from the batch: objects from obj_labels; predicates from rel_labels
    ("perfect") or, for the directional ones, from the geometric rule on the batch's points ("rule")."""

    def __init__(self, mode: str, predicates):
        super().__init__()
        self.mode, self.dep = mode, [predicates.index(d) for d in DIRECTIONS]

    def forward(self, batch):
        obj = torch.nn.functional.one_hot(batch["obj_labels"], 160).float() * 30
        if self.mode == "perfect":
            return {"obj_logits": obj, "rel_logits": (batch["rel_labels"] * 2 - 1) * 30}
        p = np.full(batch["rel_labels"].shape, 0.01)
        p[:, self.dep] = georule_probs(batch["points"].numpy(), batch["edge_index"].T.numpy())
        p = np.clip(p, 1e-6, 1 - 1e-6)
        return {"obj_logits": obj, "rel_logits": torch.from_numpy(np.log(p / (1 - p))).float()}


def cfg_for(**kw):
    return EvaluateConfig(checkpoints=("oracle",), shards="-", progress=False, **kw)


@pytest.fixture(scope="module")
def val_set(tiny_shards):
    return ShardSet(tiny_shards, "validation")


@pytest.fixture(scope="module")
def seed_pair(tiny_shards, tmp_path_factory):
    """Two small checkpoints whose configs differ only by seed."""
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    mc = small_model()
    paths = []
    for seed in (0, 1):
        out = tmp_path_factory.mktemp(f"seed{seed}")
        train(TrainConfig(shards=str(tiny_shards), out=str(out), epochs=1, warmup_epochs=0, seed=seed,
                          progress=False, precision="fp32"), mc)  # fp32: labels name other precisions
        paths.append(str(out / "best.pt"))
    return paths


def test_reader_reindexes_labels_once(val_set):
    oracle = Oracle("perfect", val_set.predicates)
    items = predict_items(oracle, val_set, 90)
    for i, item in enumerate(items):
        manual = permute_labels(val_set.item(i, 0)["rel_labels"], 90, val_set.predicates)
        np.testing.assert_array_equal(val_set.item(i, 90)["rel_labels"], manual)
        np.testing.assert_array_equal(item["gt_rel"], manual)
        assert manual[:, 1:5].any() and not np.array_equal(manual, val_set.item(i, 0)["rel_labels"])


def test_perfect_predictions_score_100_in_every_frame(val_set):
    res = evaluate_model(Oracle("perfect", val_set.predicates), val_set, cfg_for(), {})
    assert list(res["frames"]) == ["0", "90", "180", "270"] and res["georule"] is None and res["dense"] is None
    for f in res["frames"].values():
        values = [f[fam][k] for fam in ("predcls", "sgcls", "object", "predicate", "triplet") for k in f[fam]]
        values += [f["dep_mR@50"], f["ind_mR@50"]] + list(f["per_predicate_R@50"].values())
        assert all(v == 100.0 for v in values if v is not None) and f["dep_mR@50"] == 100.0


def test_rule_predictor_scores_the_same_directional_metrics_in_every_frame(val_set):
    res = evaluate_model(Oracle("rule", val_set.predicates), val_set, cfg_for(), {})
    frames = res["frames"]
    assert {f["dep_mR@50"] for f in frames.values()} == {100.0}
    for theta in CARDINAL:
        per = frames[str(theta)]["per_predicate_R@50"]
        assert all(per[moved] == frames["0"]["per_predicate_R@50"][d] for d, moved in permutation(theta).items())
    # Π_90 applied a second time on top of the reader's would fail the rule-perfect predictor (not 0 here: the
    # tiny scene's pairs carry two directions, e.g. left + behind, and a hit pair credits both).
    items = predict_items(Oracle("rule", val_set.predicates), val_set, 90)
    twice = [dict(it, gt_rel=permute_labels(it["gt_rel"], 90, val_set.predicates)) for it in items]
    assert frame_metrics(twice, val_set.predicates)["dep_mR@50"] <= 62.5


def test_rule_predictor_is_frame_invariant_on_a_random_scene():
    rng = np.random.default_rng(1)
    predicates = tuple(f"p{c}" for c in range(26))
    predicates = predicates[:1] + tuple(DIRECTIONS) + predicates[5:]
    items0 = []
    for _ in range(20):
        k = int(rng.integers(4, 8))  # <= 42 edges: every edge's one candidate makes the top 50
        points = (rng.normal(size=(k, 8, 3)) * 0.1 + rng.uniform(-2, 2, size=(k, 1, 3))).astype(np.float32)
        edges = np.array([(i, j) for i in range(k) for j in range(k) if i != j])
        gt = (rng.random((len(edges), 26)) < 0.05).astype(np.int64)
        rule = georule_probs(points, edges)
        major = rule == rule.max(1, keepdims=True)
        # Half the edges carry their dominant direction, some of those also the minor one (left + behind, ...).
        gt[:, 1:5] = (rng.random((len(edges), 1)) < 0.5) & (major | ((rule > 0) & (rng.random((len(edges), 4)) < 0.3)))
        items0.append({"points": points, "edges": edges, "gt_obj": rng.integers(0, 160, k), "gt_rel": gt})

    def scored(theta, twice=False):
        out = []
        for it in items0:
            pts = rotate_points(it["points"], theta)
            rel = np.full((len(it["edges"]), 26), 0.02)
            rel[:, 1:5] = georule_probs(pts, it["edges"])
            out.append({"edges": it["edges"], "gt_obj": it["gt_obj"], "rel_probs": rel,
                        "obj_probs": np.full((len(it["gt_obj"]), 160), 1 / 160),
                        "gt_rel": permute_labels(it["gt_rel"], theta * (1 + twice), predicates)})
        return frame_metrics(out, predicates)

    ref = scored(0)
    assert ref["dep_mR@50"] == 100.0
    for theta in (90, 180, 270):
        m = scored(theta)
        # equal up to the order in which mR sums its (permuted) classes
        assert m["dep_mR@50"] == ref["dep_mR@50"] and m["predcls"] == pytest.approx(ref["predcls"], rel=1e-12)
        if theta != 180:  # Π_180 twice is the identity; Π_90 or Π_270 twice (= Π_180) must fail the rule
            assert scored(theta, twice=True)["dep_mR@50"] < 50


def test_ind_restriction_ignores_directional_predictions():
    predicates = ("supported by",) + tuple(DIRECTIONS) + tuple(f"p{c}" for c in range(5, 26))
    gt = np.zeros((3, 26), np.int64)
    gt[0, [1, 5]] = 1  # left + an independent predicate
    gt[1, 1] = 1       # left only: no C_ind pair
    gt[2, 7] = 1       # an independent predicate only
    rel = np.full((3, 26), 0.01)
    rel[:, 1] = 0.9    # "left" is every edge's best predicate
    rel[0, 5], rel[2, 7] = 0.5, 0.4
    item = {"edges": np.array([[0, 1], [1, 0], [0, 2]]), "gt_obj": np.zeros(3, np.int64), "gt_rel": gt,
            "obj_probs": np.full((3, 160), 1 / 160), "rel_probs": rel}
    full = frame_metrics([item], predicates)
    d = dense_metrics([item], predicates, full)
    assert full["predcls"]["R@50"] == pytest.approx(200 / 3) and d["cind_R@50"] == 100.0
    assert d["cind_mR@50"] == 100.0 and d["R@50"] == full["predcls"]["R@50"]
    assert set(dense_metrics([item], predicates, None)) == {"cind_R@50", "cind_mR@50"}


def test_run_writes_metrics_tables_csv_and_pngs(tiny_checkpoint, tiny_shards, tmp_path):
    from pipelines.reports.evaluate_report import render_tables

    path = str(tiny_checkpoint)
    res = run(EvaluateConfig(checkpoints=(path,), shards=str(tiny_shards), georule=True, out=str(tmp_path),
                             progress=False))
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert set(saved) == {"split", "shards", "n_subgraphs", "frames", "dense_angles", "checkpoints", "groups",
                          "timing_s"}
    assert list(saved["checkpoints"]) == [path, path + " + GeoRule-Hybrid"]
    entry = saved["checkpoints"][path]
    assert set(entry) == {"label", "model", "seed", "georule", "frames", "delta"}
    assert entry["model"] == {"encoder": "fsoe", "specialize": True, "oage": True, "augment": "none"}
    assert entry["seed"] == 0 and list(entry["frames"]) == ["0", "90", "180", "270"]
    assert list(entry["delta"]) == ["90", "180", "270"]
    for f in entry["frames"].values():
        assert set(f) == FRAME_KEYS and set(f["predcls"]) == set(f["sgcls"]) == SCENE
        assert set(f["object"]) == {"R@1", "R@5"} and set(f["predicate"]) == {"R@1", "R@3"}
        assert set(f["triplet"]) == {"R@50", "R@100", "mR@50"} and len(f["per_predicate_R@50"]) == 26
    d90 = entry["delta"]["90"]["R@50"]
    assert d90 == pytest.approx(entry["frames"]["90"]["predcls"]["R@50"] - entry["frames"]["0"]["predcls"]["R@50"])
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 4 and rows[0].startswith("checkpoint,label,georule,seed")
    tables = (tmp_path / "tables.txt").read_text()
    assert tables == render_tables(res) and "OAR + GeoRule-Hybrid" in tables
    assert all(t in tables for t in ("Table 1", "Table 2", "Table 3", "Δ90°", "Observer-Dependent mR@50"))
    assert drawn_png(tmp_path / "overall_r50.png") == (440, 1551)  # three panels of 4.7 x 4 inches at 110 dpi
    height, width = drawn_png(tmp_path / "per_predicate_r50.png")
    assert height == 308 * len(res["frames"]) and width >= 1320  # a 2.8-inch panel per frame, 12 inches or more
    assert not list(tmp_path.glob("*.tmp*"))


def test_seeds_are_grouped_as_mean_and_std(seed_pair, tiny_checkpoint, tiny_shards, tmp_path):
    from pipelines.reports.evaluate_report import render_tables

    res = run(EvaluateConfig(checkpoints=(*seed_pair, str(tiny_checkpoint)), shards=str(tiny_shards),
                             frames=(0, 90), out=str(tmp_path), progress=False))
    groups = res["groups"]
    assert list(groups) == ["OAR", "OAR #2"]  # same switches, other sizes: a separate configuration
    g = groups["OAR"]
    assert g["members"] == seed_pair and g["seeds"] == [0, 1] and g["n"] == 2
    assert groups["OAR #2"]["n"] == 1 and groups["OAR #2"]["std"]["frames"]["0"]["predcls"]["R@50"] is None
    for t, fam, key in (("0", "object", "R@5"), ("90", "triplet", "R@100"), ("90", "predcls", "mR@50")):
        v = [res["checkpoints"][p]["frames"][t][fam][key] for p in seed_pair]
        assert g["mean"]["frames"][t][fam][key] == pytest.approx(np.mean(v))
        assert g["std"]["frames"][t][fam][key] == pytest.approx(np.std(v, ddof=1))
    assert g["mean"]["delta"]["90"]["R@50"] == pytest.approx(np.mean([res["checkpoints"][p]["delta"]["90"]["R@50"]
                                                                      for p in seed_pair]))
    assert json.loads((tmp_path / "metrics.json").read_text())["groups"] == groups
    row = next(line for line in render_tables(res).splitlines() if line.startswith("OAR  "))
    assert "±" in row


def test_dense_returns_every_30_degree_angle(tiny_checkpoint, tiny_shards, tmp_path, val_set):
    res = run(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), frames=(0,), dense=True,
                             out=str(tmp_path), progress=False))
    entry = res["checkpoints"][str(tiny_checkpoint)]
    assert list(entry["dense"]) == [str(a) for a in range(0, 360, 30)] and list(entry["frames"]) == ["0"]
    for a, d in entry["dense"].items():
        expected = {"cind_R@50", "cind_mR@50"} | ({"R@50", "dep_mR@50", "ind_mR@50"} if int(a) % 90 == 0 else set())
        assert set(d) == expected
    assert entry["dense"]["0"]["dep_mR@50"] == entry["frames"]["0"]["dep_mR@50"]
    assert drawn_png(tmp_path / "dense.png") == (440, 1320)
    assert len((tmp_path / "dense.csv").read_text().splitlines()) == 1 + 12
    perfect = evaluate_model(Oracle("perfect", val_set.predicates), val_set, cfg_for(frames=(0,), dense=True), {})
    assert all(d["cind_R@50"] == 100.0 and d["cind_mR@50"] == 100.0 for d in perfect["dense"].values())


def test_dense_cardinal_angles_agree_with_or_without_their_frames(val_set):
    # A cardinal angle only the sweep visits gets table3_metrics (one PredCls ranking), not every metric.
    from oar_model import ModelConfig, build_model
    from pipelines.evaluate import table3_metrics

    torch.manual_seed(3)
    model = build_model(ModelConfig(n_points=val_set.manifest["config"]["points"]))
    only_0 = evaluate_model(model, val_set, cfg_for(frames=(0,), dense=True), {})
    every = evaluate_model(model, val_set, cfg_for(frames=CARDINAL, dense=True), {})
    assert list(only_0["frames"]) == ["0"] and only_0["dense"] == every["dense"]
    full = every["frames"]["90"]
    assert only_0["dense"]["90"]["dep_mR@50"] == full["dep_mR@50"] and full["dep_mR@50"] is not None
    item = {"edges": np.array([[0, 1], [1, 0]]), "gt_obj": np.zeros(2, np.int64),
            "gt_rel": np.eye(2, 26, 1, dtype=np.int64), "obj_probs": np.full((2, 160), 1 / 160),
            "rel_probs": np.linspace(0.01, 0.99, 52).reshape(2, 26)}
    predicates = tuple(val_set.predicates)
    t3, fm = table3_metrics([item], predicates), frame_metrics([item], predicates)
    assert t3 == {"predcls": {"R@50": fm["predcls"]["R@50"]}, "dep_mR@50": fm["dep_mR@50"],
                  "ind_mR@50": fm["ind_mR@50"]}


def test_config_and_checkpoint_errors(tiny_checkpoint, tiny_shards, tmp_path):
    from pipelines.common.errors import CheckpointError
    from pipelines.training.checkpoint import load, save

    with pytest.raises(ValueError, match="cardinal"):
        EvaluateConfig(checkpoints=("a.pt",), shards="s", frames=(0, 45))
    with pytest.raises(ValueError, match="distinct"):
        EvaluateConfig(checkpoints=("a.pt", "a.pt"), shards="s")
    ck = load(tiny_checkpoint)
    ck["relationships"] = ck["relationships"][:-1]
    save(tmp_path / "other.pt", ck)
    with pytest.raises(CheckpointError, match="other.pt.*26 predicates"):
        run(EvaluateConfig(checkpoints=(str(tmp_path / "other.pt"),), shards=str(tiny_shards), progress=False))


def test_a_bad_last_checkpoint_stops_the_run_before_any_prediction(tiny_checkpoint, tiny_shards, tmp_path,
                                                                    monkeypatch):
    import pipelines.evaluate as ev
    from pipelines.common.errors import CheckpointError

    (tmp_path / "bad.pt").write_text("garbage\n")
    calls = []
    monkeypatch.setattr(ev, "evaluate_model", lambda *a, **k: calls.append(1))
    with pytest.raises(CheckpointError, match="bad.pt"):
        run(EvaluateConfig(checkpoints=(str(tiny_checkpoint), str(tmp_path / "bad.pt")), shards=str(tiny_shards),
                           progress=False))
    assert calls == []
