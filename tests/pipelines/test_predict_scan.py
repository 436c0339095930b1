"""`oar predict`: a scan's graph from any observer pose, consistent with the frames of `oar export-graphs`."""
import errno
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pictures import drawn_png
from tiny_dataset import OBJECTS, REF, RESCAN, RESCAN_T, scene_mesh

from cli import main
from oar_data.descriptors import all_pairs
from oar_data.errors import (
    DiskFullError,
    InstanceError,
    MeshError,
    MissingFileError,
    UnknownClassError,
    UnknownObjectError,
)
from oar_data.frames import rotation_z
from oar_data.ply import read_ply
from oar_data.vocab import bundled_vocabulary
from oar_samplegen.ply_writer import write_ply
from pipelines.export_graphs import ExportConfig
from pipelines.export_graphs import run as export
from pipelines.graphs.graph_format import predicted_rows, read_h5_items
from pipelines.inputs.observer import PoseError
from pipelines.predict_scan import PredictConfig, neighbourhoods, run

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "3RScan" / "79b5b5a9-08a8-5d60-5bcf-f5f83ed28a09"
ALIGNED = "labels.instances.align.annotated.v2.ply"


def predict(ck, scan, out, **kw) -> dict:
    return run(PredictConfig(checkpoint=str(ck), scan=str(scan), out=str(out), progress=False, **kw))


def graph(res: dict) -> dict:
    return json.loads(Path(res["json"]).read_text())["scans"][0]


def dense(res: dict) -> dict:
    return read_h5_items(res["h5"], res["theta"])[0]


def same_probs(a: dict, b: dict, atol: float) -> None:
    assert np.array_equal(a["object_ids"], b["object_ids"]) and np.array_equal(a["edges"], b["edges"])
    np.testing.assert_allclose(a["obj_probs"], b["obj_probs"], atol=atol, rtol=0)
    np.testing.assert_allclose(a["rel_probs"], b["rel_probs"], atol=atol, rtol=0)


def camera_pose_text(yaw_deg: float, position=(0.2, -0.4, 1.4), pitch_deg: float = -25.0) -> str:
    """A 3RScan pose file: camera-to-world with the optical axis (+z) at floor yaw ψ, tilted down."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    forward = np.array([math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), math.sin(p)])
    right = np.array([math.sin(y), -math.cos(y), 0.0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(forward, right), forward, position
    return "\n".join(" ".join(f"{v:.12f}" for v in row) for row in m) + "\n"


@pytest.fixture(scope="module")
def rscan(tiny_shards):
    return Path(tiny_shards).parent / "3RScan"


@pytest.fixture(scope="module")
def exported(tiny_checkpoint, tiny_shards, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    res = export(ExportConfig(checkpoint=str(tiny_checkpoint), shards=str(tiny_shards), out=str(out),
                              formats="h5", progress=False))
    return {t: read_h5_items(res["h5"], t) for t in (0, 90, 180, 270)}


@pytest.mark.parametrize("theta", [0, 90, 180, 270])
def test_cardinal_yaws_reproduce_export_graphs(tiny_checkpoint, rscan, exported, tmp_path, theta):
    """ψ = 90° − θ on the same scan restricted to a sub-graph's objects: the export's probabilities for frame θ
    (same points: the shards were made with the default --points 128 and --seed 0)."""
    assert len(exported[theta]) == 2
    for k, item in enumerate(exported[theta]):
        assert item["scan"] == RESCAN
        res = predict(tiny_checkpoint, rscan / RESCAN, tmp_path / f"p{k}", yaw=90 - theta,
                      objects=tuple(int(i) for i in item["object_ids"]))
        assert res["theta"] == theta
        same_probs(dense(res), item, atol=1e-5)


def rotated_copy(src: Path, dst: Path, alpha: float) -> Path:
    """The scan folder ``src`` with its aligned PLY rotated by α about +z (same scan id: same seed rule)."""
    dst.mkdir(parents=True)
    ply = read_ply(src / ALIGNED)
    v = (ply.vertices.astype(np.float64) @ rotation_z(alpha).T).astype(np.float32)
    write_ply(dst / ALIGNED, v, ply.colors, ply.object_ids, ply.global_ids, ply.nyu40, ply.eigen13, ply.rio27,
              ply.faces, binary=True)
    shutil.copy(src / "semseg.v2.json", dst / "semseg.v2.json")
    return dst


def test_a_rotated_scan_seen_with_the_yaw_turned_alike_gives_the_same_graph(tiny_checkpoint, tmp_path):
    alpha, yaw = 37.0, 20.0
    turned = rotated_copy(SAMPLE, tmp_path / "rot" / SAMPLE.name, alpha)
    a = predict(tiny_checkpoint, SAMPLE, tmp_path / "a", yaw=yaw)
    b = predict(tiny_checkpoint, turned, tmp_path / "b", yaw=yaw + alpha)
    assert a["n_objects"] == b["n_objects"] > 30
    assert a["theta"] == pytest.approx(b["theta"] + alpha)
    same_probs(dense(a), dense(b), atol=1e-4)
    ga, gb = graph(a), graph(b)
    assert ga["objects"] == gb["objects"]
    sure = lambda g: {tuple(r[:4]) for r in g["relationships"] if r[4] > 0.5 + 1e-3}  # noqa: E731
    rows = lambda g: {tuple(r[:4]) for r in g["relationships"]}  # noqa: E731
    assert sure(ga) <= rows(gb) and sure(gb) <= rows(ga)  # every row not within 1e-3 of the threshold agrees


def test_the_pose_forms_agree_end_to_end_on_a_rescan(tiny_checkpoint, rscan, tmp_path):
    """A pose in the rescan's own frame is moved by its 3RScan.json transform (a quarter turn here)."""
    own_yaw = 25.0
    yaw = own_yaw + 90.0  # RESCAN_T turns the rescan +90° about z into the reference frame
    assert np.allclose(RESCAN_T[:3, :3], rotation_z(90))
    pose = tmp_path / "frame-000000.pose.txt"
    pose.write_text(camera_pose_text(own_yaw))
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    forms = {"yaw": {"yaw": yaw}, "heading": {"heading": f"{2 * c},{2 * s}"},
             "look-at": {"observer": "1,1,1.6", "look_at": (1 + c, 1 + s, 0.5)}, "pose": {"pose": str(pose)},
             "pose+json": {"pose": str(pose), "rscan_json": str(rscan / "3RScan.json")}}
    res = {name: predict(tiny_checkpoint, rscan / RESCAN, tmp_path / name.replace("+", "_"), **kw)
           for name, kw in forms.items()}
    for name, r in res.items():
        assert r["yaw"] == pytest.approx(yaw, abs=1e-6), name
        same_probs(dense(r), dense(res["yaw"]), atol=1e-5)
    observer = graph(res["pose"])["observer"]
    assert observer["source"] == "pose" and observer["moved_to_reference"]["scan"] == RESCAN
    assert observer["position"] == pytest.approx((RESCAN_T @ [0.2, -0.4, 1.4, 1])[:3].tolist())


def test_outputs_json_h5_and_picture(tiny_checkpoint, rscan, tmp_path):
    out = tmp_path / "out"
    res = predict(tiny_checkpoint, rscan / REF, out, yaw=0, pictures=True)
    assert sorted(p.name for p in out.iterdir()) == ["graph.h5", "graph.json", "view.png"]
    assert drawn_png(res["picture"]) == (800, 1000)  # 10 x 8 inches at 100 dpi
    g, item = graph(res), dense(res)
    ids = [str(i) for i in OBJECTS]
    assert g["scan"] == REF and g["frame"] == 90 and g["set"] == "predict" and list(g["objects"]) == ids
    assert g["given_objects"] == {i: OBJECTS[int(i)][0] for i in ids}
    assert g["predicted_class_used"] == ["5"] and g["object_classes"]["5"] == g["objects"]["5"]  # not a 3DSSG class
    assert g["object_classes"]["2"] == "table"
    assert g["observer"] == {"source": "yaw", "yaw_deg": 0.0, "theta_deg": 90.0, "heading": [1.0, 0.0],
                             "position": None}
    vocab = bundled_vocabulary()
    assert np.array_equal(item["edges"], all_pairs(5)) and item["object_ids"].tolist() == list(OBJECTS)
    assert item["gt_obj"].tolist() == [vocab.classes.index(OBJECTS[i][0]) for i in range(1, 5)] + [-1]
    assert not item["gt_rel"].any()  # a user's scan has no ground-truth relationships
    assert g["relationships"] == predicted_rows(item, vocab.relationships, 0.5)  # the JSON is the h5 thresholded
    assert all(len(r) == 5 and r[4] > 0.5 for r in g["relationships"])
    assert set(res["timing"]) >= {"read", "sample", "predict", "write", "total"}


def test_several_yaws_write_one_graph_per_frame_each_as_a_single_yaw_gives_it(tiny_checkpoint, rscan, tmp_path):
    import h5py

    yaws = (0.0, 45.0, -90.0)
    res = predict(tiny_checkpoint, rscan / REF, tmp_path / "all", yaw=",".join(map(str, yaws)), pictures=True)
    entries = json.loads(Path(res["json"]).read_text())["scans"]
    assert [e["frame"] for e in entries] == [90, 45, 180] and [f["theta"] for f in res["frames"]] == [90, 45, 180]
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == [
        "graph.h5", "graph.json", "view_180.png", "view_45.png", "view_90.png"]
    for yaw, entry in zip(yaws, entries):
        one = predict(tiny_checkpoint, rscan / REF, tmp_path / f"one{yaw:g}", yaw=yaw)
        assert entry == graph(one)  # the same objects, points and probabilities as alone
        same_probs(read_h5_items(res["h5"], 90 - yaw if yaw != -90 else 180)[0], dense(one), atol=0)
    with h5py.File(res["h5"], "r") as f:
        assert list(f.attrs["frames"]) == ["90", "45", "180"]
        assert [json.loads(f[t].attrs["observer"])["yaw_deg"] for t in ("90", "45", "180")] == list(yaws)
        assert f["points"].shape == (len(OBJECTS), 128, 3)
    with pytest.raises(ValueError, match="distinct frames"):
        predict(tiny_checkpoint, rscan / REF, tmp_path / "same", yaw=(0, 360))
    assert not (tmp_path / "same").exists()


def write_plain_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    import trimesh

    trimesh.Trimesh(vertices=vertices, faces=faces, process=False).export(path)


def test_a_mesh_with_instances_and_labels_gives_the_folder_graph(tiny_checkpoint, rscan, tmp_path):
    mesh = scene_mesh(OBJECTS)
    path = tmp_path / f"{REF}.ply"  # the stem is the scan id of the seed rule: the same points as the folder's
    write_plain_mesh(path, mesh["vertices"], mesh["faces"])
    np.save(tmp_path / "ids.npy", mesh["object_ids"].astype(np.int32))
    (tmp_path / "ids.txt").write_text("\n".join(map(str, mesh["object_ids"].tolist())))
    labels = {str(i): lab for i, (lab, _, _) in OBJECTS.items() if i != 5} | {"5": None}
    (tmp_path / "labels.json").write_text(json.dumps(labels))
    folder = predict(tiny_checkpoint, rscan / REF, tmp_path / "folder", yaw=-30)
    for ids in ("ids.npy", "ids.txt"):
        res = predict(tiny_checkpoint, path, tmp_path / ids.replace(".", "_"), yaw=-30, instances=str(tmp_path / ids),
                      labels=str(tmp_path / "labels.json"))
        same_probs(dense(res), dense(folder), atol=0)
        g = graph(res)
        assert g["predicted_class_used"] == ["5"] and g["given_objects"]["5"] is None
    bare = predict(tiny_checkpoint, path, tmp_path / "bare", yaw=-30, instances=str(tmp_path / "ids.npy"))
    assert graph(bare)["predicted_class_used"] == [str(i) for i in OBJECTS]  # no labels: every class predicted
    import trimesh

    trimesh.PointCloud(mesh["vertices"]).export(tmp_path / "cloud.ply")  # no faces: points drawn from the vertices
    cloud = predict(tiny_checkpoint, tmp_path / "cloud.ply", tmp_path / "cloud", instances=str(tmp_path / "ids.txt"))
    assert cloud["n_objects"] == 5 and graph(cloud)["observer"]["source"].startswith("default")
    assert cloud["theta"] == 0


def test_subgraphs_context_on_a_scan_of_at_most_nine_objects_is_the_whole_graph(tiny_checkpoint, rscan, tmp_path):
    whole = predict(tiny_checkpoint, rscan / REF, tmp_path / "w", yaw=10)
    sub = predict(tiny_checkpoint, rscan / REF, tmp_path / "s", yaw=10, context="subgraphs")
    same_probs(dense(sub), dense(whole), atol=1e-6)
    assert graph(sub)["context"] == "subgraphs" and graph(sub)["pairs_in_no_subgraph"] == 0


def test_neighbourhoods_hold_each_object_and_its_nearest():
    pts = np.zeros((12, 4, 3), np.float32)
    pts[:, :, 0] = np.arange(12)[:, None] * 1.0 + np.linspace(0, 0.1, 4)  # objects in a row along x
    groups = neighbourhoods(pts, size=3)  # object 1's two nearest tie (0.9 m each side): both taken
    assert [g.tolist() for g in groups] == [[i - 1, i, i + 1] for i in range(1, 11)]  # duplicates dropped


# ----------------------------------------------------------------------------------------------- refusals
def refused(ck, scan, out: Path, error, says: list[str], **kw):
    with pytest.raises(error) as e:
        predict(ck, scan, out, **kw)
    for s in says:
        assert s in str(e.value), str(e.value)
    assert not out.exists()
    return e.value


def test_bad_poses_are_named_and_nothing_is_written(tiny_checkpoint, rscan, tmp_path):
    down, singular = tmp_path / "down.pose.txt", tmp_path / "singular.pose.txt"
    down.write_text(camera_pose_text(0.0, pitch_deg=-90.0))
    singular.write_text("0 0 0 1\n0 0 0 1\n0 0 0 1\n0 0 0 1\n")
    out = tmp_path / "out"
    refused(tiny_checkpoint, rscan / REF, out, PoseError, [str(down), "vertical"], pose=str(down))
    refused(tiny_checkpoint, rscan / REF, out, PoseError, [str(singular), "singular"], pose=str(singular))
    refused(tiny_checkpoint, rscan / REF, out, PoseError, ["--look-at", "other than the observer"],
            observer="1,1,1", look_at="1,1,1")
    refused(tiny_checkpoint, rscan / REF, out, PoseError, ["--heading", "non-zero length"], heading="0,0")
    for kw, says in (({"yaw": 10, "heading": "1,0"}, "at most one way"), ({"look_at": "1,1,1"}, "--observer"),
                     ({"observer": "1,1,1"}, "--look-at"), ({"objects": "3"}, "at least 2")):
        with pytest.raises(ValueError, match=says):
            PredictConfig(checkpoint="c", scan="s", out="o", **kw)


def test_a_mesh_without_instances_and_instances_of_the_wrong_length_are_named(tiny_checkpoint, tmp_path):
    mesh = scene_mesh(OBJECTS)
    path = tmp_path / "room.obj"
    write_plain_mesh(path, mesh["vertices"], mesh["faces"])
    n = len(mesh["vertices"])
    out = tmp_path / "out"
    refused(tiny_checkpoint, path, out, InstanceError, [str(path), "--instances FILE"])
    np.save(tmp_path / "short.npy", mesh["object_ids"][:-1].astype(np.int64))
    refused(tiny_checkpoint, path, out, InstanceError, [str(tmp_path / "short.npy"), f"{n - 1} ids",
                                                        f"({n} vertices)"], instances=str(tmp_path / "short.npy"))
    (tmp_path / "bad.txt").write_text("1 2 1.5\n")
    refused(tiny_checkpoint, path, out, InstanceError, [str(tmp_path / "bad.txt"), "'1.5'"],
            instances=str(tmp_path / "bad.txt"))
    np.save(tmp_path / "float.npy", mesh["object_ids"].astype(np.float32))
    refused(tiny_checkpoint, path, out, InstanceError, ["float.npy", "dtype float32"],
            instances=str(tmp_path / "float.npy"))
    (tmp_path / "junk.obj").write_text("hello\n")
    refused(tiny_checkpoint, tmp_path / "junk.obj", out, MeshError, [str(tmp_path / "junk.obj"), "no geometry"],
            instances=str(tmp_path / "bad.txt"))


def test_unknown_class_names_and_unknown_ids_are_named(tiny_checkpoint, rscan, tmp_path):
    out = tmp_path / "out"
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"2": "tabel", "3": "chair"}))
    e = refused(tiny_checkpoint, rscan / REF, out, UnknownClassError, [str(labels), "\"2\" = 'tabel'", "'table'"],
                labels=str(labels))
    assert "null" in str(e)
    labels.write_text(json.dumps({"99": "chair"}))
    refused(tiny_checkpoint, rscan / REF, out, UnknownObjectError, [str(labels), "[99]"], labels=str(labels))
    refused(tiny_checkpoint, rscan / REF, out, UnknownObjectError, ["--objects 99", "1, 2, 3, 4, 5"], objects="1,99")


def test_missing_inputs_and_mismatched_options_are_named(tiny_checkpoint, rscan, tmp_path):
    out = tmp_path / "out"
    alone = tmp_path / "alone" / RESCAN  # an unaligned-only rescan without its 3RScan.json
    shutil.copytree(rscan / RESCAN, alone)
    refused(tiny_checkpoint, alone, out, MissingFileError, [str(alone.parent / "3RScan.json"), "--rscan-json"])
    bare = tmp_path / "bare" / REF
    bare.mkdir(parents=True)
    shutil.copy(rscan / REF / ALIGNED, bare / ALIGNED)
    refused(tiny_checkpoint, bare, out, MissingFileError, [str(bare / "semseg.v2.json"), "--labels"])
    refused(tiny_checkpoint, rscan / REF, out, ValueError, ["--points 64", "n_points 128"], points=64)
    if not __import__("torch").cuda.is_available():
        refused(tiny_checkpoint, rscan / REF, out, ValueError, ["--device cuda"], device="cuda")


def test_a_full_disk_names_the_file_and_leaves_nothing(tiny_checkpoint, rscan, tmp_path, monkeypatch):
    def dump(obj, f, **kwargs):
        f.write('{"scans": [')
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(json, "dump", dump)
    out = tmp_path / "out"
    e = refused(tiny_checkpoint, rscan / REF, out, DiskFullError, [str(out / "graph.json")], pictures=True)
    assert e.path == str(out / "graph.json")
    assert not list(tmp_path.rglob("*.tmp"))


def test_cli_predict_and_its_usage_errors(tiny_checkpoint, rscan, tmp_path):
    out = tmp_path / "cli"
    args = ["predict", "--checkpoint", str(tiny_checkpoint), "--scan", str(rscan / REF), "--out", str(out)]
    ok = CliRunner().invoke(main, args + ["--look-at", "0,1,0", "--observer", "0,-2,1.6"])
    assert ok.exit_code == 0, ok.output
    assert "frame θ = 0°" in ok.output and str(out / "graph.json") in ok.output
    for extra, code, says in ((["--heading", "0,0"], 1, "--heading"), (["--yaw", "nan"], 2, "--yaw"),
                              (["--yaw", "1", "--heading", "1,0"], 1, "at most one way")):
        res = CliRunner().invoke(main, args[:-1] + [str(tmp_path / "bad")] + extra)
        assert res.exit_code == code and says in res.output, res.output
        assert not (tmp_path / "bad").exists()
