"""Checkpoints are read without running code, checked against the shards and the model, and written atomically."""
import errno
import json
import pickle

import numpy as np
import pytest
import torch
from pictures import drawn_png

from oar_data.errors import DiskFullError
from oar_data.manifest import read_manifest
from pipelines.common.errors import CheckpointError
from pipelines.training.checkpoint import check_compatible, load, main, model_from, plot_curves, save


class Touch:
    """Unpickling this creates ``marker`` (the harmless stand-in for os.system in a hostile checkpoint)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "a")


def a_checkpoint(**extra) -> dict:
    return {"model": {}, "model_cfg": {}, "classes": [], "relationships": [], "schema_version": 1, **extra}


def test_a_checkpoint_holding_an_object_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    torch.save(a_checkpoint(extra=Touch(marker)), tmp_path / "hostile.pt")
    with pytest.raises(CheckpointError, match=r"hostile.pt: objects that are not tensors.*\(io.open\); refused "
                                              r"without unpickling them") as e:
        load(tmp_path / "hostile.pt")
    assert "\n" not in str(e.value)
    assert not marker.exists()
    torch.load(tmp_path / "hostile.pt", weights_only=False)  # the payload is live: the unsafe reader runs it
    assert marker.exists()


def test_a_bare_pickle_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    (tmp_path / "bare.pt").write_bytes(pickle.dumps(a_checkpoint(extra=Touch(marker))))
    with pytest.raises(CheckpointError, match=r"bare.pt: unreadable \(UnpicklingError: not a torch.save archive .*"
                                              r"expected a .pt file written by `oar train`") as e:
        load(tmp_path / "bare.pt")
    assert "\n" not in str(e.value)
    assert not marker.exists()
    pickle.loads((tmp_path / "bare.pt").read_bytes())  # the payload is live
    assert marker.exists()


def test_an_older_checkpoint_with_numpy_values_is_refused_with_how_to_resave_it(tiny_checkpoint, tmp_path, capsys):
    ck = load(tiny_checkpoint)
    torch.save(ck | {"numpy_rng": np.random.get_state(), "best": np.float64(ck["best"])}, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match=r"old.pt: numpy values \(numpy.*as an older oar stored them: expected "
                                              r".*python -m pipelines.training.checkpoint resave-trusted "
                                              r"OLD.pt NEW.pt"):
        load(tmp_path / "old.pt")
    assert main(["resave-trusted", str(tmp_path / "old.pt"), str(tmp_path / "new.pt")]) == 0
    assert "new.pt: written" in capsys.readouterr().out
    new = load(tmp_path / "new.pt")
    assert isinstance(new["numpy_rng"][1], list) and type(new["best"]) is float
    assert all(torch.equal(new["model"][k], ck["model"][k]) for k in ck["model"])
    assert main(["resave", "x"]) == 2


def test_a_checkpoint_of_oar_train_loads_safely(tiny_checkpoint):
    ck = torch.load(tiny_checkpoint, weights_only=True)  # what train.py stores is weights_only-readable
    assert isinstance(ck["numpy_rng"][1], list) and isinstance(ck["torch_rng"], torch.Tensor)


@pytest.mark.parametrize("change, says", [
    (lambda ck: ck | {"classes": ck["classes"][::-1]}, r"classes\[0\] = 'windowsill': expected 'armchair'"),
    (lambda ck: ck | {"relationships": ck["relationships"][:5] + ["beside"] + ck["relationships"][6:]},
     r"relationships\[5\] = 'beside': expected 'behind'"),
    (lambda ck: ck | {"schema_version": ck["schema_version"] + 1}, r"schema version \d+: expected the shards'"),
])
def test_a_checkpoint_of_another_vocabulary_or_schema_names_both(tiny_checkpoint, tiny_shards, change, says):
    manifest = read_manifest(tiny_shards)
    ck = change(load(tiny_checkpoint))
    with pytest.raises(CheckpointError, match=says) as e:
        check_compatible(ck, tiny_checkpoint, manifest, tiny_shards)
    assert str(tiny_checkpoint) in str(e.value) and str(tiny_shards) in str(e.value)
    check_compatible(load(tiny_checkpoint), tiny_checkpoint, manifest, tiny_shards)  # the original fits


def test_weights_that_do_not_fit_model_cfg_give_one_short_line(tiny_checkpoint):
    ck = load(tiny_checkpoint)
    with pytest.raises(CheckpointError) as e:
        model_from(ck | {"model_cfg": ck["model_cfg"] | {"encoder": "pointnet"}}, tiny_checkpoint)
    msg = str(e.value)
    assert msg.startswith(f"{tiny_checkpoint}: model weights: ") and "\n" not in msg and len(msg) < 700
    assert "missing (" in msg and "unexpected (" in msg and ", ...)" in msg
    assert msg.endswith("expected the weights of the model its model_cfg describes")
    state = dict(ck["model"])
    key = next(k for k, v in state.items() if v.ndim == 2)
    rows, cols = state[key].shape
    state[key] = torch.zeros(rows, cols + 1)
    with pytest.raises(CheckpointError) as e:
        model_from(ck | {"model": state}, tiny_checkpoint)
    assert str(e.value) == (f"{tiny_checkpoint}: model weights: 1 of another shape ({key}: ({rows}, {cols + 1}) in "
                            f"the checkpoint, ({rows}, {cols}) in the model): expected the weights of the model its "
                            "model_cfg describes")


def torch_save_fails_midway(obj, f):
    with open(f, "wb") as fh:
        fh.write(b"PK\x03\x04" + b"\0" * 4096)
    raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 0 vs 12345 ... file write failed")


def test_a_full_disk_while_saving_names_the_checkpoint_and_leaves_no_partial_file(tmp_path, monkeypatch):
    save(tmp_path / "last.pt", a_checkpoint(epoch=0))
    before = (tmp_path / "last.pt").read_bytes()
    monkeypatch.setattr(torch, "save", torch_save_fails_midway)
    with pytest.raises(DiskFullError, match=r"last.pt: writing: expected free disk space"):
        save(tmp_path / "last.pt", a_checkpoint(epoch=1))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    assert (tmp_path / "last.pt").read_bytes() == before  # the previous checkpoint is kept whole


def test_curves_are_written_atomically_as_png(tmp_path, monkeypatch):
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in (
        {"kind": "step", "epoch": 0, "step": 1, "loss": 2.0, "obj": 1.0, "bce": 0.5},
        {"kind": "val", "epoch": 0, "sgcls_mR@50": 1.0, "predcls_R@50": 2.0, "object_R@1": 3.0})))
    plot_curves(log, tmp_path / "curves.png")
    assert drawn_png(tmp_path / "curves.png") == (440, 1210)  # 11 x 4 inches at 110 dpi
    import matplotlib.figure

    def full(self, fname, **kw):
        open(fname, "wb").write(b"\x89PNG partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    with pytest.raises(DiskFullError, match=r"curves.png: writing"):
        plot_curves(log, tmp_path / "curves.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png", "log.jsonl"]


def test_evaluate_refuses_reversed_classes_and_hostile_files_before_any_prediction(tiny_checkpoint, tiny_shards,
                                                                                  tmp_path, monkeypatch):
    import pipelines.evaluate as ev

    calls = []
    monkeypatch.setattr(ev, "evaluate_model", lambda *a, **k: calls.append(1))
    ck = load(tiny_checkpoint)
    save(tmp_path / "reversed.pt", ck | {"classes": ck["classes"][::-1]})
    with pytest.raises(CheckpointError, match=r"reversed.pt: classes\[0\] = 'windowsill': expected 'armchair' as in "
                                              r"the shards' manifest \(.*manifest.json\)"):
        ev.run(ev.EvaluateConfig(checkpoints=(str(tiny_checkpoint), str(tmp_path / "reversed.pt")),
                                 shards=str(tiny_shards), progress=False))
    save(tmp_path / "misfit.pt", ck | {"model": {k: v for k, v in list(ck["model"].items())[1:]}})
    with pytest.raises(CheckpointError, match=r"misfit.pt: model weights: 1 missing"):
        ev.run(ev.EvaluateConfig(checkpoints=(str(tiny_checkpoint), str(tmp_path / "misfit.pt")),
                                 shards=str(tiny_shards), progress=False))
    assert calls == []


def test_oar_evaluate_on_a_hostile_checkpoint_fails_cleanly_and_runs_nothing(tiny_shards, tmp_path):
    from click.testing import CliRunner

    from cli import main as oar

    marker = tmp_path / "ran"
    torch.save(a_checkpoint(extra=Touch(marker)), tmp_path / "hostile.pt")
    res = CliRunner().invoke(oar, ["evaluate", "--checkpoint", str(tmp_path / "hostile.pt"), "--shards",
                                   str(tiny_shards), "--out", str(tmp_path / "eval")])
    assert res.exit_code == 1 and "hostile.pt: objects that are not tensors" in res.output
    assert not marker.exists() and not (tmp_path / "eval").exists()


def test_a_checkpoint_of_another_point_count_is_refused(tiny_checkpoint, tiny_shards):
    from oar_data.manifest import read_manifest
    from pipelines.common.errors import CheckpointError
    from pipelines.training.checkpoint import check_compatible, load

    ck = load(tiny_checkpoint)
    ck["model_cfg"] = dict(ck["model_cfg"], n_points=64)
    with pytest.raises(CheckpointError, match=r"64 points per object: expected the shards' 128 points"):
        check_compatible(ck, tiny_checkpoint, read_manifest(tiny_shards), tiny_shards)
