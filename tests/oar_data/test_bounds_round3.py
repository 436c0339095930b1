"""Issue 36 item 11, the remaining readers: the coordinate bound of oar_data.ply (±MAX_COORD, where float32's
spacing passes the 1 mm sampling scale) applied to meshes read by trimesh (OBJ, GLB, ...) and to ScanNet scenes
(their mesh and their axisAlignment), each error naming the file, the vertex or line, and the range expected."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from oar_data.errors import JSONFormatError, NonFiniteError
from oar_data.mesh import read_mesh
from oar_data.ply import MAX_COORD
from oar_data.scannet import read_alignment, read_scene

RANGE = "coordinates within ±16384 m: beyond, the float32 spacing of the stored points exceeds the sampling scale"
SQUARE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.5]])
FACES = np.array([[0, 1, 2], [0, 2, 3]])


# ----------------------------------------------------------------------------------------------- meshes (trimesh)
def write_obj(path: Path, vertices, faces=FACES) -> Path:
    # repr keeps every digit: 1e39 must reach trimesh as written, not rounded to something else.
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, np.float64).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_mesh_within_the_bound_reads_as_float32(tmp_path):
    v = SQUARE.copy()
    v[2] = [MAX_COORD - 1, -(MAX_COORD - 1), 3.25]  # far, yet inside: kept
    vertices, faces = read_mesh(write_obj(tmp_path / "room.obj", v))
    assert vertices.dtype == np.float32 and np.array_equal(vertices, v.astype(np.float32))
    assert faces.tolist() == FACES.tolist()


@pytest.mark.parametrize("far", [1e20, -3e5, MAX_COORD, -MAX_COORD, 1e39])
def test_an_obj_vertex_beyond_the_bound_is_named(tmp_path, far):
    v = SQUARE.copy()
    v[2, 1] = far
    path = write_obj(tmp_path / "room.obj", v)
    with pytest.raises(NonFiniteError, match=re.escape(str(path))) as e:
        read_mesh(path)
    # 1e39 is beyond float32 too: named with its value by the bound, not as an inf the cast would have made.
    assert f"vertex 2 coordinates [1.0, {far!r}, 0.0]" in str(e.value) and RANGE in str(e.value), str(e.value)


def test_a_glb_whose_node_moves_the_mesh_to_1e20_is_refused(tmp_path):
    import trimesh

    # Every vertex of the file is small; the scene graph's transform puts the mesh at 1e20 m, where float32 keeps
    # one x for all of it. The bound applies to the vertices as placed.
    scene = trimesh.Scene()
    move = np.eye(4)
    move[0, 3] = 1e20
    scene.add_geometry(trimesh.Trimesh(SQUARE, FACES, process=False), transform=move)
    path = tmp_path / "room.glb"
    path.write_bytes(scene.export(file_type="glb"))
    with pytest.raises(NonFiniteError, match=re.escape(str(path))) as e:
        read_mesh(path)
    assert "vertex 0 coordinates [1e+20, 0.0, 0.0]" in str(e.value) and RANGE in str(e.value)


def test_a_point_cloud_ply_in_micrometres_is_refused(tmp_path):
    # A PLY without 3RScan's objectId goes through trimesh: a room in micrometres lies far beyond the bound.
    v = SQUARE * 1e6 + [3e6, 0.0, 0.0]
    head = f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
    path = tmp_path / "cloud.ply"
    path.write_text(head + "end_header\n" + "".join(f"{x} {y} {z}\n" for x, y, z in v))
    with pytest.raises(NonFiniteError, match=re.escape(str(path))) as e:
        read_mesh(path)
    assert "vertex 0 coordinates [3000000.0, 0.0, 0.0]" in str(e.value) and RANGE in str(e.value)


# ----------------------------------------------------------------------------------------------- ScanNet scenes
SCENE = "scene0007_00"


def scannet_ply(vertices, faces=FACES, ascii_doubles: bool = False) -> bytes:
    """ScanNet's mesh layout (x y z, red green blue alpha, triangles as 'list uchar int'); ``ascii_doubles``: an
    ASCII file whose coordinates are doubles, as some converters write."""
    n, m = len(vertices), len(faces)
    kind = "double" if ascii_doubles else "float"
    head = (f"ply\nformat {'ascii' if ascii_doubles else 'binary_little_endian'} 1.0\nelement vertex {n}\n"
            + "".join(f"property {kind} {c}\n" for c in "xyz")
            + "".join(f"property uchar {c}\n" for c in ("red", "green", "blue", "alpha"))
            + f"element face {m}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    if ascii_doubles:
        rows = "".join(f"{x!r} {y!r} {z!r} 10 20 30 255\n" for x, y, z in np.asarray(vertices).tolist())
        return head + (rows + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)).encode()
    v = np.zeros(n, [("xyz", "<f4", 3), ("rgba", "u1", 4)])
    v["xyz"], v["rgba"] = vertices, 200
    f = np.zeros(m, [("n", "u1"), ("v", "<i4", 3)])
    f["n"], f["v"] = 3, faces
    return head + v.tobytes() + f.tobytes()


def write_scene(root: Path, vertices=SQUARE, alignment: np.ndarray | None = None, **ply) -> Path:
    """A two-object ScanNet scene folder: vertices 0, 1 one segment (a chair), 2, 3 another (a table)."""
    folder = root / SCENE
    folder.mkdir()
    (folder / f"{SCENE}_vh_clean_2.ply").write_bytes(scannet_ply(vertices, **ply))
    (folder / f"{SCENE}_vh_clean_2.0.010000.segs.json").write_text(json.dumps({"segIndices": [0, 0, 1, 1]}))
    (folder / f"{SCENE}.aggregation.json").write_text(json.dumps({"segGroups": [
        {"objectId": 0, "label": "chair", "segments": [0]}, {"objectId": 1, "label": "table", "segments": [1]}]}))
    if alignment is not None:
        rows = " ".join(f"{x!r}" for x in np.asarray(alignment, np.float64).ravel().tolist())
        (folder / f"{SCENE}.txt").write_text(f"sceneType = Office\naxisAlignment = {rows}\n")
    return folder


def shift(x: float, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = x, y, z
    return m


def test_a_scene_within_the_bound_is_aligned(tmp_path):
    folder = write_scene(tmp_path, alignment=shift(100.0, -20.0))
    scene = read_scene(folder, SCENE)
    assert np.array_equal(scene.vertices, (SQUARE + [100.0, -20.0, 0.0]).astype(np.float32))
    assert scene.object_ids.tolist() == [1, 1, 2, 2]


@pytest.mark.parametrize("far", [1e20, -3e5, MAX_COORD])
def test_a_scannet_mesh_vertex_beyond_the_bound_is_named(tmp_path, far):
    v = SQUARE.copy()
    v[3, 2] = far
    folder = write_scene(tmp_path, v)
    with pytest.raises(NonFiniteError, match=re.escape(str(folder / f"{SCENE}_vh_clean_2.ply"))) as e:
        read_scene(folder, SCENE)
    assert f"vertex 3 coordinates [0.0, 1.0, {float(np.float32(far))!r}]" in str(e.value) and RANGE in str(e.value)


def test_a_scannet_mesh_of_doubles_at_1e39_is_named_by_the_bound(tmp_path):
    # Beyond float32: without the check before the cast it would be "inf", and the reason lost.
    v = SQUARE.copy()
    v[1, 0] = 1e39
    folder = write_scene(tmp_path, v, ascii_doubles=True)
    with pytest.raises(NonFiniteError, match=re.escape(str(folder / f"{SCENE}_vh_clean_2.ply"))) as e:
        read_scene(folder, SCENE)
    assert "vertex 1 coordinates [1e+39, 0.0, 0.0]" in str(e.value) and RANGE in str(e.value)


@pytest.mark.parametrize("x", [1e20, -MAX_COORD, 2e4])
def test_an_axis_alignment_translating_beyond_the_bound_names_the_txt_line(tmp_path, x):
    folder = write_scene(tmp_path, alignment=shift(x))
    txt = folder / f"{SCENE}.txt"
    with pytest.raises(JSONFormatError, match=re.escape(str(txt))) as e:
        read_alignment(txt)
    assert f"line 2 axisAlignment: translation [{x!r}, 0.0, 0.0] m" in str(e.value) and RANGE in str(e.value)
    with pytest.raises(JSONFormatError, match=re.escape(str(txt))):  # and the scene fails before its mesh is read
        read_scene(folder, SCENE)


def test_an_alignment_that_moves_a_vertex_past_the_bound_blames_the_txt(tmp_path):
    # Both within range alone: the translation 16000 m and the vertex at 1000 m add up to 17000 m.
    v = SQUARE.copy()
    v[2] = [1000.0, 1.0, 0.0]
    folder = write_scene(tmp_path, v, alignment=shift(16000.0))
    with pytest.raises(JSONFormatError, match=re.escape(str(folder / f"{SCENE}.txt"))) as e:
        read_scene(folder, SCENE)
    assert (f"axisAlignment (applied to {SCENE}_vh_clean_2.ply) moves vertex 2 to [17000.0, 1.0, 0.0]"
            in str(e.value)) and "a transform that keeps the scan's " + RANGE in str(e.value), str(e.value)


def test_an_alignment_turn_that_moves_a_vertex_past_the_bound_is_refused(tmp_path):
    # A 45° turn of a vertex at (12000, 12000) puts it at x = 0, y = 16970 m: past the bound by the rotation only.
    a = np.radians(45.0)
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    v = SQUARE.copy()
    v[1] = [12000.0, 12000.0, 0.0]
    folder = write_scene(tmp_path, v, alignment=turn)
    with pytest.raises(JSONFormatError, match=re.escape(str(folder / f"{SCENE}.txt"))) as e:
        read_scene(folder, SCENE)
    assert "moves vertex 1 to" in str(e.value) and RANGE in str(e.value)
