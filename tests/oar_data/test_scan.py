"""load_scan: never builds a path outside the 3RScan folder, and applies only rigid transforms; a non-rigid one
fails that scan (recorded in the manifest with its reason), not the run."""
import json
from pathlib import Path

import numpy as np
import pytest
from tiny_dataset import OBJECTS, REF, RESCAN, RESCAN_T, scene_mesh, write_tiny_dataset

from oar_data.errors import JSONFormatError
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.scan import ALIGNED, load_scan, rigid_error
from oar_samplegen.ply_writer import write_ply
from pipelines.preprocess import PreprocessConfig, run


def transforms_of(rscan):
    return transforms_by_scan(read_3rscan_json(rscan / "3RScan.json"))


@pytest.mark.parametrize("scan_id", ["../outside", "../../outside", "ABS", "a/b", "..", ".", "", None, 5])
def test_load_scan_refuses_an_id_that_leaves_rscan(tmp_path, scan_id):
    rscan, _ = write_tiny_dataset(tmp_path / "data")
    if scan_id == "ABS":
        scan_id = str(tmp_path / "abs")
    if isinstance(scan_id, str) and scan_id not in ("", ".", ".."):  # a readable PLY where the id points
        (rscan / scan_id).mkdir(parents=True, exist_ok=True)
        write_ply(rscan / scan_id / ALIGNED, **scene_mesh(OBJECTS))
    with pytest.raises(JSONFormatError) as e:
        load_scan(rscan, scan_id, transforms_of(rscan))
    assert str(e.value).startswith(f"{rscan}: scan id = {scan_id!r}: expected a scan id")


def rotation(yaw: float) -> np.ndarray:
    t = np.eye(4)
    t[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    t[:3, 3] = [1.5, -2.0, 0.25]
    return t


def bad_transforms() -> dict[str, np.ndarray]:
    zero = np.zeros((4, 4))
    zero[3, 3] = 1
    scale, shear, mirror, last_row = 2 * np.eye(4), rotation(0.3), np.diag([-1.0, 1, 1, 1]), rotation(0.3)
    scale[3, 3] = 1
    shear[0, 1] += 0.05
    last_row[3] = [0, 0, 1, 1]
    noisy = rotation(0.3)
    noisy[:3, :3] += 2e-3 * np.random.default_rng(0).standard_normal((3, 3))
    nan = rotation(0.3)
    nan[1, 3] = np.nan
    return {"zero": zero, "scale": scale, "shear": shear, "mirror": mirror, "last_row": last_row,
            "noisy": noisy, "nan": nan, "shape": np.eye(3)}


@pytest.mark.parametrize("name", list(bad_transforms()))
def test_non_rigid_transform_is_refused_naming_3rscan_json_and_the_scan(tiny_dataset, name):
    rscan, _ = tiny_dataset
    with pytest.raises(JSONFormatError) as e:
        load_scan(rscan, RESCAN, {RESCAN: bad_transforms()[name]})
    assert str(e.value).startswith(f"{rscan / '3RScan.json'}: rescan {RESCAN} transform (")
    assert "expected a rigid transform" in str(e.value)


@pytest.mark.parametrize("t", [RESCAN_T, rotation(2.0), rotation(0.7) + 1e-6 * np.eye(4)[[1, 2, 0, 3]]],
                         ids=["tiny", "yaw", "float-noise"])
def test_rigid_transforms_are_applied(tiny_dataset, t):
    rscan, _ = tiny_dataset
    moved = load_scan(rscan, RESCAN, {RESCAN: t})
    ref = load_scan(rscan, REF, transforms_of(rscan))
    inv = np.linalg.inv(RESCAN_T)
    expect = ref.vertices.astype(np.float64) @ (t @ inv)[:3, :3].T + (t @ inv)[:3, 3]
    assert np.abs(moved.vertices - expect).max() < 1e-4


def test_preprocess_fails_the_scan_with_a_zero_transform(tiny_dataset, tmp_path):
    """Before: every point of the rescan at one position, exit 0 with no failure."""
    rscan, ssg = tiny_dataset
    meta = rscan / "3RScan.json"
    data = json.loads(meta.read_text())
    data[0]["scans"][0]["transform"] = [0.0] * 15 + [1.0]  # column-major: all zeros but the last row 0 0 0 1
    meta.write_text(json.dumps(data))
    m = run(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "sh"), progress=False))
    assert m["failed"] == [{"scan": RESCAN, "reason": f"JSONFormatError: {meta}: rescan {RESCAN} transform "
                            "(max|R^T R - I| = 1, det R = 0): expected a rigid transform: rotation "
                            "(max|R^T R - I| <= 0.001, det +1), finite translation in metres, last row 0 0 0 1 "
                            "(16 numbers, column-major)"}]
    assert m["n_subgraphs"] == 1 and m["shards"][0]["scans"] == [REF]  # the other scan is converted


def test_preprocess_fails_only_the_scan_whose_last_row_is_wrong(tiny_dataset, tmp_path):
    """Row-major order by mistake puts the translation in the last row: that scan fails, the run goes on."""
    rscan, ssg = tiny_dataset
    meta = rscan / "3RScan.json"
    data = json.loads(meta.read_text())
    data[0]["scans"][0]["transform"] = RESCAN_T.ravel().tolist()
    meta.write_text(json.dumps(data))
    m = run(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "sh"), progress=False))
    assert [f["scan"] for f in m["failed"]] == [RESCAN]
    assert m["failed"][0]["reason"].startswith(f"JSONFormatError: {meta}: rescan {RESCAN} transform (last row [0.5, ")


def test_every_real_3rscan_transform_is_rigid_within_the_tolerance():
    """The verbatim 3RScan.json excerpt (tests/data/real/): float noise stays far inside RIGID_ATOL."""
    envs = read_3rscan_json(Path(__file__).resolve().parents[1] / "data" / "real" / "3RScan" / "3RScan.json")
    real = [t for e in envs for t in e.rescans.values() if t is not None]
    assert len(real) == 61 and [rigid_error(t) for t in real] == [None] * 61
