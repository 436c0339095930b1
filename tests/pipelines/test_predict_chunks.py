"""Issue 36: `oar predict --context subgraphs` predicts the pairs in no neighbourhood in bounded graphs
(pipelines.predict_scan.predict_uncovered), never all K (K - 1) pairs in one forward; a scan of at most
CONTEXT_OBJECTS objects keeps the whole graph's prediction, bit for bit."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from tiny_dataset import small_model

import pipelines.predict_scan as ps
from oar_data.descriptors import all_pairs
from oar_model.oar import build_model

N_POINTS = 32


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = build_model(small_model(n_points=N_POINTS, fsoe_patches=8, fsoe_k=8))
    return m.eval()


def row_of_objects(k: int, seed: int = 0) -> np.ndarray:
    """(k, N_POINTS, 3) small boxes of points in a row along x, 1.5 m apart: with 9-object neighbourhoods the
    objects far along the row share none, so a scan of more than 9 has pairs in no neighbourhood."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.2, 0.2, size=(k, N_POINTS, 3)) * rng.uniform(0.5, 2.0, size=(k, 1, 3))
    pts[:, :, 0] += 1.5 * np.arange(k)[:, None]
    pts[:, :, 2] += 0.3
    return pts.astype(np.float32)


def spy_forwards(monkeypatch) -> list[int]:
    """The object count of every graph the model is run on, in order."""
    sizes: list[int] = []
    real = ps.forward_items

    def counting(model, items):
        sizes.extend(len(it["points"]) for it in items)
        return real(model, items)

    monkeypatch.setattr(ps, "forward_items", counting)
    return sizes


def test_a_scan_within_the_bound_keeps_the_whole_graph_prediction_exactly(model):
    pts = row_of_objects(14)
    _, rel, edges, covered = ps.predict_subgraphs(model, pts, 30.0)
    _, whole, whole_edges = ps.predict_whole(model, pts, 30.0)
    assert (~covered).sum() > 20 and np.array_equal(edges, whole_edges)
    assert np.array_equal(rel[~covered], whole[~covered])  # the unchunked path's values, not merely close


@pytest.mark.parametrize("k, limit", [(23, 8), (30, 9), (17, 16), (40, 6)])
def test_each_uncovered_pair_is_its_graphs_whole_prediction(model, monkeypatch, k, limit):
    # The chunked path against the unchunked one, graph by graph: every pair in no neighbourhood gets exactly what
    # predict_whole gives for the graph context_graph_of assigns it, and that graph holds both objects.
    monkeypatch.setattr(ps, "CONTEXT_OBJECTS", limit)
    pts = row_of_objects(k, seed=k)
    _, rel, edges, covered = ps.predict_subgraphs(model, pts, 90.0)
    which, graphs = ps.context_graph_of(k, edges, limit)
    checked = 0
    for g, objects in enumerate(graphs):
        rows = np.flatnonzero(~covered & (which == g))
        if not len(rows):
            continue
        _, whole, local = ps.predict_whole(model, pts[objects], 90.0)
        index = {(int(a), int(b)): r for r, (a, b) in enumerate(objects[local])}
        expect = whole[[index[(int(a), int(b))] for a, b in edges[rows]]]
        assert np.array_equal(rel[rows], expect)
        checked += len(rows)
    assert checked == int((~covered).sum()) > 0


def test_no_forward_holds_more_than_the_bound(model, monkeypatch):
    monkeypatch.setattr(ps, "CONTEXT_OBJECTS", 10)
    sizes = spy_forwards(monkeypatch)
    pts = row_of_objects(37)
    _, rel, _, covered = ps.predict_subgraphs(model, pts, 0.0)
    neighbourhood, rest = sizes[:len(ps.neighbourhoods(pts))], sizes[len(ps.neighbourhoods(pts)):]
    assert max(neighbourhood) == ps.SUBGRAPH_SIZE and rest and max(rest) <= 10, sizes
    assert np.isfinite(rel).all() and (rel[~covered] > 0).all()  # every uncovered pair filled (sigmoid > 0)


def test_without_the_bound_the_uncovered_pairs_were_one_forward_of_the_whole_scan(model, monkeypatch):
    # The failure this guards against: at the default bound a 37-object scan is one forward of all 37 objects.
    sizes = spy_forwards(monkeypatch)
    ps.predict_subgraphs(model, row_of_objects(37), 0.0)
    assert sizes[-1] == 37
    sizes.clear()
    monkeypatch.setattr(ps, "CONTEXT_OBJECTS", 12)
    ps.predict_subgraphs(model, row_of_objects(37), 0.0)
    assert max(sizes) <= 12


@pytest.mark.parametrize("k, limit", [(5, 5), (6, 5), (11, 4), (200, 200), (201, 200), (500, 200), (41, 7)])
def test_every_pair_has_one_graph_of_at_most_the_bound_holding_both(k, limit):
    edges = all_pairs(k)
    which, graphs = ps.context_graph_of(k, edges, limit)
    assert len(which) == len(edges) and all(len(g) <= limit for g in graphs)
    assert all(np.array_equal(g, np.sort(g)) and len(set(g.tolist())) == len(g) for g in graphs)
    members = [set(g.tolist()) for g in graphs]
    assert all(int(a) in members[w] and int(b) in members[w] for (a, b), w in zip(edges, which))
    assert sorted(set(which.tolist())) == list(range(len(graphs)))  # no graph that reads no pair
    if k <= limit:
        assert len(graphs) == 1 and graphs[0].tolist() == list(range(k))
    else:  # about twice the whole graph's pairs in all: the price of the bound
        assert sum(len(g) * (len(g) - 1) for g in graphs) <= 2.2 * k * (k - 1) + limit * limit


def test_graphs_with_no_pair_to_fill_are_not_run(model, monkeypatch):
    sizes = spy_forwards(monkeypatch)
    pts = row_of_objects(30)
    edges = all_pairs(30)
    need = np.zeros(len(edges), bool)
    need[np.flatnonzero((edges[:, 0] == 0) & (edges[:, 1] == 29))] = True  # one pair, one graph
    rel = np.zeros((len(edges), ps.N_PREDICATES), np.float32)
    ps.predict_uncovered(model, pts, 0.0, edges, need, rel, limit=10)
    assert sizes == [10] and (rel[need] > 0).all() and not rel[~need].any()


def test_frame_average_over_chunked_graphs_runs_and_stays_finite(model, monkeypatch):
    # The four turns of a frame must read each pair from the same graph: context_graph_of depends on K only.
    monkeypatch.setattr(ps, "CONTEXT_OBJECTS", 8)
    from oar_data.vocab import bundled_vocabulary

    obj, rel, edges, info = ps.predict_frame(model, row_of_objects(20), 30.0, "subgraphs",
                                             frame_average=bundled_vocabulary().predicates)
    assert info["frame_average"] and info["pairs_in_no_subgraph"] > 0
    assert np.isfinite(rel).all() and len(edges) == 20 * 19 and obj.shape[0] == 20


def test_the_pairs_of_the_blocks_are_each_assigned_once():
    # Exhaustive over small cases: the blocks rule gives exactly one graph per ordered pair, both directions alike.
    for k, limit in itertools.product(range(2, 19), range(2, 9)):
        edges = all_pairs(k)
        which, graphs = ps.context_graph_of(k, edges, limit)
        by_pair = dict(zip(map(tuple, edges.tolist()), which.tolist()))
        assert all(by_pair[(a, b)] == by_pair[(b, a)] for a, b in by_pair)
        assert all(len(g) <= limit for g in graphs), (k, limit)
