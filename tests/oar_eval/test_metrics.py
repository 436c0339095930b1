"""Metrics of docs/metrics.md: hand-computed tiny cases (arithmetic in comments), invariances and a
brute-force reference that materialises every triplet on items with few classes."""
import numpy as np
import pytest

from oar_data.vocab import bundled_vocabulary
from oar_eval import metrics as M
from oar_eval.ranking import count_products_above

NAN = float("nan")


def make_item(obj_probs, gt_obj, edges, rel_probs, gt_sets):
    """gt_sets: per edge the set of GT predicate columns (empty = none)."""
    rel_probs = np.asarray(rel_probs, dtype=np.float64)
    gt_rel = np.zeros(rel_probs.shape, dtype=np.int64)
    for e, gs in enumerate(gt_sets):
        gt_rel[e, list(gs)] = 1
    return dict(obj_probs=np.asarray(obj_probs, dtype=np.float64), gt_obj=np.asarray(gt_obj),
                edges=np.asarray(edges, dtype=np.int64).reshape(-1, 2), rel_probs=rel_probs, gt_rel=gt_rel)


def predcls_item(rel_probs, gt_sets):
    """PredCls ignores objects: two objects, every edge (0, 1)."""
    return make_item(np.full((2, 2), 0.5), [0, 1], [(0, 1)] * len(rel_probs), rel_probs, gt_sets)


def assert_same(got, want):
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float), atol=1e-9)


# ---------------------------------------------------------------- scene level, hand-computed


def test_pair_is_the_unit_and_none_edges_only_take_pool_slots():
    # e0 G={0,1} best r0 (.9) correct; e1 G={2} best r0 (.3) wrong; e2 none, best r0 (.95).
    # pool: e2 .95, e0 .9, e1 .3 -> K=1: 0/2; K=2: e0 hit -> 1/2; K=3: 1/2 (pair unit: not 1/3 triplets).
    # mR: class0 1/1, class1 1/1 (hit pair credits all of G(e0)), class2 0/1 -> (100+100+0)/3.
    it = predcls_item([[0.9, 0.8, 0.1], [0.3, 0.2, 0.1], [0.95, 0.0, 0.0]], [{0, 1}, {2}, set()])
    r = M.scene_recall([it], "predcls", ks=(1, 2, 3))
    assert_same([r["R@1"], r["R@2"], r["R@3"]], [0.0, 50.0, 50.0])
    assert_same([r["mR@1"], r["mR@2"], r["mR@3"]], [0.0, 200 / 3, 200 / 3])
    assert_same(r["per_predicate_R@2"], [100.0, 100.0, 0.0])


def test_recall_is_item_averaged_and_mean_recall_per_class_over_items_where_it_occurs():
    # item A: e0 G={0} hit -> recall 1/1; item B: e0 G={0} hit, e1 G={0} miss, e2 G={1} miss -> 1/3.
    # R = (1 + 1/3)/2 = 66.67 (pooled would be 2/4 = 50).
    # class0: A 1/1, B 1/2 -> 75; class1: B 0/1 -> 0; class2 never -> NaN; mR = (75 + 0)/2 = 37.5.
    a = predcls_item([[0.9, 0.1, 0.1]], [{0}])
    b = predcls_item([[0.8, 0.1, 0.1], [0.1, 0.7, 0.1], [0.6, 0.1, 0.2]], [{0}, {0}, {1}])
    r = M.scene_recall([a, b], "predcls", ks=(5,))
    assert_same(r["R@5"], 200 / 3)
    assert_same(r["mR@5"], 37.5)
    assert_same(r["per_predicate_R@5"], [75.0, 0.0, NAN])


def test_items_without_gt_pairs_are_skipped():
    # item A: 1/1; item B: only none edges -> skipped, R = 100 (not 50).
    a = predcls_item([[0.9, 0.1]], [{0}])
    b = predcls_item([[0.9, 0.1]], [set()])
    assert_same(M.scene_recall([a, b], "predcls", ks=(1,))["R@1"], 100.0)


def test_predcls_without_graph_constraint():
    # e0 G={1} [.9, .8]; e1 G={0} [.7, .1].
    # topk_each=1: pool e0:r0 .9 (wrong), e1:r0 .7 (hit, pos 1) -> K=1 0, K=2 1/2, K=3 1/2.
    # topk_each=2: pool e0:r0 .9, e0:r1 .8 (hit pos 1), e1:r0 .7 (hit pos 2), e1:r1 -> K=1 0, K=2 1/2, K=3 2/2.
    it = predcls_item([[0.9, 0.8], [0.7, 0.1]], [{1}, {0}])
    for each, want in ((1, [0.0, 50.0, 50.0]), (2, [0.0, 50.0, 100.0]), (None, [0.0, 50.0, 100.0])):
        r = M.scene_recall([it], "predcls", ks=(1, 2, 3), topk_each=each)
        assert_same([r["R@1"], r["R@2"], r["R@3"]], want)


def test_sgcls_needs_both_object_classes_and_is_below_predcls():
    # obj0 [.7,.2,.1] gt 0 (argmax right), obj1 [.5,.4,.1] gt 1 (argmax 0, wrong).
    # e0 (0,1) G={0} best (0,0,r0) -> b wrong; e1 (1,0) G={1} best (0,0,r1) -> a wrong: SGCls 0.
    # PredCls: e0 r0 in G, e1 r1 in G -> 100.
    it = make_item([[0.7, 0.2, 0.1], [0.5, 0.4, 0.1]], [0, 1], [(0, 1), (1, 0)], [[0.9, 0.1], [0.2, 0.6]], [{0}, {1}])
    assert_same(M.scene_recall([it], "sgcls", ks=(2,))["R@2"], 0.0)
    assert_same(M.scene_recall([it], "predcls", ks=(2,))["R@2"], 100.0)


def test_sgcls_without_graph_constraint():
    # obj0 [.6,.4] gt 1, obj1 [.8,.2] gt 0, one predicate p=.5, e (0,1) G={0}.
    # triplets: (0,0) .24, (1,0) .16 correct, (0,1) .06, (1,1) .04.
    # topk_each=1 keeps only (0,0): 0 at K=1,2; all candidates: correct at pos 1 -> K=1 0, K=2 100.
    it = make_item([[0.6, 0.4], [0.8, 0.2]], [1, 0], [(0, 1)], [[0.5]], [{0}])
    r1 = M.scene_recall([it], "sgcls", ks=(1, 2), topk_each=1)
    rall = M.scene_recall([it], "sgcls", ks=(1, 2), topk_each=None)
    assert_same([r1["R@1"], r1["R@2"], rall["R@1"], rall["R@2"]], [0.0, 0.0, 0.0, 100.0])


# ---------------------------------------------------------------- per-edge family, hand-computed


def test_object_rank_counts_strictly_higher_and_pools_over_items():
    # o0 gt 2 [.3,.3,.3,.1]: ties -> rank 1; o1 gt 3 [.4,.3,.2,.1] -> rank 4; o2 gt 0 [.25,.5,.25,0] -> rank 2.
    # pooled over 3 objects: R@1 1/3, R@2 2/3, R@4 3/3 (item-averaged R@1 would be (1 + 0)/2 = 50).
    a = make_item([[0.3, 0.3, 0.3, 0.1]], [2], np.zeros((0, 2)), np.zeros((0, 1)), [])
    b = make_item([[0.4, 0.3, 0.2, 0.1], [0.25, 0.5, 0.25, 0.0]], [3, 0], np.zeros((0, 2)), np.zeros((0, 1)), [])
    r = M.object_recall([a, b], ks=(1, 2, 4))
    assert_same([r["R@1"], r["R@2"], r["R@4"]], [100 / 3, 200 / 3, 100.0])


def test_predicate_ranks_none_rule_and_sort_and_subtract():
    # eA G={0,2} [.9,.95,.6,.7]: rank0 = 1+1 = 2, rank2 = 1+3 = 4 -> sorted [2,4] - [0,1] = [2,3].
    # eB none [.6,.5,.2,.1]: 1 + #(p >= .5) = 3.   eC none [.4,.3,.1,.49]: 1.
    # eD G={3} [.2,.2,.2,.2]: no strictly higher -> 1.   entries [2,3,3,1,1]: R@1 2/5, R@2 3/5, R@3 5/5.
    it = predcls_item([[0.9, 0.95, 0.6, 0.7], [0.6, 0.5, 0.2, 0.1], [0.4, 0.3, 0.1, 0.49], [0.2] * 4],
                      [{0, 2}, set(), set(), {3}])
    r = M.predicate_recall([it], ks=(1, 2, 3))
    assert_same([r["R@1"], r["R@2"], r["R@3"]], [40.0, 60.0, 100.0])
    # rank_cap=3 (reference topk=2): eA [min(2,3), min(4,3)] = [2,3] - [0,1] = [2,2] -> R@2 4/5.
    assert_same(M.predicate_recall([it], ks=(2,), rank_cap=3)["R@2"], 80.0)


def triplet_case():
    # item A: obj0 [.6,.4] gt 0, obj1 [.3,.7] gt 1, predicates r0, r1.
    #   e (0,1) G={0,1}, p_r [.5,.9]: confidences .378 (0,1,1), .252 (1,1,1), .21 (0,1,0), .162, .14, .108, ...
    #   GT (0,1,0) .21 -> 1 + 2 = 3; (0,1,1) .378 -> 1; sorted [1,3] - [0,1] = [1,2].
    #   e (1,0) none, p_r [.9,.8]: max .7*.6*.9 = .378 < .5 -> 1.
    # item B: objX [.9,.1], objY [.95,.05]; e (0,1) none, p_r [.8,.7]: .684, .5985 >= .5, next .0765 -> 3.
    a = make_item([[0.6, 0.4], [0.3, 0.7]], [0, 1], [(0, 1), (1, 0)], [[0.5, 0.9], [0.9, 0.8]], [{0, 1}, set()])
    b = make_item([[0.9, 0.1], [0.95, 0.05]], [0, 0], [(0, 1)], [[0.8, 0.7]], [set()])
    return [a, b]


def test_triplet_ranks_sort_and_subtract_and_none_rule():
    # entries [1, 2, 1, 3]: R@1 2/4, R@2 3/4, R@3 4/4.
    r = M.triplet_recall(triplet_case(), ks=(1, 2, 3))
    assert_same([r["R@1"], r["R@2"], r["R@3"]], [50.0, 75.0, 100.0])


def test_triplet_rank_cap_is_applied_before_subtracting():
    # rank_cap=2: GT [min(1,2), min(3,2)] = [1,2] - [0,1] = [1,1]; none edges min(1,2)=1, min(3,2)=2.
    # entries [1,1,1,2]: R@1 3/4.
    assert_same(M.triplet_recall(triplet_case(), ks=(1,), rank_cap=2)["R@1"], 75.0)


# ---------------------------------------------------------------- invariances


def random_items(rng, n_items, n_cls=6, n_pred=4, n_obj=4, gt_rate=0.3):
    items = []
    for _ in range(n_items):
        k = int(rng.integers(2, n_obj + 1))
        edges = np.array([(i, j) for i in range(k) for j in range(k) if i != j])
        gt_obj = rng.integers(0, n_cls, k)
        logits = rng.normal(size=(k, n_cls))
        logits[np.arange(k), gt_obj] += rng.normal(1.0, 1.0, k)
        po = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
        gt_rel = (rng.random((len(edges), n_pred)) < gt_rate).astype(np.int64)
        rp = 1 / (1 + np.exp(-(rng.normal(-1.0, 1.5, gt_rel.shape) + 2 * gt_rel)))
        items.append(dict(obj_probs=po, gt_obj=gt_obj, edges=edges, rel_probs=rp, gt_rel=gt_rel))
    return items


def flat(d):
    """evaluate_all / scene dict -> sorted list of (key, value) with per-predicate lists expanded."""
    out = []
    for key, v in sorted(d.items()):
        if isinstance(v, dict):
            out += [(f"{key}/{k}", x) for k, x in flat(v)]
        elif isinstance(v, list):
            out += [(f"{key}/{i}", x) for i, x in enumerate(v)]
        else:
            out.append((key, v))
    return out


def test_metrics_unchanged_when_edges_are_shuffled():
    rng = np.random.default_rng(0)
    items = random_items(rng, 12)
    shuffled = []
    for it in items:
        p = rng.permutation(len(it["edges"]))
        shuffled.append({**it, "edges": it["edges"][p], "rel_probs": it["rel_probs"][p], "gt_rel": it["gt_rel"][p]})
    got, want = flat(M.evaluate_all(shuffled)), flat(M.evaluate_all(items))
    assert [k for k, _ in got] == [k for k, _ in want]
    assert_same([v for _, v in got], [v for _, v in want])


def test_perfect_predictions_give_100_everywhere():
    rng = np.random.default_rng(1)
    items = []
    for _ in range(5):  # 9 objects, 72 edges, at most 20 GT pairs so every pair fits in the top 20
        gt_obj = rng.integers(0, 160, 9)
        po = np.full((9, 160), 0.001 / 159)
        po[np.arange(9), gt_obj] = 0.999
        edges = np.array([(i, j) for i in range(9) for j in range(9) if i != j])
        gt_rel = np.zeros((72, 26), dtype=np.int64)
        for e in rng.choice(72, 20, replace=False):
            gt_rel[e, rng.choice(26, int(rng.integers(1, 4)), replace=False)] = 1
        rp = np.where(gt_rel == 1, 0.99, 0.01)
        items.append(dict(obj_probs=po, gt_obj=gt_obj, edges=edges, rel_probs=rp, gt_rel=gt_rel))
    for key, value in flat(M.evaluate_all(items)):
        assert np.isnan(value) or value == pytest.approx(100.0), key
    r = M.evaluate_all(items)["predcls"]
    assert M.mean_recall_over(r["per_predicate_R@50"], bundled_vocabulary().dep_columns) == pytest.approx(100.0)


def test_sgcls_not_above_predcls_with_imperfect_objects():
    # Every item has <= 12 edges, so every K >= 20 keeps all graph-constrained candidates and an SGCls hit
    # (right predicate and both classes) is always a PredCls hit.
    rng = np.random.default_rng(2)
    items = random_items(rng, 30, n_cls=8)
    r = M.evaluate_all(items)
    for key in ("R@20", "R@50", "R@100", "mR@20", "mR@50", "mR@100"):
        assert r["sgcls"][key] <= r["predcls"][key]
    assert r["sgcls"]["R@20"] < r["predcls"]["R@20"]


# ---------------------------------------------------------------- brute-force reference


def all_triplets(it, e):
    s, o = it["edges"][e]
    po, rp = it["obj_probs"], it["rel_probs"][e]
    return (po[s][:, None] * po[o][None, :])[:, :, None] * rp[None, None, :]  # same product order as fast code


def brute_scene(items, mode, ks, topk_each):
    """Reference loop: per-edge top-k, pool, first max(ks), each pair counted once, credits all of G(e)."""
    n_pred = items[0]["rel_probs"].shape[1]
    recalls, per_class = {k: [] for k in ks}, {k: [[] for _ in range(n_pred)] for k in ks}
    for it in items:
        pool = []
        for e in range(len(it["edges"])):
            conf = all_triplets(it, e) if mode == "sgcls" else it["rel_probs"][e]
            flat_conf = conf.reshape(-1)
            for idx in np.argsort(-flat_conf, kind="stable")[: topk_each or len(flat_conf)]:
                pool.append((flat_conf[idx], e, np.unravel_index(idx, conf.shape)))
        pool = sorted(pool, key=lambda c: -c[0])[: max(ks)]
        gts = [set(np.flatnonzero(g)) for g in it["gt_rel"]]
        for k in ks:
            hit = set()
            for _, e, idx in pool[:k]:
                s, o = it["edges"][e]
                ok = idx[-1] in gts[e]
                if mode == "sgcls":
                    ok = ok and idx[0] == it["gt_obj"][s] and idx[1] == it["gt_obj"][o]
                if ok:
                    hit.add(e)
            n_pairs = sum(1 for g in gts if g)
            if n_pairs:
                recalls[k].append(len(hit) / n_pairs)
            for c in range(n_pred):
                with_c = [e for e, g in enumerate(gts) if c in g]
                if with_c:
                    per_class[k][c].append(sum(e in hit for e in with_c) / len(with_c))
    out = {}
    for k in ks:
        per = [np.mean(v) * 100 if v else NAN for v in per_class[k]]
        out[f"R@{k}"], out[f"mR@{k}"] = np.mean(recalls[k]) * 100, np.nanmean(per)
        out[f"per_predicate_R@{k}"] = per
    return out


def brute_triplet_ranks(items, cap, threshold=0.5):
    """Reference procedure: sorted confidences cut at cap - 1; GT rank = first equal index + 1 else cap."""
    ranks = []
    for it in items:
        for e in range(len(it["edges"])):
            top = np.sort(all_triplets(it, e).reshape(-1))[::-1][: cap - 1]
            s, o = it["edges"][e]
            gs = np.flatnonzero(it["gt_rel"][e])
            if len(gs) == 0:
                below = np.flatnonzero(top < threshold)
                ranks.append(below[0] + 1 if len(below) else cap)
                continue
            edge = []
            for g in gs:
                eq = np.flatnonzero(top == all_triplets(it, e)[it["gt_obj"][s], it["gt_obj"][o], g])
                edge.append(eq[0] + 1 if len(eq) else cap)
            ranks += [r - j for j, r in enumerate(sorted(edge))]
    return np.array(ranks)


@pytest.mark.parametrize("mode", ["sgcls", "predcls"])
@pytest.mark.parametrize("topk_each", [1, 2, 7, None])
def test_scene_recall_matches_brute_force(mode, topk_each):
    items = random_items(np.random.default_rng(3), 8, n_cls=5, n_pred=3, n_obj=4, gt_rate=0.4)
    ks = (1, 4, 9)
    got, want = M.scene_recall(items, mode, ks, topk_each), brute_scene(items, mode, ks, topk_each)
    assert [k for k, _ in flat(got)] == [k for k, _ in flat(want)]
    assert_same([v for _, v in flat(got)], [v for _, v in flat(want)])


@pytest.mark.parametrize("cap", [2, 5, 13, 102])
def test_triplet_ranks_match_brute_force(cap):
    rng = np.random.default_rng(4)
    items = random_items(rng, 10, n_cls=5, n_pred=3, gt_rate=0.4)
    items[0]["obj_probs"][:] = np.eye(5)[items[0]["gt_obj"]] * 0.9 + 0.02  # confident: none edges score >= .5
    items[0]["rel_probs"][:] = 0.95
    want = brute_triplet_ranks(items, cap)
    for ks in ((1, 2), (3, 50, 100)):
        assert_same(list(M.triplet_recall(items, ks, rank_cap=cap).values()),
                    [(want <= k).mean() * 100 for k in ks])


def test_product_counting_with_ties_matches_brute_force():
    rng = np.random.default_rng(5)
    levels = np.array([0.0, 0.1, 0.2, 0.5, 1.0])  # few distinct values: many exact ties
    f = [-np.sort(-rng.choice(levels, (30, d)), axis=1) for d in (7, 6, 4)]
    rows = [rng.integers(0, 30, 200) for _ in range(3)]
    t = rng.choice(levels, 200) * rng.choice(levels, 200) * rng.choice(levels, 200)
    full = (f[0][rows[0]][:, :, None, None] * f[1][rows[1]][:, None, :, None]) * f[2][rows[2]][:, None, None, :]
    for n in (1, 3, 10, 40, 200):
        for strict in (True, False):
            brute = (full > t[:, None, None, None] if strict else full >= t[:, None, None, None]).sum((1, 2, 3))
            got = count_products_above(f, rows, t, n, strict)
            assert_same(np.minimum(got, n + 1), np.minimum(brute, n + 1))


# ---------------------------------------------------------------- API


def test_mean_recall_over_skips_nan_columns():
    # columns 0..2 of [10, NaN, 30, 50]: (10 + 30)/2 = 20; only NaN columns -> NaN.
    assert M.mean_recall_over([10.0, NAN, 30.0, 50.0], [0, 1, 2]) == 20.0
    assert np.isnan(M.mean_recall_over([10.0, NAN], [1]))


def test_evaluate_all_matches_the_individual_functions():
    items = random_items(np.random.default_rng(6), 6)
    r = M.evaluate_all(items)
    got, want = flat(r["sgcls"]), flat(M.scene_recall(items, "sgcls"))
    assert [k for k, _ in got] == [k for k, _ in want]
    assert_same([v for _, v in got], [v for _, v in want])
    assert r["object"] == M.object_recall(items) and set(r["object"]) == {"R@1", "R@5"}
    assert r["predicate"] == M.predicate_recall(items) and set(r["predicate"]) == {"R@1", "R@3"}
    assert {k: r["triplet"][k] for k in ("R@50", "R@100")} == M.triplet_recall(items)
    assert r["triplet"]["mR@50"] == M.triplet_mean_recall(items)["mR@50"] and set(r["triplet"]) == {"R@50", "R@100",
                                                                                                     "mR@50"}
    assert set(r["predcls"]) == {f"{p}@{k}" for p in ("R", "mR", "per_predicate_R") for k in (20, 50, 100)}


def test_bad_item_is_named():
    items = random_items(np.random.default_rng(7), 3)
    items[1] = {**items[1], "edges": items[1]["edges"][:, :1]}
    with pytest.raises(ValueError, match=r"items\[1\]\['edges'\]"):
        M.evaluate_all(items)
    with pytest.raises(ValueError, match="mode"):
        M.scene_recall(items[:1], "sgdet")


def test_logits_refused_with_their_range():
    items = random_items(np.random.default_rng(7), 3)
    items[2] = {**items[2], "rel_probs": np.log(items[2]["rel_probs"] + 1e-9)}  # log-probabilities, all < 0
    with pytest.raises(ValueError, match=r"items\[2\]\['rel_probs'\]: expected probabilities in \[0, 1\]"):
        M.evaluate_all(items)
    items = random_items(np.random.default_rng(7), 3)
    items[0] = {**items[0], "obj_probs": items[0]["obj_probs"] + 1.0}  # every value above 1
    with pytest.raises(ValueError, match=r"items\[0\]\['obj_probs'\]"):
        M.evaluate_all(items)


# ---------------------------------------------------------------- triplet mR@k, hand-computed
# Objects are one-hot ([1, 0] = class 0, [0, 1] = class 1), so every triplet but (gt_s, gt_o, r) has confidence 0
# and the raw rank of GT predicate g is 1 + #{r: p_r[r] > p_r[g]}.
ONE_HOT = [[1.0, 0.0], [0.0, 1.0]]


def test_triplet_mean_recall_pools_entries_per_predicate_and_leaves_none_out():
    # item A (4 predicates): e0 (0,1) G={0,2} p [.2,.9,.5,.1]: raw g0 = 3, g2 = 2 -> sorted [2 (g2), 3 (g0)] - [0,1]
    #   = g2: 2, g0: 2.  e1 (1,0) G={1} p [.1,.3,.6,.1]: g1 = 2.  e2 (0,1) G={0} p [.4,.9,.8,.7]: g0 = 4.
    # item B: e0 (0,1) G={0} p [.8,.1,.1,.1]: g0 = 1.  e1 (1,0) none p [.1]*4: no entry in mR.
    # entries: g0 [2, 4, 1], g1 [2], g2 [2], g3 none (never occurs).
    # k=1: g0 1/3 -> 33.33, g1 0, g2 0 -> mR 11.11 (an item average would give g0 (0/2 + 1/1)/2 = 50).
    # k=2: g0 2/3, g1 1/1, g2 1/1 -> (66.67 + 100 + 100)/3 = 88.89.  k=4: 100.
    a = make_item(ONE_HOT, [0, 1], [(0, 1), (1, 0), (0, 1)],
                  [[0.2, 0.9, 0.5, 0.1], [0.1, 0.3, 0.6, 0.1], [0.4, 0.9, 0.8, 0.7]], [{0, 2}, {1}, {0}])
    b = make_item(ONE_HOT, [0, 1], [(0, 1), (1, 0)], [[0.8, 0.1, 0.1, 0.1], [0.1] * 4], [{0}, set()])
    r = M.triplet_mean_recall([a, b], ks=(1, 2, 4))
    assert_same([r["mR@1"], r["mR@2"], r["mR@4"]], [100 / 9, 800 / 9, 100.0])
    assert_same(r["per_predicate_R@1"], [100 / 3, 0.0, 0.0, NAN])
    assert_same(r["per_predicate_R@2"], [200 / 3, 100.0, 100.0, NAN])
    # Triplet R@k pools the same entries plus the none one (rank 1): [2, 2, 2, 4, 1, 1] -> R@1 2/6, R@2 5/6.
    assert_same([M.triplet_recall([a, b], ks=(1, 2))[k] for k in ("R@1", "R@2")], [100 / 3, 500 / 6])


def test_triplet_mean_recall_credits_each_adjusted_rank_to_its_own_predicate():
    # e (0,1) G={0,2} p [.1,.9,.95,.5]: raw g2 = 1 + 1 = 2, g0 = 1 + 3 = 4 -> sorted [2 (g2), 4 (g0)] - [0,1]
    #   = g2: 2, g0: 3.  At k=2: g2 hit, g0 miss -> per-predicate [0, NaN, 100], mR 50.
    # (Pairing the sorted ranks with the columns in index order instead would give g0: 2, g2: 3 -> [100, NaN, 0].)
    it = make_item(ONE_HOT, [0, 1], [(0, 1)], [[0.1, 0.9, 0.95, 0.5]], [{0, 2}])
    r = M.triplet_mean_recall([it], ks=(2, 3))
    assert_same(r["per_predicate_R@2"], [0.0, NAN, 100.0, NAN])
    assert_same([r["mR@2"], r["mR@3"]], [50.0, 100.0])


def test_triplet_mean_recall_uses_the_rank_cap_and_is_nan_without_gt_triplets():
    # 3 classes, objects [.5,.3,.2] x [.5,.3,.2], one predicate p = .9: the GT triplet (2, 2, 0) has .036, below
    # 8 other triplets -> raw rank 9; cap 5 -> 5: a hit at k=5 (mR 100) though it is 9th, missed at k=4.
    objs = [[0.5, 0.3, 0.2], [0.5, 0.3, 0.2]]
    it = make_item(objs, [2, 2], [(0, 1)], [[0.9]], [{0}])
    assert_same(M.triplet_mean_recall([it], ks=(4, 5), rank_cap=5)["mR@5"], 100.0)
    assert_same(M.triplet_mean_recall([it], ks=(4, 5), rank_cap=5)["mR@4"], 0.0)
    assert_same(M.triplet_mean_recall([it], ks=(9, 8))["mR@8"], 0.0)
    none_only = make_item(ONE_HOT, [0, 1], [(0, 1)], [[0.1, 0.2]], [set()])
    r = M.triplet_mean_recall([none_only])
    assert np.isnan(r["mR@50"]) and all(np.isnan(v) for v in r["per_predicate_R@50"])


def test_triplet_mean_recall_matches_a_per_entry_brute_force():
    # Every triplet materialised: raw rank 1 + #strictly higher (capped at 102), sorted and subtracted per edge
    # with the column carried along, then the share within 50 per column, averaged over the columns present.
    items = random_items(np.random.default_rng(11), 10, n_cls=5, n_pred=4, gt_rate=0.4)
    per = {c: [] for c in range(4)}
    for it in items:
        po, rp, gt = it["obj_probs"], it["rel_probs"], it["gt_rel"]
        for e, (s, o) in enumerate(it["edges"]):
            conf = (po[s][:, None, None] * po[o][None, :, None] * rp[e][None, None, :]).ravel()
            raw = sorted((min(1 + int((conf > po[s, it["gt_obj"][s]] * po[o, it["gt_obj"][o]] * rp[e, g]).sum()), 102),
                          g) for g in np.flatnonzero(gt[e]))
            for j, (rank, g) in enumerate(raw):
                per[g].append(rank - j)
    shares = [np.mean(np.array(v) <= 3) * 100 for v in per.values() if v]
    assert_same(M.triplet_mean_recall(items, ks=(3,))["mR@3"], np.mean(shares))


def test_per_item_sum_counts_each_items_edges_and_gives_zero_to_empty_items():
    from oar_eval.scene import _per_item_sum

    values = np.array([[1, 0], [1, 1], [0, 1], [1, 1], [0, 0]], dtype=bool)
    offsets = np.array([0, 0, 2, 2, 5, 5])  # items: empty, 2 edges, empty, 3 edges, empty
    got = _per_item_sum(values, offsets)
    assert got.dtype == np.float64
    assert got.tolist() == [[0, 0], [2, 1], [0, 0], [1, 2], [0, 0]]
    assert _per_item_sum(np.zeros((0, 3), bool), np.array([0, 0])).tolist() == [[0, 0, 0]]
    assert _per_item_sum(np.array([True, False, True]), np.array([0, 3])).tolist() == [2.0]
    with pytest.raises(ValueError, match="bool values"):
        _per_item_sum(np.array([0.5, 0.7]), np.array([0, 2]))
    with pytest.raises(ValueError, match="offsets ending at 1"):
        _per_item_sum(values, np.array([0, 1]))
