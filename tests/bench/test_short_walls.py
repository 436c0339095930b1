"""bench/analyses/short_walls.py: wall lengths, crops that shorten only walls, and a model asked about them."""
import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from oar_data.descriptors import pair_descriptors
from oar_data.stream import ShardSet

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "analyses" / "short_walls.py"
_spec = importlib.util.spec_from_file_location("short_walls", SCRIPT)
sw = sys.modules["short_walls"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sw)


class LongIsWall(torch.nn.Module):
    """Says "wall" for a wall whose points span more than a metre, "curtain" for a shorter one, the truth else."""

    def __init__(self, classes):
        super().__init__()
        self.wall, self.curtain = classes.index("wall"), classes.index("curtain")

    def forward(self, batch):
        labels = batch["obj_labels"].clone()
        span = (batch["points"][..., :2].amax(1) - batch["points"][..., :2].amin(1)).norm(dim=-1)
        labels[(labels == self.wall) & (span < 1.0)] = self.curtain
        return {"obj_logits": torch.nn.functional.one_hot(labels, 160).float() * 30,
                "rel_logits": torch.zeros(batch["rel_labels"].shape)}


def test_a_crop_shortens_the_walls_alone_and_keeps_the_descriptors_consistent(rule_benchmark):
    shards = ShardSet(str(rule_benchmark[2]), "validation")
    wall = shards.manifest["classes"].index("wall")
    k = next(i for i in range(len(shards)) if (np.asarray(shards.item(i)["obj_labels"]) == wall).any())
    item = shards.item(k)
    walls = np.asarray(item["obj_labels"]) == wall
    cut = sw.crop_walls(item, wall, "along", 0.5, np.random.default_rng(0))
    span = lambda p: np.linalg.norm(p[..., :2].max(-2) - p[..., :2].min(-2), axis=-1)  # noqa: E731
    long_before = walls & (span(np.asarray(item["points"])) > 1.0)
    assert long_before.any()
    assert (span(cut["points"][long_before]) < 0.5 * np.sqrt(2) + 0.1).all()
    assert np.array_equal(cut["points"][~walls], np.asarray(item["points"])[~walls])
    d = pair_descriptors(cut["points"], item["edges"])
    assert all(np.array_equal(cut[n], d[n]) for n in ("d_ind", "d_dep", "d_uni"))
    same = sw.crop_walls(item, wall, None, None, np.random.default_rng(0))
    assert np.allclose(same["points"], item["points"])
    low = sw.crop_walls(item, wall, "up", 0.5, np.random.default_rng(0))["points"][walls]
    assert (np.ptp(low[..., 2], axis=-1) < 0.5 + 0.05).all()


def test_a_model_that_needs_long_walls_loses_them_when_cut(rule_benchmark):
    shards = ShardSet(str(rule_benchmark[2]), "validation")
    model = LongIsWall(shards.manifest["classes"])
    whole, _ = sw.crop_recall(model, shards, None, None)
    short, instead = sw.crop_recall(model, shards, "along", 0.3)
    assert short == 0.0 < whole and set(instead) == {"curtain"}  # whole: the walls longer than a metre


def test_lengths_of_the_same_shards_twice_are_the_same_rows(rule_benchmark, capsys):
    shards = str(rule_benchmark[2])
    sw.main(["--set", f"a={shards}", "--set", f"b={shards}"])
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| a |") or r.startswith("| b |")]
    assert len(rows) == 4 and rows[0][4:] == rows[2][4:] and rows[1][4:] == rows[3][4:]
    assert int(rows[0].split(" | ")[2]) > 0


def test_crops_are_read_from_the_command_line():
    assert sw.crops("none,along:0.5,up:0.8") == ((None, None), ("along", 0.5), ("up", 0.8))
    for bad in ("sideways:1", "up:"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected along:METRES"):
            sw.crops(bad)
