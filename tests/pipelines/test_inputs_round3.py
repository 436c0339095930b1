"""Issue 36, the last small input rules: a pose file read by the text rule of every input (a leading UTF-8
byte-order mark dropped, bad bytes named), and `oar preprocess --points` bounded above."""
import codecs
import re

import numpy as np
import pytest
from click.testing import CliRunner

from cli import main
from oar_data.errors import MissingFileError
from pipelines.inputs.observer import PoseError, from_pose, read_pose
from pipelines.preprocess import PreprocessConfig, run
from pipelines.training.checkpoint import MAX_N_POINTS

BOM = codecs.BOM_UTF8
# A camera looking along +x (optical axis = third column), tilted a little down, at (1, 2, 1.5).
POSE = ("0 -0.5 0.8660254037844387 1\n"
        "-1 0 0 2\n"
        "0 -0.8660254037844387 -0.5 1.5\n"
        "0 0 0 1\n")


def _pose(tmp_path, data: bytes, name="frame-000003.pose.txt"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_pose_with_a_bom_reads_as_without(tmp_path):
    plain = read_pose(_pose(tmp_path, POSE.encode(), "plain.pose.txt"))
    with_bom = read_pose(_pose(tmp_path, BOM + POSE.encode()))
    assert np.array_equal(plain, with_bom) and with_bom[0, 3] == 1.0
    # ... and gives the same observer (yaw 0: optical axis along +x).
    obs = from_pose(_pose(tmp_path, BOM + POSE.encode(), "obs.pose.txt"))
    assert obs.yaw == pytest.approx(0.0, abs=1e-9) and obs.position == (1.0, 2.0, 1.5)


def test_pose_with_a_bom_and_crlf_lines_reads(tmp_path):
    # Windows editors write both: the BOM is dropped and the CRLF lines split as any others.
    m = read_pose(_pose(tmp_path, BOM + POSE.replace("\n", "\r\n").encode()))
    assert m.shape == (4, 4) and m[2, 3] == 1.5


def test_pose_without_a_bom_still_reads(tmp_path):
    m = read_pose(_pose(tmp_path, POSE.encode()))
    assert m[1, 0] == -1.0 and m[3].tolist() == [0, 0, 0, 1]


def test_bom_and_a_bad_value_names_the_file_and_the_value(tmp_path):
    path = _pose(tmp_path, BOM + POSE.replace("-1 0 0 2", "-1 0 zero 2").encode())
    with pytest.raises(PoseError, match=re.escape(str(path))) as e:
        read_pose(path)
    assert "'zero'" in str(e.value) and "4 lines of 4 numbers" in str(e.value)


def test_bom_only_file_is_a_pose_of_no_lines(tmp_path):
    path = _pose(tmp_path, BOM)
    with pytest.raises(PoseError, match=re.escape(str(path))) as e:
        read_pose(path)
    assert "0 lines" in str(e.value)


def test_only_a_leading_bom_is_dropped(tmp_path):
    # A mark inside the text is a character of the value it touches: named, not silently dropped.
    lines = POSE.splitlines(keepends=True)
    path = _pose(tmp_path, (lines[0] + "\ufeff" + "".join(lines[1:])).encode())
    with pytest.raises(PoseError, match=re.escape(str(path))) as e:
        read_pose(path)
    assert "'\\ufeff-1'" in str(e.value)


@pytest.mark.parametrize("data, says", [(BOM + POSE.encode()[:20] + b"\xff" + POSE.encode()[20:], "line 1 byte 23"),
                                        (POSE.encode()[:40] + b"\xc3(" + POSE.encode()[40:], "line 3 byte 40"),
                                        (codecs.BOM_UTF16_LE + POSE.encode("utf-16-le"), "line 1 byte 0")])
def test_bytes_that_are_not_utf8_are_named_by_line_and_offset(tmp_path, data, says):
    path = _pose(tmp_path, data)
    with pytest.raises(PoseError, match=re.escape(str(path))) as e:
        read_pose(path)
    assert says in str(e.value) and "UTF-8" in str(e.value), str(e.value)


def test_a_missing_pose_file_is_named(tmp_path):
    with pytest.raises(MissingFileError, match=re.escape(str(tmp_path / "gone.pose.txt"))):
        read_pose(tmp_path / "gone.pose.txt")


# ----------------------------------------------------------------------------------------------- preprocess --points
def _config(tmp_path, points):
    return PreprocessConfig(rscan=str(tmp_path / "3RScan"), ssg=str(tmp_path / "ssg"), out=str(tmp_path / "out"),
                            points=points, progress=False)


def test_points_bound_is_the_checkpoints():
    # Shards of more points per object than a checkpoint may hold would train a model nothing can load.
    assert MAX_N_POINTS == 16_384


@pytest.mark.parametrize("points", [MAX_N_POINTS + 1, 2_000_000, 10**30])
def test_points_above_the_bound_are_refused_naming_option_and_limit(tmp_path, points):
    with pytest.raises(ValueError, match=re.escape(f"points = {points} (--points); expected an integer from 1 to "
                                                   f"{MAX_N_POINTS} points per object")):
        _config(tmp_path, points)


@pytest.mark.parametrize("points", [0, -5, True, 128.0, "128"])
def test_points_below_one_or_not_an_integer_are_refused(tmp_path, points):
    with pytest.raises(ValueError, match=re.escape(f"points = {points!r} (--points)")):
        _config(tmp_path, points)


def test_points_at_the_bound_are_accepted(tmp_path):
    assert _config(tmp_path, MAX_N_POINTS).points == MAX_N_POINTS and _config(tmp_path, 1).points == 1


def test_cli_refuses_points_above_the_bound_before_any_work(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    out = tmp_path / "shards"
    res = CliRunner().invoke(main, ["preprocess", "--rscan", str(rscan), "--ssg", str(ssg), "--out", str(out),
                                    "--points", str(MAX_N_POINTS + 1)])
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert f"--points); expected an integer from 1 to {MAX_N_POINTS}" in res.output
    assert not out.exists()  # refused before the folder is made


def test_a_preprocess_at_the_bound_writes_that_many_points(tiny_dataset, tmp_path):
    from oar_data.shard_io import read_array

    rscan, ssg = tiny_dataset
    cfg = PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "shards"), points=MAX_N_POINTS,
                           progress=False)
    manifest = run(cfg)
    assert manifest["config"]["points"] == MAX_N_POINTS
    points = read_array(tmp_path / "shards" / manifest["shards"][0]["name"], "obj_points")
    assert points.shape[1:] == (MAX_N_POINTS, 3) and np.isfinite(points).all()
