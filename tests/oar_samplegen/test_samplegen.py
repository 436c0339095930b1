"""The sample-scan generator writes the real 3RScan v2 + 3DSSG layout, deterministically and consistently."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from oar_data.frames import rotation_z
from oar_data.rscan import read_3rscan_json, read_semseg, transforms_by_scan
from oar_data.scan import load_scan
from oar_data.ssg import read_relationships, read_split_list
from oar_data.vocab import BUNDLED, read_vocabulary
from oar_samplegen import SampleConfig, make_samples
from oar_samplegen.catalog import CLASSES, EXTRA_LABELS, label_mapping
from oar_samplegen.plan import plan
from oar_samplegen.relations import ObjGeometry, directional
from oar_samplegen.stats import relationship_stats

HEADER = ["ply", "format ascii 1.0", "element vertex {n}", "property float x", "property float y", "property float z",
          "property uchar red", "property uchar green", "property uchar blue", "property ushort objectId",
          "property ushort globalId", "property uchar NYU40", "property uchar Eigen13", "property uchar RIO27",
          "element face {m}", "property list uchar uint vertex_indices", "end_header"]
SIDE = {"left": (0, -1), "right": (0, 1), "front": (1, -1), "behind": (1, 1)}
CFG = dict(scans=7, seed=3, density=0.03)


def parse_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Our own reading of an ASCII labels PLY: exact header, then (N, 11) vertex rows and (M, 3) faces."""
    lines = path.read_text().splitlines()
    end = lines.index("end_header")
    n, m = int(lines[2].split()[2]), int(lines[14].split()[2])
    assert lines[:end + 1] == [h.format(n=n, m=m) for h in HEADER]
    rows = np.array([line.split() for line in lines[end + 1:end + 1 + n]], dtype=np.float64)
    faces = np.array([line.split() for line in lines[end + 1 + n:]], dtype=np.int64)
    assert rows.shape == (n, 11) and faces.shape == (m, 4) and (faces[:, 0] == 3).all()
    return rows, faces[:, 1:]


@pytest.fixture(scope="module")
def sample(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("samples")
    make_samples(SampleConfig(out=str(out), **CFG))
    return out


def all_entries(out: Path) -> list[dict]:
    ssg = out / "3DSSG_subset"
    files = [ssg / f"relationships_{split}.json" for split in ("train", "validation")]
    return [e for f in files for e in json.loads(f.read_text())["scans"]]


def test_same_seed_same_bytes(sample, tmp_path):
    make_samples(SampleConfig(out=str(tmp_path), **CFG))
    files = sorted(p.relative_to(sample) for p in sample.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    for rel in files:
        assert (sample / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel


def test_other_seed_other_scans(sample, tmp_path):
    """Another seed is another benchmark of the same size: as many scans, in both splits, under ids of its own, and
    other rooms (their objects' labels differ), not the same rooms renamed or reordered."""
    make_samples(SampleConfig(out=str(tmp_path), **{**CFG, "seed": 4}))
    splits = [{s: read_split_list(out / f"3DSSG_subset/{s}_scans.txt") for s in ("train", "validation")}
              for out in (sample, tmp_path)]
    assert all(sum(map(len, split.values())) == CFG["scans"] and all(split.values()) for split in splits)
    ids = [{i for ids in split.values() for i in ids} for split in splits]
    assert not ids[0] & ids[1]
    rooms = [sorted(sorted(e["objects"].values()) for e in all_entries(out)) for out in (sample, tmp_path)]
    assert rooms[0] != rooms[1]


def test_layout_and_metadata(sample):
    ssg = sample / "3DSSG_subset"
    for name in ("classes.txt", "relationships.txt"):
        assert (ssg / name).read_bytes() == (BUNDLED / name).read_bytes()
    envs = json.loads((sample / "3RScan/3RScan.json").read_text())
    split = {s: read_split_list(ssg / f"{s}_scans.txt") for s in ("train", "validation")}
    assert sum(len(v) for v in split.values()) == CFG["scans"] and split["validation"]
    assert any(env["scans"] for env in envs), "the set has rescans"
    for env in envs:
        assert list(env) == ["ambiguity", "reference", "scans", "type"]
        ids = [env["reference"]] + [s["reference"] for s in env["scans"]]
        assert all(i in split[env["type"]] for i in ids), "whole environments go to one split"
        for s in env["scans"]:
            assert list(s) == ["nonrigid", "reference", "removed", "rigid", "transform"] and len(s["transform"]) == 16
        for scan_id in ids:
            folder = sample / "3RScan" / scan_id
            assert len(scan_id) == 36 and scan_id.count("-") == 4
            for name in ("labels.instances.align.annotated.v2.ply", "labels.instances.annotated.v2.ply"):
                parse_ply(folder / name)
            semseg = json.loads((folder / "semseg.v2.json").read_text())
            assert list(semseg) == ["scan_id", "segGroups"] and semseg["scan_id"] == scan_id
            assert list(semseg["segGroups"][0]) == ["id", "objectId", "partId", "index", "label", "segments", "obb"]
            segs = json.loads((folder / "mesh.refined.0.010000.segs.v2.json").read_text())["segIndices"]
            header = (folder / "labels.instances.annotated.v2.ply").read_text().splitlines()
            assert len(segs) == int(header[2].split()[2])
    for entry in all_entries(sample):
        assert list(entry) == ["split", "objects", "relationships", "scan"]


def test_reference_unaligned_is_a_copy(sample):
    env = json.loads((sample / "3RScan/3RScan.json").read_text())[0]
    folder = sample / "3RScan" / env["reference"]
    own, aligned = (folder / f"labels.instances.{k}annotated.v2.ply" for k in ("", "align."))
    assert own.read_bytes() == aligned.read_bytes()


def test_labels_follow_the_mapping_and_raw_labels(sample):
    mapping, seen_extra = label_mapping(), False
    for scan_dir in (p for p in (sample / "3RScan").iterdir() if p.is_dir()):
        rows, _ = parse_ply(scan_dir / "labels.instances.annotated.v2.ply")
        groups = {g["id"]: g["label"] for g in json.loads((scan_dir / "semseg.v2.json").read_text())["segGroups"]}
        ids = rows[:, 6].astype(int)
        assert set(np.unique(ids)) - {0} == set(groups) and (ids == 0).any(), "semseg lists the PLY instances"
        for oid, label in groups.items():
            first = rows[ids == oid][0]
            assert tuple(first[7:11].astype(int)) == mapping[label]
        seen_extra |= any(label in EXTRA_LABELS for label in groups.values())
    assert seen_extra, "some raw labels are outside the 160 classes"
    assert all(label in CLASSES for e in all_entries(sample) for label in e["objects"].values())


def test_relationships_name_objects_with_vertices(sample):
    vocab = read_vocabulary(sample / "3DSSG_subset")
    for split in ("train", "validation"):
        sgs = read_relationships(sample / "3DSSG_subset" / f"relationships_{split}.json", vocab)
        for sg in sgs:
            rows, _ = parse_ply(sample / "3RScan" / sg.scan / "labels.instances.align.annotated.v2.ply")
            present = set(np.unique(rows[:, 6].astype(int)))
            assert set(sg.objects) <= present
            assert all(s in sg.objects and o in sg.objects for s, o, _, _ in sg.relationships)


def test_subgraphs_have_5_to_9_objects_numbered_per_scan(sample):
    by_scan = {}
    for e in all_entries(sample):
        assert 5 <= len(e["objects"]) <= 9
        by_scan.setdefault(e["scan"], []).append(e["split"])
    assert all(splits == list(range(1, len(splits) + 1)) for splits in by_scan.values())


def test_directional_rows_agree_with_vertex_centroids(sample):
    ok = total = 0
    for e in all_entries(sample):
        rows, _ = parse_ply(sample / "3RScan" / e["scan"] / "labels.instances.align.annotated.v2.ply")
        ids = rows[:, 6].astype(int)
        centre = {int(k): rows[ids == int(k), :3].mean(0) for k in e["objects"]}
        for s, o, _, name in e["relationships"]:
            if name in SIDE:
                axis, sign = SIDE[name]
                total += 1
                ok += np.sign(centre[s][axis] - centre[o][axis]) == sign
    assert total > 100 and ok / total >= 0.99


def test_rescan_transform_maps_own_frame_onto_aligned(sample):
    envs = read_3rscan_json(sample / "3RScan/3RScan.json")
    rescans = [(rid, t) for env in envs for rid, t in env.rescans.items()]
    assert rescans
    for rid, t in rescans:
        own, _ = parse_ply(sample / "3RScan" / rid / "labels.instances.annotated.v2.ply")
        aligned, _ = parse_ply(sample / "3RScan" / rid / "labels.instances.align.annotated.v2.ply")
        moved = own[:, :3] @ t[:3, :3].T + t[:3, 3]
        assert np.allclose(moved, aligned[:, :3], atol=1e-4)
        assert np.degrees(np.arccos(t[2, 2])) < 1.0, "tilt under a degree"
        assert not np.allclose(own[:, :3], aligned[:, :3], atol=0.1), "a rescan has its own frame"


def test_readers_serve_the_set(sample):
    envs = read_3rscan_json(sample / "3RScan/3RScan.json")
    transforms = transforms_by_scan(envs)
    for scan_id in transforms:
        scan = load_scan(sample / "3RScan", scan_id, transforms)
        semseg = read_semseg(sample / "3RScan" / scan_id / "semseg.v2.json")
        assert set(np.unique(scan.object_ids)) - {0} == set(semseg)


def _wall_extents(out: Path) -> list[tuple[float, float]]:
    """(x range, y range) of every wall's vertices in the aligned files."""
    ext = []
    for scan_dir in (p for p in (out / "3RScan").iterdir() if p.is_dir()):
        rows, _ = parse_ply(scan_dir / "labels.instances.align.annotated.v2.ply")
        groups = json.loads((scan_dir / "semseg.v2.json").read_text())["segGroups"]
        walls = {g["id"] for g in groups if g["label"] == "wall"}
        for w in walls:
            v = rows[rows[:, 6] == w, :2]
            ext.append(tuple(np.ptp(v, axis=0)))
    return ext


def test_axis_aligned_option_aligns_walls(sample, tmp_path):
    # generator 2: walls as exact planes, whose alignment a few centimetres of generator 3's thickness would blur
    make_samples(SampleConfig(out=str(tmp_path), scans=3, seed=5, density=0.03, axis_aligned=True, generator=2))
    assert all(min(e) < 0.03 for e in _wall_extents(tmp_path))
    assert any(min(e) > 0.3 for e in _wall_extents(sample)), "by default walls are not along x or y"


def test_entrance_heading_faces_the_door_and_couples_rescans(tmp_path):
    from oar_samplegen.heading import ENTRANCE_P, frame_yaw, scan_heading
    from oar_samplegen.rooms import Scene

    view = 0.3
    assert np.allclose(rotation_z(frame_yaw(view), radians=True) @ [np.cos(view), np.sin(view), 0.0], [0, 1, 0]), \
        "view -> +y"
    scene = Scene(np.random.default_rng(0), 4.0, 3.0, 2.6, ceiling=False)
    door = scene.make("door")
    assert scene.against_wall(door, side=2)
    rng = np.random.default_rng(1)
    yaws = np.array([scan_heading(rng, scene, "entrance") for _ in range(4000)])
    inward = np.arctan2(*scene.sides[2].normal[::-1])  # side 2 (y = D) looks into the room along -y
    near = np.abs(np.angle(np.exp(1j * (yaws - inward)))) < np.radians(45)
    assert abs(near.mean() - (ENTRANCE_P * 0.80 + (1 - ENTRANCE_P) * 0.25)) < 0.03
    uniform = np.array([scan_heading(rng, scene, "uniform") for _ in range(4000)])
    assert abs((np.abs(np.angle(np.exp(1j * (uniform - inward)))) < np.radians(45)).mean() - 0.25) < 0.03
    with pytest.raises(ValueError, match="heading"):
        scan_heading(rng, scene, "north")
    with pytest.raises(ValueError, match="heading"):
        SampleConfig(out=str(tmp_path), heading="north")


def _without_meshes(monkeypatch) -> None:
    """make_samples writing 3RScan.json but no scan: the rescan transforms are drawn before a scan is meshed, from
    each scan's own generator, so they are those of a full run (checked by the test below)."""
    import oar_samplegen.generate as generate

    monkeypatch.setattr(generate, "_scan", lambda *args: ([], 0, []))


def test_rescans_start_near_the_reference_heading(tmp_path, monkeypatch):
    full = SampleConfig(out=str(tmp_path / "full"), scans=8, seed=2, density=0.005, heading="uniform")
    make_samples(full)
    _without_meshes(monkeypatch)
    make_samples(SampleConfig(**{**full.__dict__, "out": str(tmp_path / "fast"), "rule_labels": False}))
    assert (tmp_path / "fast/3RScan/3RScan.json").read_bytes() == (tmp_path / "full/3RScan/3RScan.json").read_bytes()
    near = {}
    for heading in ("entrance", "uniform"):
        make_samples(SampleConfig(out=str(tmp_path), scans=100, seed=2, density=0.005, heading=heading, overwrite=True,
                                  rule_labels=False))
        envs = read_3rscan_json(tmp_path / "3RScan/3RScan.json")
        yaws = np.array([np.arctan2(t[1, 0], t[0, 0]) for env in envs for t in env.rescans.values()])
        assert len(yaws) >= 40
        near[heading] = (np.abs(yaws) < np.radians(45)).mean()
    # independent headings put a quarter within 45 degrees of each other; the entrance model about 42 %
    assert near["entrance"] > 0.4 and near["uniform"] < 0.3


def test_existing_output_is_not_mixed(sample):
    with pytest.raises(FileExistsError, match="3RScan"):
        make_samples(SampleConfig(out=str(sample), **CFG))


def test_plan_counts_scans_and_keeps_environments_whole():
    envs = plan(SampleConfig(out="unused", scans=20, seed=1, val_fraction=0.3))
    assert sum(len(e.scan_ids) for e in envs) == 20
    val = sum(len(e.scan_ids) for e in envs if e.split == "validation")
    assert 1 <= val <= 6 and any(e.split == "train" for e in envs)
    ids = [i for e in envs for i in e.scan_ids]
    assert len(set(ids)) == len(ids)


def test_config_rejects_bad_values():
    for bad in (dict(scans=0), dict(density=0.0), dict(val_fraction=1.5)):
        with pytest.raises(ValueError):
            SampleConfig(out="x", **bad)


def _geom(x: float, y: float, size: float = 0.4) -> ObjGeometry:
    c = np.array([x, y, 0.5])
    half = np.full(3, size / 2)
    return ObjGeometry(c, c, c - half, c + half, c)


def test_directional_follows_the_axes_and_skips_ambiguous_offsets():
    assert directional(_geom(0, 0), _geom(2, 0)) == ["left"]
    assert directional(_geom(2, 0), _geom(0, 0)) == ["right"]
    assert directional(_geom(0, -2), _geom(0, 0)) == ["front"]
    assert directional(_geom(0, 2), _geom(0, 0)) == ["behind"]
    assert directional(_geom(0, 0), _geom(1.5, 1.5)) == ["left", "front"]
    assert directional(_geom(0, 0), _geom(0.01, 2)) == ["front"], "a near-zero x offset gives no left/right"
    assert directional(_geom(0, 0), _geom(0.05, 0.05)) == []


def test_stats_of_a_literal_file():
    data = {"scans": [{"split": 1, "scan": "a", "objects": {"1": "floor", "2": "chair", "3": "chair"},
                       "relationships": [[2, 1, 15, "standing on"], [3, 1, 15, "standing on"], [2, 3, 2, "left"],
                                         [2, 3, 6, "close by"], [3, 2, 3, "right"], [3, 2, 6, "close by"]]}]}
    st = relationship_stats(data)
    assert (st.subgraphs, st.scans, st.rows, st.pairs, st.labelled) == (1, 1, 6, 6, 4)
    assert st.labels_hist == {1: 2, 2: 2} and st.none_share == pytest.approx(1 / 3)
    assert st.cooccur["directional + close by"] == 2 and st.reverse_ok == 1.0
    assert st.structure == {"floor": 1} and st.objects_hist == {3: 1}
    assert st.walls_hist == {0: 1} and st.walls_mean == 0.0


def test_walls_per_scan_count_each_wall_once_over_the_scans_sub_graphs():
    sg = lambda scan, objects: {"split": 1, "scan": scan, "objects": objects, "relationships": []}  # noqa: E731
    st = relationship_stats({"scans": [sg("a", {"1": "wall", "2": "wall", "3": "floor"}),
                                       sg("a", {"2": "wall", "4": "wall"}), sg("b", {"1": "wall", "5": "chair"})]})
    assert st.walls_hist == {1: 1, 3: 1} and st.walls_mean == 2.0
