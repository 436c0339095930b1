"""Bad option values are usage errors (exit 2) raised by click before any work or any file is written."""
import pytest
from click.testing import CliRunner

from cli import main


def _run(args):
    return CliRunner().invoke(main, args)


@pytest.mark.parametrize("option, value", [
    ("--epochs", "0"), ("--batch-size", "0"), ("--batch-size", "-1"), ("--val-every", "0"), ("--threads", "-1"),
    ("--max-steps-per-epoch", "-1"), ("--lr", "0"), ("--lr", "nan"), ("--warmup-epochs", "-1"), ("--seed", "-3"),
])
def test_train_refuses_bad_numbers_before_any_work(tmp_path, option, value):
    out = tmp_path / "run"
    res = _run(["train", "--shards", str(tmp_path), "--out", str(out), option, value])
    assert res.exit_code == 2, res.output
    assert option in res.output and "Invalid value" in res.output
    assert not out.exists()


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-5", "abc"])
def test_preprocess_refuses_a_shard_size_that_is_not_a_positive_number(tmp_path, value):
    out = tmp_path / "shards"
    res = _run(["preprocess", "--rscan", str(tmp_path), "--ssg", str(tmp_path), "--out", str(out),
                "--shard-size-mb", value])
    assert res.exit_code == 2 and "--shard-size-mb" in res.output, res.output
    assert not out.exists()


@pytest.mark.parametrize("value, says", [("abc", "comma-separated integers"), ("0,0", "distinct"), (",", "one or more"),
                                         ("0,90.5", "comma-separated integers")])
def test_evaluate_refuses_frames_that_are_not_a_list_of_angles(tmp_path, value, says):
    ck = tmp_path / "x.pt"
    ck.write_bytes(b"")
    res = _run(["evaluate", "--checkpoint", str(ck), "--shards", str(tmp_path), "--frames", value])
    assert res.exit_code == 2 and "--frames" in res.output and says in res.output, res.output


@pytest.mark.parametrize("option, value", [("--frames", "abc"), ("--threshold", "1"), ("--threshold", "-0.1"),
                                           ("--threshold", "nan")])
def test_export_refuses_bad_frames_and_thresholds(tmp_path, option, value):
    ck = tmp_path / "x.pt"
    ck.write_bytes(b"")
    out = tmp_path / "graphs"
    res = _run(["export-graphs", "--checkpoint", str(ck), "--shards", str(tmp_path), "--out", str(out), option, value])
    assert res.exit_code == 2 and option in res.output, res.output
    assert not out.exists()


@pytest.mark.parametrize("option, value", [("--scans", "0"), ("--density", "0"), ("--density", "nan"),
                                           ("--val-fraction", "1.5"), ("--seed", "-1")])
def test_make_samples_refuses_bad_numbers(tmp_path, option, value):
    res = _run(["make-samples", str(tmp_path / "s"), option, value])
    assert res.exit_code == 2 and option in res.output, res.output
    assert not (tmp_path / "s").exists()


def test_good_frames_reach_the_config_as_numbers():
    from pipelines.common.commands import AngleList

    assert AngleList(integers=True).convert("0, 90,270", None, None) == (0, 90, 270)
    assert AngleList(integers=False).convert("22.5,-90", None, None) == (22.5, -90.0)


def test_options_take_their_defaults_from_the_configs_and_the_help_shows_them():
    import dataclasses
    import importlib

    from pipelines.common.commands import ConfigOption

    for name, command in main.commands.items():
        res = _run([name, "--help"])  # parsing resolves the defaults
        assert res.exit_code == 0, res.output
        classes = [getattr(importlib.import_module(p.split(":")[0]), p.split(":")[1]) for p in command.configs]
        options = [p for p in command.params if isinstance(p, ConfigOption)]
        assert options, name
        for param in options:
            field = next(f for c in classes for f in dataclasses.fields(c) if f.name == param.name)
            assert param.default == field.default and type(param.default) is type(field.default), (name, param.name)
    assert "[default: 100; x>=1]" in _run(["train", "--help"]).output  # TrainConfig.epochs


def test_top_level_help_imports_no_stage():
    import subprocess
    import sys

    code = "import sys, cli; sys.argv = ['oar', '--help']\ntry:\n    cli.main()\nexcept SystemExit:\n    pass\n" \
           "print(sorted(m for m in ('torch', 'numpy', 'zarr', 'pipelines.train') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_turn_dataset_turns_the_samples_and_refuses_an_angle_it_has_no_labels_for(tmp_path):
    from pathlib import Path

    samples = Path(__file__).resolve().parents[1] / "samples"
    args = ["turn-dataset", "--rscan", str(samples / "3RScan"), "--ssg", str(samples / "3DSSG_subset")]
    result = CliRunner().invoke(main, args + ["--out", str(tmp_path / "t"), "--frames", "90"])
    assert result.exit_code == 0, result.output
    assert "frame 90: 12 turned, 0 kept, 0 failed" in result.output
    assert (tmp_path / "t" / "frame-90" / "3DSSG_subset" / "relationships_train.json").is_file()
    result = CliRunner().invoke(main, args + ["--out", str(tmp_path / "u"), "--frames", "30"])
    # StageCommand reports the stage's error in one line, no traceback
    assert result.exit_code == 1 and "frame 30 is not cardinal" in result.output and "Traceback" not in result.output


def test_a_stage_error_is_one_line_naming_the_file(tmp_path):
    result = CliRunner().invoke(main, ["preprocess", "--rscan", str(tmp_path / "no"), "--ssg", str(tmp_path / "no"),
                                       "--out", str(tmp_path / "o")])
    assert result.exit_code == 1 and result.output.startswith("Error: ") and str(tmp_path / "no") in result.output
