"""`oar train --augment yaw`: a random multiple of 15° per item and epoch, with the benchmark's rule labels there."""
import json
from collections import Counter

import numpy as np
import pytest
from tiny_dataset import small_model

from oar_data.errors import ShardError
from oar_data.rule_labels import RULE_ANGLES
from oar_data.stream import ShardSet, StreamConfig, SubgraphStream, epoch_order, frame_for
from pipelines.train import TrainConfig, run

SMALL = small_model()


def test_yaw_frames_are_seeded_multiples_of_15_with_rule_labels(rule_benchmark):
    cfg = StreamConfig(str(rule_benchmark[2]), "train", batch_size=4, seed=5, frame="yaw")
    stream = SubgraphStream(cfg)
    angles = Counter()
    for epoch in range(3):
        picks = [frame_for(cfg, epoch, e) for e in epoch_order(stream.set, cfg, epoch)]
        assert picks == [frame_for(cfg, epoch, e) for e in epoch_order(stream.set, cfg, epoch)]  # seeded
        angles.update(theta for _, theta in picks)
    assert set(angles) <= set(RULE_ANGLES) and len(angles) >= 12 and set(angles) - {0, 90, 180, 270}
    plain = ShardSet(rule_benchmark[2], "train")
    batch = next(iter(stream))
    first = [frame_for(cfg, 0, e) for e in stream.batches(0)[0]]
    want = np.concatenate([plain.item(i, theta)["rule_labels"] for i, theta in first])
    np.testing.assert_array_equal(batch["rel_labels"].numpy(), want)


def test_train_with_yaw_augmentation(rule_benchmark, tmp_path):
    res = run(TrainConfig(shards=str(rule_benchmark[2]), out=str(tmp_path / "run"), epochs=1, warmup_epochs=0,
                          augment="yaw", progress=False), SMALL)
    log = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert (tmp_path / "run" / "best.pt").is_file() and any(r["kind"] == "step" for r in log)
    assert np.isfinite([r["loss"] for r in log if r["kind"] == "step"]).all() and res["rank"] == 0


def test_yaw_refused_on_shards_without_rule_labels(tiny_shards, tmp_path):
    with pytest.raises(ShardError, match=r"manifest.json: no rule_labels: expected rule labels at every 15° \(as "
                                         r"`oar train --augment yaw` needs\)"):
        run(TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "run"), epochs=1, augment="yaw",
                        progress=False), SMALL)
    assert not (tmp_path / "run").exists()


def test_yaw_rows_are_labelled_apart_from_cardinal_augmentation():
    from pipelines.evaluate import model_label

    assert model_label({}, {"augment": "yaw"}) == "OAR (yaw aug)"
    assert model_label({}, {"augment": "cardinal4"}) == "OAR (aug)"
