import numpy as np
import pytest

import pipelines.preprocess as pp
from oar_data.descriptors import pair_descriptors
from oar_data.frames import CARDINAL, DIRECTIONS, sign_agrees
from oar_data.stream import ShardSet, StreamConfig, SubgraphStream, collate, epoch_order


@pytest.fixture
def shards(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    pp.run(pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "sh"), progress=False))
    return tmp_path / "sh"


def test_round_trip_matches_writer_inputs(shards):
    v = ShardSet(shards, "validation")
    assert len(v) == 2 and len(ShardSet(shards, "train")) == 1
    it = v.item(1, 0)
    assert it["sg_number"] == 2 and len(it["obj_labels"]) == 3 and it["edges"].shape == (6, 2)
    d = pair_descriptors(it["points"], it["edges"])
    for k in ("d_ind", "d_dep", "d_uni"):
        assert np.array_equal(d[k], it[k])


def test_stored_frames_equal_recomputed_rotated_scene(shards):
    s = ShardSet(shards, "train")
    for t in CARDINAL:
        it = s.item(0, t)
        d = pair_descriptors(it["points"], it["edges"])
        assert np.array_equal(d["d_dep"], it["d_dep"]) and np.array_equal(d["d_ind"], it["d_ind"])


def test_labels_at_theta_agree_with_geometry_in_that_frame(shards):
    s = ShardSet(shards, "train")
    pred = s.predicates
    for t in CARDINAL:
        it = s.item(0, t)
        mu = it["points"].mean(1)
        delta = mu[it["edges"][:, 0], :2] - mu[it["edges"][:, 1], :2]
        n = 0
        for name in DIRECTIONS:
            rows = it["rel_labels"][:, pred.index(name)] > 0
            assert sign_agrees(name, delta[rows]).all()
            n += rows.sum()
        assert n == 6


def test_rank_partition_equal_and_covering(shards):
    base = StreamConfig(root=str(shards), split="validation", batch_size=1, seed=3)
    s = ShardSet(shards, "validation")
    parts = [epoch_order(s, StreamConfig(**{**base.__dict__, "rank": r, "world_size": 3}), 0) for r in range(3)]
    assert [len(p) for p in parts] == [1, 1, 1] and {i for p in parts for i in p} == {0, 1}
    assert epoch_order(s, base, 0) == epoch_order(s, base, 0)


def test_more_ranks_than_twice_the_items_still_equal(shards):
    base = StreamConfig(root=str(shards), split="validation", batch_size=1, seed=3)
    s = ShardSet(shards, "validation")  # 2 items over 5 ranks: the order repeats, as DistributedSampler's does
    parts = [epoch_order(s, StreamConfig(**{**base.__dict__, "rank": r, "world_size": 5}), 0) for r in range(5)]
    assert [len(p) for p in parts] == [1] * 5 and {i for p in parts for i in p} == {0, 1}


def test_stream_resume_mid_epoch_and_batches(shards):
    cfg = StreamConfig(root=str(shards), split="validation", batch_size=1, seed=0, frame="random")
    full = list(SubgraphStream(cfg))
    st = SubgraphStream(cfg)
    st.set_epoch(0, start_batch=1)
    rest = list(st)
    assert len(full) == 2 and len(rest) == 1
    assert all(np.array_equal(rest[0][k].numpy(), full[1][k].numpy()) for k in full[1])


def test_collate_makes_global_edges(shards):
    s = ShardSet(shards, "validation")
    b = collate([s.item(0), s.item(1)])
    assert b["points"].shape == (7, 128, 3) and b["edge_index"].shape == (2, 18)
    assert b["edge_index"][:, 12:].min() >= 4 and b["obj_batch"].tolist() == [0] * 4 + [1] * 3
    assert b["rel_labels"].shape == (18, 26) and b["d_dep"].shape == (18, 7)
