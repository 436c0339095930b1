"""bench/step.py's opt-in torch.compile (``compile_model``): a warning and an eager model where it cannot compile,
and an in-place compile that keeps the state_dict keys where it can."""
import importlib.util
import sys
from pathlib import Path

import pytest
from torch import nn

from oar_model.layers import mlp

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))  # the script imports its sibling _common, as when it is run
_spec = importlib.util.spec_from_file_location("bench_step", BENCH / "step.py")
step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(step)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # importing torch._inductor
def test_compile_model_warns_and_leaves_the_model_eager_without_a_compiler(monkeypatch):
    monkeypatch.setattr(step.shutil, "which", lambda name: None)
    net = mlp([3, 4])
    with pytest.warns(RuntimeWarning, match="no C\\+\\+ compiler"):
        assert step.compile_model(net) is False
    assert net._compiled_call_impl is None  # nn.Module.compile never ran


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # importing torch._inductor
def test_compile_model_is_in_place_and_keeps_state_dict_keys(monkeypatch):
    monkeypatch.setattr(step.shutil, "which", lambda name: "/usr/bin/" + name)  # lazy: no compiler runs in this test
    assert step.compile_available() is None
    net = nn.Sequential(mlp([3, 4]), mlp([4, 2]))
    keys = list(net.state_dict())
    assert step.compile_model(net, parts=("1",)) is True  # lazy: nothing is compiled until the first call
    assert net[1]._compiled_call_impl is not None and net[0]._compiled_call_impl is None
    assert list(net.state_dict()) == keys
