"""bench/analyses/frame_regularities.py: the angle inference, the frame-blind class-pair prior under the cardinal
protocol, and the figures it reads from the real excerpts in tests/data/real."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from oar_data.types import SubGraph

ROOT = Path(__file__).resolve().parents[1]
ANALYSES = ROOT / "bench" / "analyses"
sys.path.insert(0, str(ANALYSES))  # the script imports its sibling axis_statistics, as when it is run
_spec = importlib.util.spec_from_file_location("frame_regularities", ANALYSES / "frame_regularities.py")
fr = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fr)

SCAN = "00000000-0000-0000-0000-0000000000{:02d}"


def chairs(k: int, axis: str) -> SubGraph:
    """Floor, three chairs standing on it in a row along one axis ('x', 'y' or 'both': diagonal), every pair
    labelled in both directions; one scan per k."""
    names = {"x": [("left", "right")], "y": [("front", "behind")],
             "both": [("left", "right"), ("front", "behind")]}[axis]
    rel = {n: i + 1 for i, n in enumerate(fr.bundled_vocabulary().predicates)}
    rows = [(c, 1, rel["standing on"], "standing on") for c in (2, 3, 4)]
    for a, b in ((2, 3), (3, 4), (2, 4)):
        for neg, pos in names:
            rows += [(a, b, rel[neg], neg), (b, a, rel[pos], pos)]
    return SubGraph(scan=SCAN.format(k), split=0, objects={1: "floor", 2: "chair", 3: "chair", 4: "chair"},
                    relationships=tuple(rows))


def test_implied_angles_invert_the_shares_of_a_rule_on_uniform_directions():
    a = np.linspace(0.0, 90.0, 90001)  # angle from x, uniform
    ax, ay = 79.2, 51.3
    x, y = a <= ax, a >= 90.0 - ay
    got = fr.implied_angles((x & ~y).mean(), (y & ~x).mean())
    assert got == pytest.approx((ax, ay), abs=0.01)


def test_a_frame_blind_prior_of_x_only_labels_loses_at_90_and_not_at_180():
    sgs = [chairs(k, "x") for k in range(4)]
    s = fr.predictor_scores(fr.ClassPairPrior(sgs), sgs, 0)
    # 9 labelled pairs per sub-graph: 3 chairs standing on the floor (always hit) and 6 ordered chair pairs, whose
    # left and right tie in the prior (rows in both directions): left is taken, so half of them are hit at 0°.
    assert s[0][0] == pytest.approx(100 * 6 / 9)
    assert s[90][0] == pytest.approx(100 * 3 / 9)  # at 90° the labels are front/behind, the prior still says left
    assert s[270][0] == pytest.approx(s[90][0])
    assert s[180][0] == pytest.approx(s[0][0])  # left and right swap, the prior ties them (no sign)


def test_labels_on_both_axes_give_the_prior_nothing_to_lose():
    sgs = [chairs(k, "both") for k in range(4)]
    s = fr.predictor_scores(fr.ClassPairPrior(sgs), sgs, 0)
    assert [s[t][0] for t in (90, 180, 270)] == pytest.approx([s[0][0]] * 3)


def test_the_axis_free_variant_removes_the_axis_preference():
    sgs = [chairs(k, "x") for k in range(3)] + [chairs(k, "y") for k in range(3, 4)]
    prior = fr.ClassPairPrior(sgs)
    cols = [prior.columns[n] for n in ("left", "right", "front", "behind")]
    full, axis_free, sign_free = (prior.probs(sgs[0], v)[:, cols] for v in (0, 3, 1))
    assert full[:, :2].sum(1) == pytest.approx(3 * full[:, 2:].sum(1), rel=0.05)  # 3 x-only scans to 1
    assert axis_free[:, :2].sum(1) == pytest.approx(axis_free[:, 2:].sum(1))
    assert sign_free[:, 0] == pytest.approx(sign_free[:, 1])
    assert axis_free.sum(1) == pytest.approx(full.sum(1))  # the directional mass is kept


def test_rate_rows_of_the_real_validation_excerpt():
    rows = dict(fr.rate_rows(fr.read(fr.REAL)))
    assert rows["left+right vs front+behind rows (ratio)"] == "420 vs 272 (1.54)"
    assert rows["directional pairs: x only / y only / both"] == "46 / 16 / 38 % (n=500)"
