import shutil

import numpy as np
import pytest

import pipelines.preprocess as pp
from oar_data.descriptors import pair_descriptors
from oar_data.frames import CARDINAL, DIRECTIONS, sign_agrees
from oar_data.registry import AUGMENTS
from oar_data.stream import (
    AUGMENT_FRAMES,
    ShardSet,
    StreamConfig,
    SubgraphStream,
    augment_frame,
    augment_views,
    collate,
    epoch_order,
    frame_for,
)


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


def test_items_equal_item_by_item_in_every_frame(shards):
    # items() computes the descriptors of a non-cardinal frame for all sub-graphs in one call: the same bits.
    s = ShardSet(shards, "validation")
    indices = [1, 0, 1]  # out of order and repeated: the offsets of each call's own concatenation
    for t in (0, 90, 30, 45, 300):
        batch, single = s.items(indices, t), [s.item(i, t) for i in indices]
        assert len(batch) == len(single) == 3 and len(s) == 2
        for a, b in zip(batch, single):
            assert list(a) == list(b)
            for key in ("points", "edges", "d_ind", "d_dep", "d_uni", "rel_labels", "obj_labels"):
                assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), (t, key)
    assert s.items([], 30) == []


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


def test_stream_batches_and_all_frames_augmentation(shards):
    cfg = StreamConfig(root=str(shards), split="validation", batch_size=1, seed=0, frame="random")
    assert len(list(SubgraphStream(cfg))) == len(SubgraphStream(cfg)) == 2
    every = StreamConfig(root=str(shards), split="validation", batch_size=1, seed=0, frame="all")
    st = SubgraphStream(every)
    seen = [frame_for(every, 0, e) for e in epoch_order(st.set, every, 0)]
    assert len(st) == 8 and sorted(seen) == [(i, t) for i in (0, 1) for t in (0, 90, 180, 270)]
    assert seen != sorted(seen)  # shuffled, not frame after frame
    batches = list(st)
    first_item, first_theta = seen[0]
    expected = collate([st.set.item(first_item, first_theta)])
    assert all(np.array_equal(batches[0][k].numpy(), expected[k].numpy()) for k in expected)
    with pytest.raises(ValueError, match="frame"):
        SubgraphStream(StreamConfig(root=str(shards), frame="every"))


def test_every_augment_names_a_stream_frame_option():
    assert tuple(AUGMENT_FRAMES) == AUGMENTS  # a name added to the registry needs its frame option here
    assert [augment_frame(a) for a in AUGMENTS] == [0, "random", "all", "yaw"]
    assert [augment_views(a) for a in AUGMENTS] == [1, 1, 4, 1]
    with pytest.raises(ValueError, match="augment = 'spin'; expected one of"):
        augment_frame("spin")


def test_collate_makes_global_edges(shards):
    s = ShardSet(shards, "validation")
    b = collate([s.item(0), s.item(1)])
    assert b["points"].shape == (7, 128, 3) and b["edge_index"].shape == (2, 18)
    assert b["edge_index"][:, 12:].min() >= 4 and b["obj_batch"].tolist() == [0] * 4 + [1] * 3
    assert b["rel_labels"].shape == (18, 26) and b["d_dep"].shape == (18, 7)


def _edit_manifest(root, edit) -> None:
    import json

    m = json.loads((root / "manifest.json").read_text())
    edit(m)
    (root / "manifest.json").write_text(json.dumps(m))


def test_missing_split_chunk_of_one_shard_detected(tiny_dataset, tmp_path):
    import shutil

    from oar_data.errors import ShardError

    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(out), shard_size_mb=1e-6, progress=False))
    assert len(ShardSet(out, "validation")) == 2  # shard 1 holds the 2 validation sub-graphs
    shutil.rmtree(out / "shard-00001.zarr" / "sg_split" / "c")  # zarr reads a missing chunk as 0 = train
    with pytest.raises(ShardError, match=r"sh/shard-00001\.zarr: sg_split: 2 sub-graphs, "
                                         r"\{'train': 2, 'validation': 0\}: expected 2 sub-graphs, "
                                         r"\{'train': 0, 'validation': 2\} as manifest\.json records"):
        ShardSet(out, "validation")
    assert len(ShardSet(out, "train")) == 1  # the train sub-graph is in shard 0, which is intact


def test_damaged_zarr_metadata_named_when_the_set_opens(shards):
    from oar_data.errors import ShardError

    (shards / "shard-00000.zarr" / "sg_split" / "zarr.json").write_text("{")
    with pytest.raises(ShardError, match=r"sh/shard-00000\.zarr: unreadable \(.*\): expected a readable zarr v3"):
        ShardSet(shards, "validation")


def test_arrays_checked_against_the_manifest_without_checksum(shards):
    from oar_data.errors import ShardError

    _edit_manifest(shards, lambda m: m["shards"][0].update(K=12))
    s = ShardSet(shards, "validation", verify=False)
    with pytest.raises(ShardError, match=r"sh/shard-00000\.zarr: obj_class int16 \(11,\): expected int16 \(12,\)"):
        s.item(0)


def test_scan_index_beyond_the_manifest_scans_refused(shards):
    from oar_data.errors import ShardError

    shutil.rmtree(shards / "records")  # with them, the list is checked against its record first
    _edit_manifest(shards, lambda m: m["shards"][0].update(scans=m["shards"][0]["scans"][:1]))
    with pytest.raises(ShardError, match=r"sh/shard-00000\.zarr: sg_scan from 0 to 1: expected indices into the 1 "
                                         r"scans manifest\.json lists"):
        ShardSet(shards, "validation", verify=False).item(0)
