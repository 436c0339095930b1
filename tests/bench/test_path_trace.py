"""bench/tools/path_trace.py: the files a folder path passes through, and the calls that hand it back up."""
import importlib.util
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "tools" / "path_trace.py"
_spec = importlib.util.spec_from_file_location("path_trace", SCRIPT)
pt = sys.modules["path_trace"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pt)


def test_the_inspect_command_hands_its_shards_down_from_the_cli_to_the_manifest(rule_benchmark):
    shards = str(rule_benchmark[2])
    order, up = pt.trace(["inspect", shards], shards)
    assert order[0] == "cli.py" and "pipelines/inspect_shards.py" in order and "oar_data/manifest.py" in order
    assert order.index("pipelines/inspect_shards.py") < order.index("oar_data/manifest.py")
    strict, _ = pt.trace(["inspect", shards], shards, depth=0)
    assert set(strict) <= set(order) and "pipelines/common/commands.py" not in strict
    assert all(pt.rank(a) > pt.rank(b) for a, b in up)


def test_ranks_follow_the_layers():
    assert [pt.rank(f) for f in ("cli.py", "pipelines/train.py", "pipelines/training/config.py",
                                 "oar_model/oar.py", "oar_data/stream.py")] == [0, 1, 2, 3, 4]
    assert pt.holds({"a": Path("/x")}, {"/x"}) and not pt.holds({"a": {"b": "/x"}}, {"/x"})
