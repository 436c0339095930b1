"""bench/analyses/descriptor_gap.py: shifts of hand-made descriptor sets, and its table on a generated benchmark."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "analyses" / "descriptor_gap.py"
_spec = importlib.util.spec_from_file_location("descriptor_gap", SCRIPT)
gap = sys.modules["descriptor_gap"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gap)


def test_a_shift_is_the_median_moved_in_the_references_iqr():
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(4001, 17))
    moved = ref.copy()
    moved[:, 1] += 2.0                                   # d3D two units further
    labels = np.ones((4001, 2), np.uint8)
    labels[:2000, 1] = 0                                  # predicate b on about half the pairs
    sets = {"gen": (("a", "b"), labels, ref), "real": (("a", "b"), labels, moved)}
    rows = gap.shifts(sets, min_count=3)
    assert {r["predicate"] for r in rows} == {"a", "b"} and len(rows) == 2 * 17
    a = {r["term"]: r for r in rows if r["predicate"] == "a"}
    iqr = np.subtract(*np.percentile(ref[:, 1], [75, 25]))
    assert a["d3D"]["shift"]["real"] == pytest.approx(2.0 / iqr)
    assert all(r["shift"]["real"] == 0 for t, r in a.items() if t != "d3D")
    assert a["d3D"]["pairs"] == {"gen": 4001, "real": 4001}
    few = gap.shifts(sets, min_count=2002)                # b has 2001 pairs: left out
    assert {r["predicate"] for r in few} == {"a"}
    with pytest.raises(SystemExit, match="predicates differ"):
        gap.shifts({"gen": sets["gen"], "other": (("a", "c"), labels, moved)}, 3)


def test_the_same_shards_twice_shift_nothing(rule_benchmark, capsys):
    shards = str(rule_benchmark[2])
    rows = gap.main(["--set", f"a={shards}", "--set", f"b={shards}", "--min", "1", "--top", "0"])
    assert rows and all(r["shift"]["b"] == 0 for r in rows)
    table = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| ") and not r.startswith("| predicate")]
    assert len(table) == len(rows) and {r["term"] for r in rows} == set(gap.IND_TERMS)
