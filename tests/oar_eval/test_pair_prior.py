"""The class-pair prior: hand-counted probabilities on two sub-graphs, the same counts from relationships rows, and
its directional columns re-indexed by Π_θ in turned frames."""
import numpy as np
import pytest

from oar_data.descriptors import all_pairs
from oar_data.frames import CARDINAL, permute_labels
from oar_data.types import DIRECTIONAL, SubGraph
from oar_data.vocab import bundled_vocabulary
from oar_eval.metrics import scene_recall
from oar_eval.pair_prior import PairPrior, fit, prior_item, relationships_arrays


def two_subgraphs():
    """Classes 0, 1, 2 and predicates 0, 1. A: objects (0, 1), pair 0->1 has predicate 0. B: objects (0, 1, 1),
    pair 0->1 has both predicates, 1->0 has predicate 1; every other ordered pair is none."""
    a = (np.array([0, 1]), all_pairs(2), np.array([[1, 0], [0, 0]]))
    b_labels = np.zeros((6, 2), np.int64)  # all_pairs(3): (0,1) (0,2) (1,0) (1,2) (2,0) (2,1)
    b_labels[0] = [1, 1]
    b_labels[2] = [0, 1]
    return [a, (np.array([0, 1, 1]), all_pairs(3), b_labels)]


def test_the_prior_is_the_smoothed_count_of_every_ordered_pair():
    prior = fit(two_subgraphs(), n_classes=3, n_predicates=2)
    # class pair (0, 1): A's 0->1, B's 0->1 and 0->2 -> n = 3, counts (2, 1); (1, 0): n = 3, counts (0, 1);
    # (1, 1): B's 1->2 and 2->1, n = 2, none. 8 ordered pairs in all, 2 with each predicate: rate (1/4, 1/4).
    assert prior.subgraphs == 2 and prior.n_pairs == 8
    np.testing.assert_array_equal(prior.pairs, [[0, 3, 0], [3, 2, 0], [0, 0, 0]])
    np.testing.assert_array_equal(prior.counts[0, 1], [2, 1])
    np.testing.assert_allclose(prior.rate, [0.25, 0.25], rtol=0, atol=1e-15)
    # p = (count + 2 rate) / (n + 2)
    np.testing.assert_allclose(prior.probs[0, 1], [2.5 / 5, 1.5 / 5], rtol=0, atol=1e-15)
    np.testing.assert_allclose(prior.probs[1, 0], [0.5 / 5, 1.5 / 5], rtol=0, atol=1e-15)
    np.testing.assert_allclose(prior.probs[1, 1], [0.5 / 4, 0.5 / 4], rtol=0, atol=1e-15)
    for s, o in ((0, 0), (2, 1), (2, 2)):  # never seen: the global rate
        np.testing.assert_allclose(prior.probs[s, o], [0.25, 0.25], rtol=0, atol=1e-15)


def test_rows_give_the_counts_preprocess_would_store():
    vocab = bundled_vocabulary()
    c, t = vocab.classes.index("chair"), vocab.classes.index("table")
    standing, close = vocab.relationships.index("standing on"), vocab.relationships.index("close by")
    # A duplicated row and a self row: preprocess's multi-hot sets a label once and leaves self rows out.
    sg1 = SubGraph("s", 0, {7: "chair", 3: "table"}, ((7, 3, standing, "standing on"), (7, 3, standing, "standing on"),
                                                       (7, 7, close, "close by")))
    sg2 = SubGraph("s", 1, {7: "chair", 3: "table", 9: "chair"}, ((7, 3, close, "close by"),
                                                                   (9, 3, standing, "standing on")))
    got = fit(relationships_arrays([sg1, sg2], vocab), vocab.n_classes, vocab.n_predicates)
    assert got.n_pairs == 2 + 6
    assert (got.pairs[c, t], got.pairs[t, c], got.pairs[c, c]) == (3, 3, 2)
    col = {name: vocab.predicates.index(name) for name in ("standing on", "close by")}
    assert (got.counts[c, t, col["standing on"]], got.counts[c, t, col["close by"]]) == (2, 1)
    assert got.counts.sum() == 3  # no row counted twice, the self row not at all


def real_prior() -> tuple[PairPrior, tuple[str, ...]]:
    """A prior over the real vocabulary whose chair->table pairs are mostly `left`, sometimes `front`."""
    vocab = bundled_vocabulary()
    c, t = vocab.classes.index("chair"), vocab.classes.index("table")
    labels = np.zeros((2, vocab.n_predicates), np.int64)
    labels[0, vocab.predicates.index("left")] = 1
    labels[1, vocab.predicates.index("right")] = 1
    subgraphs = [(np.array([c, t]), all_pairs(2), labels)] * 3
    front = labels.copy()
    front[0] = 0
    front[0, vocab.predicates.index("front")] = 1
    return fit([*subgraphs, (np.array([c, t]), all_pairs(2), front)], vocab.n_classes, vocab.n_predicates), \
        vocab.predicates


def test_in_a_turned_frame_the_directional_columns_move_as_the_labels_do():
    prior, preds = real_prior()
    vocab = bundled_vocabulary()
    gt_obj = np.array([vocab.classes.index("chair"), vocab.classes.index("table")])
    gt0 = np.zeros((2, len(preds)), np.int64)
    gt0[0, preds.index("left")] = 1
    item0 = prior_item(prior, {"edges": all_pairs(2), "gt_obj": gt_obj, "gt_rel": gt0}, 0, preds)
    np.testing.assert_array_equal(item0["obj_probs"], np.eye(vocab.n_classes)[gt_obj])  # objects are given
    np.testing.assert_array_equal(item0["rel_probs"], prior.probs[gt_obj[[0, 1]], gt_obj[[1, 0]]])
    for theta in CARDINAL:
        gt = permute_labels(gt0, theta, preds)
        item = prior_item(prior, {"edges": all_pairs(2), "gt_obj": gt_obj, "gt_rel": gt}, theta, preds)
        np.testing.assert_array_equal(item["rel_probs"], permute_labels(item0["rel_probs"], theta, preds))
        assert item["gt_rel"] is gt
        ind = [c for c, name in enumerate(preds) if name not in DIRECTIONAL]
        np.testing.assert_array_equal(item["rel_probs"][:, ind], item0["rel_probs"][:, ind])
        # told the turn, the prior scores as in the reference frame
        assert scene_recall([item], "predcls", (2,))["R@2"] == 100.0
    at90 = prior_item(prior, {"edges": all_pairs(2), "gt_obj": gt_obj, "gt_rel": gt0}, 90, preds)
    # Π_90: left -> front, front -> right
    assert at90["rel_probs"][0, preds.index("front")] == item0["rel_probs"][0, preds.index("left")]
    assert at90["rel_probs"][0, preds.index("right")] == item0["rel_probs"][0, preds.index("front")]


def test_no_pair_to_count_is_refused():
    with pytest.raises(ValueError, match="no ordered pair in 1 sub-graphs"):
        fit([(np.array([0]), np.zeros((0, 2), np.int64), np.zeros((0, 2)))], 2, 2)


def test_log_odds_are_those_of_the_prior_against_the_rate_on_the_given_columns_only():
    from oar_eval.pair_prior import log_odds

    prior = fit(two_subgraphs(), n_classes=3, n_predicates=2)
    table = log_odds(prior, [1])
    assert table.shape == (3, 3, 2) and table.dtype == np.float32
    assert (table[..., 0] == 0).all()  # a column left out (a directional one) is the model's alone
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    np.testing.assert_allclose(table[1, 0, 1], logit(prior.probs[1, 0, 1]) - logit(prior.rate[1]), rtol=1e-6)
    assert table[1, 0, 1] > 0 > table[1, 1, 1]  # (1, 0) has predicate 1 above its rate, (1, 1) never


def test_a_model_at_the_rate_gets_the_prior_and_a_zero_table_leaves_the_model():
    from oar_eval.pair_prior import fused, log_odds

    prior = fit(two_subgraphs(), n_classes=3, n_predicates=2)
    table = log_odds(prior, [0, 1])
    s, o = np.array([0, 1, 1, 2]), np.array([1, 0, 1, 2])
    at_rate = np.tile(prior.rate, (4, 1))
    np.testing.assert_allclose(fused(at_rate, table, s, o), prior.probs[s, o], rtol=1e-6)
    model = np.array([[0.9, 0.1], [0.2, 0.7], [0.5, 0.5], [0.0, 1.0]])
    np.testing.assert_array_equal(fused(model, np.zeros_like(table), s, o), model)  # exactly, 0 and 1 included
    more = fused(model, table, s, o)
    assert np.isfinite(more).all() and ((more[:3] > 0) & (more[:3] < 1)).all()
    np.testing.assert_array_equal(more[3], model[3])  # class pair (2, 2) never seen: its prior is the rate, bias 0
    assert more[1, 1] > model[1, 1] and more[2, 1] < model[2, 1]  # moved towards what the classes say
