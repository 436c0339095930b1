"""Generator 2's scanner visibility: hidden and downward faces are left out, the annotation is the whole objects'."""
import json
from pathlib import Path

import numpy as np
import pytest

from oar_data.layout import ALIGNED
from oar_data.ply import read_ply
from oar_samplegen import SampleConfig, make_samples
from oar_samplegen.meshing import mesh_scene
from oar_samplegen.rooms import Obj, Scene, area, subtract
from oar_samplegen.surfaces import STRUCTURE
from oar_samplegen.visibility import EYE_Z, WALL_CLEAR, keep_vertices, viewpoints, visible_vertices
from oar_samplegen.wall_fragments import MIN_PIECE, cut

SPACING = 0.05


def room(*boxes):
    """A 4 m x 4 m floor (objectId 1) and boxes (objectIds 2, 3, ...) given as (centre, size) in the room frame."""
    floor = Obj(1, "floor", [("plane", (0, 0, 0), (4, 0, 0), (0, 4, 0))], [], np.zeros(3), np.array([4, 4, 0.0]))
    objs = [floor] + [Obj(k, "cabinet", [("box", c, s)], [], np.array(c) - np.array(s) / 2,
                          np.array(c) + np.array(s) / 2) for k, (c, s) in enumerate(boxes, start=2)]
    return objs, mesh_scene(objs, [], SPACING, np.random.default_rng(0))


def test_a_box_on_the_floor_keeps_its_top_and_loses_its_underside_and_the_floor_under_it():
    _, mesh = room(((2.0, 2.0, 0.4), (0.6, 0.6, 0.8)))
    eyes = np.array([[1.0, 1.0, 1.5], [3.0, 3.2, 1.4]])
    seen = visible_vertices(mesh, eyes, SPACING)
    v, box, floor = mesh.vertices, mesh.object_ids == 2, mesh.object_ids == 1
    bottom, top = box & (v[:, 2] < 0.01), box & (v[:, 2] > 0.79)
    assert bottom.sum() > 20 and not seen[bottom].any()          # the underside faces down: never reconstructed
    assert seen[top].mean() > 0.95                               # the top faces both viewpoints
    under = floor & (np.abs(v[:, 0] - 2) < 0.2) & (np.abs(v[:, 1] - 2) < 0.2)
    open_floor = floor & (np.abs(v[:, 0] - 1) < 0.3) & (np.abs(v[:, 1] - 3) < 0.3)
    assert under.sum() > 10 and not seen[under].any()            # the box hides the floor it stands on
    assert seen[open_floor].mean() > 0.95


def test_an_object_behind_another_loses_what_is_hidden_and_keeps_what_shows():
    # a low wide box between the viewpoint and a tall one: the tall box's lower front is hidden, its upper front seen
    _, mesh = room(((1.5, 2.0, 0.3), (0.4, 1.6, 0.6)), ((2.5, 2.0, 1.0), (0.4, 0.6, 2.0)))
    eye = np.array([[0.5, 2.0, 1.0]])
    seen = visible_vertices(mesh, eye, SPACING)
    v, tall = mesh.vertices, mesh.object_ids == 3
    front = tall & (np.abs(v[:, 0] - 2.3) < 0.01)
    assert not seen[front & (v[:, 2] < 0.3)].any()
    assert seen[front & (v[:, 2] > 1.2)].mean() > 0.9
    back = tall & (np.abs(v[:, 0] - 2.7) < 0.01)
    assert not seen[back].any()                                  # faces away from the only viewpoint


def test_an_object_no_viewpoint_sees_is_kept_whole():
    # a small box inside a closed big one: a scan that lists an object saw some of it
    _, mesh = room(((2.0, 2.0, 0.5), (1.0, 1.0, 1.0)), ((2.0, 2.0, 0.2), (0.2, 0.2, 0.2)))
    seen = visible_vertices(mesh, np.array([[0.6, 0.6, 1.5]]), SPACING)
    inner, v = mesh.object_ids == 3, mesh.vertices
    outer_bottom = (mesh.object_ids == 2) & (v[:, 2] < 0.01) & (np.abs(v[:, :2] - 2) < 0.45).all(1)
    assert seen[inner].all() and outer_bottom.sum() > 20 and not seen[outer_bottom].any()


def test_keep_vertices_renumbers_faces_and_segments():
    _, mesh = room(((2.0, 2.0, 0.4), (0.6, 0.6, 0.8)))
    keep = (mesh.vertices[:, 2] > 0.05) | (mesh.vertices[:, 0] < 1)
    out = keep_vertices(mesh, keep)
    np.testing.assert_array_equal(out.vertices, mesh.vertices[keep])
    assert out.faces.max() < len(out.vertices) and len(out.faces) < len(mesh.faces)
    # every kept face is a face of the full mesh, mapped through the kept vertices
    full = {tuple(f) for f in np.flatnonzero(keep)[out.faces].tolist()}
    assert full <= {tuple(f) for f in mesh.faces.tolist()}
    assert np.array_equal(np.unique(out.segments), np.arange(out.segments.max() + 1))
    assert set(out.labels) == {1, 2}


def test_viewpoints_stand_clear_of_walls_and_tall_objects():
    objs, _ = room(((2.0, 2.0, 0.5), (2.0, 2.0, 1.0)))
    eyes = viewpoints(np.random.default_rng(3), 4.0, 4.0, objs, n=40)
    assert ((eyes[:, :2] >= WALL_CLEAR) & (eyes[:, :2] <= 4 - WALL_CLEAR)).all()
    assert ((eyes[:, 2] >= EYE_Z[0]) & (eyes[:, 2] <= EYE_Z[1])).all()
    inside = (np.abs(eyes[:, 0] - 2) < 1) & (np.abs(eyes[:, 1] - 2) < 1)
    assert not inside.any()


@pytest.fixture(scope="module")
def both_generators(tmp_path_factory):
    out = {}
    for g in (1, 2, 3, 4):
        root = tmp_path_factory.mktemp(f"gen{g}")
        make_samples(SampleConfig(out=str(root), scans=3, seed=4, density=0.2, generator=g, progress=False))
        out[g] = root
    return out


def test_generator_2_writes_fewer_vertices_and_the_same_annotation(both_generators):
    g1, g2 = both_generators[1], both_generators[2]
    for name in ("relationships_train.json", "relationships_validation.json", "oar_directional_rule.json"):
        assert (g1 / "3DSSG_subset" / name).read_bytes() == (g2 / "3DSSG_subset" / name).read_bytes()
    for scan in sorted(p.name for p in (g1 / "3RScan").iterdir() if p.is_dir()):
        n1 = len(read_ply(g1 / "3RScan" / scan / ALIGNED).vertices)
        n2 = len(read_ply(g2 / "3RScan" / scan / ALIGNED).vertices)
        assert n2 < n1
    for g, root in both_generators.items():
        assert json.loads((root / "3DSSG_subset" / "oar_samples.json").read_text())["generator"] == g


def test_generator_3_moves_only_floors_walls_and_ceilings(both_generators):
    """Its own random stream: the annotation is generator 2's byte for byte, and so is every vertex of the scans'
    other objects; a structure object's points get the real thickness (oar_samplegen.surfaces)."""
    g2, g3 = both_generators[2], both_generators[3]
    for name in ("relationships_train.json", "relationships_validation.json", "oar_directional_rule.json"):
        assert (g2 / "3DSSG_subset" / name).read_bytes() == (g3 / "3DSSG_subset" / name).read_bytes()
    moved = kept = 0
    for scan in sorted(p.name for p in (g2 / "3RScan").iterdir() if p.is_dir()):
        a, b = read_ply(g2 / "3RScan" / scan / ALIGNED), read_ply(g3 / "3RScan" / scan / ALIGNED)
        labels = {o["objectId"]: o["label"] for o in
                  json.loads((g2 / "3RScan" / scan / "semseg.v2.json").read_text())["segGroups"]}
        structure = np.array([labels.get(int(i), "") in STRUCTURE for i in a.object_ids])
        other_a = {tuple(v) for v in np.round(a.vertices[~structure], 5)}
        other_b = {tuple(v) for v, i in zip(np.round(b.vertices, 5), b.object_ids)
                   if labels.get(int(i), "") not in STRUCTURE}
        kept += len(other_a & other_b)
        moved += len(other_a ^ other_b)
        for oid in (i for i, label in labels.items() if label in STRUCTURE):
            pts = b.vertices[b.object_ids == oid].astype(np.float64)
            if len(pts) > 100:
                c = pts - pts.mean(0)
                assert 0.01 < np.sqrt(np.linalg.eigvalsh(c.T @ c / len(c))[0]) < 0.05, (scan, oid)
    assert kept > 1000 and moved <= 0.05 * kept  # occlusion by a moved wall may show or hide a few others


def test_generator_4_cuts_the_walls_of_generator_3s_rooms_into_pieces(both_generators):
    """The same rooms and objects (each scan's labels but the walls are generator 3's), their walls in more
    pieces, none shorter than MIN_PIECE, and every wall-floor row of the sub-graphs is "attached to"."""
    g3, g4 = both_generators[3], both_generators[4]
    walls3 = walls4 = 0
    for scan in sorted(p.name for p in (g3 / "3RScan").iterdir() if p.is_dir()):
        labels = [{o["objectId"]: o["label"] for o in json.loads((g / "3RScan" / scan / "semseg.v2.json")
                                                                  .read_text())["segGroups"]} for g in (g3, g4)]
        assert sorted(v for v in labels[0].values() if v != "wall") == \
            sorted(v for v in labels[1].values() if v != "wall")
        walls3 += sum(v == "wall" for v in labels[0].values())
        ply = read_ply(g4 / "3RScan" / scan / ALIGNED)
        for oid in (i for i, v in labels[1].items() if v == "wall"):
            walls4 += 1
            pts = ply.vertices[ply.object_ids == oid].astype(np.float64)
            c = pts[:, :2] - pts[:, :2].mean(0)
            along = c @ np.linalg.eigh(c.T @ c)[1][:, -1]
            assert np.ptp(along) >= MIN_PIECE - 0.05, (scan, oid)  # vertices keep a margin from the cut
    assert walls4 > walls3
    rows = [s for split in ("train", "validation")
            for s in json.loads((g4 / "3DSSG_subset" / f"relationships_{split}.json").read_text())["scans"]]
    floor_rows = [(s["objects"][str(a)], s["objects"][str(b)], p) for s in rows for a, b, _, p in s["relationships"]
                  if s["objects"][str(a)] == "wall" and s["objects"][str(b)] == "floor"]
    assert floor_rows and all(p == "attached to" for *_, p in floor_rows)


def test_wall_cuts_keep_the_given_cuts_and_no_piece_shorter_than_min_piece():
    rng = np.random.default_rng(0)
    assert cut([0.0, 4.0], 0.0, rng) == [0.0, 4.0]
    for rate in (0.5, 3.0, 20.0):
        cuts = cut([0.0, 2.5, 4.0], rate, rng)
        assert cuts[0] == 0.0 and cuts[-1] == 4.0 and 2.5 in cuts
        assert min(np.diff(cuts)) >= MIN_PIECE
    assert len(cut([0.0, 4.0], 20.0, rng)) > 10
    assert cut([0.0, 0.25], 50.0, rng) == [0.0, 0.25]  # too short to cut twice


def test_the_wall_below_a_window_becomes_a_piece_and_the_faces_keep_the_walls_area():
    scene = Scene(np.random.default_rng(0), 4.0, 3.0, 2.5, ceiling=False, wall_rng=np.random.default_rng(1))
    k, (u0, u1, oid) = 0, scene.segments[0][0]
    a, b = u0 + 0.2, min(u1 - 0.2, u0 + 1.2)
    before = sum(o.label == "wall" for o in scene.objects)
    scene.cut_below(k, a, b, 0.9)
    scene.cut_below(k, a, b, 0.9)  # the same opening twice cuts nothing more out of the face
    low = [p for p in scene.low_pieces[k] if p[0] == a]
    assert area(scene.wall_faces[oid]) == pytest.approx((u1 - u0) * 2.5 - (b - a) * 0.9)
    assert sum(o.label == "wall" for o in scene.objects) == before + 1 and len(low) == 1
    assert scene.wall_at(k, (a + b) / 2, 0.3) == low[0][3] and scene.wall_at(k, (a + b) / 2, 1.5) == oid
    assert scene.wall_at(k, (a + b) / 2) == oid
    assert subtract((0, 2, 0, 2), (0.5, 1, 0, 1)) == [(0, 0.5, 0, 2), (1, 2, 0, 2), (0.5, 1, 1, 2)]
    assert subtract((0, 2, 0, 2), (3, 4, 0, 1)) == [(0, 2, 0, 2)]


def test_roughen_moves_structure_along_its_normal_by_the_thickness():
    from oar_samplegen.surfaces import THICKNESS, roughen

    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(0, 4, (4000, 2)), np.zeros(4000)]
    wall = np.c_[rng.uniform(0, 4, 4000), np.full(4000, 2.0), rng.uniform(0, 2.5, 4000)]
    chair = rng.uniform(0, 1, (500, 3))
    v, ids = np.concatenate([floor, wall, chair]), np.repeat([1, 2, 3], [4000, 4000, 500])
    out = roughen(v, ids, {1: "floor", 2: "wall", 3: "chair"}, np.random.default_rng(1))
    d = out - v
    np.testing.assert_array_equal(d[ids == 3], 0)
    assert np.abs(d[ids == 1][:, :2]).max() < 1e-12 and np.abs(d[ids == 2][:, [0, 2]]).max() < 1e-12
    for k, axis in ((1, 2), (2, 1)):  # signed, along the floor's z and the wall's y
        assert 0.6 * THICKNESS < d[ids == k][:, axis].std() < 1.4 * THICKNESS
    np.testing.assert_array_equal(out, roughen(v, ids, {1: "floor", 2: "wall", 3: "chair"}, np.random.default_rng(1)))


def test_an_unknown_generator_is_refused():
    with pytest.raises(ValueError, match="generator"):
        SampleConfig(out="x", generator=5)


def test_generator_1_still_writes_the_shipped_samples_byte_for_byte(tmp_path):
    # samples/ was made by generator 1 (samples/README.md): the published benchmarks reproduce only if it is unchanged
    samples = Path(__file__).resolve().parents[2] / "samples"
    make_samples(SampleConfig(out=str(tmp_path), scans=12, seed=0, density=0.03, generator=1, progress=False))
    shipped = sorted(p.relative_to(samples) for p in samples.rglob("*") if p.is_file() and p.name != "README.md")
    assert len(shipped) > 40
    for rel in shipped:
        assert (tmp_path / rel).read_bytes() == (samples / rel).read_bytes(), rel
