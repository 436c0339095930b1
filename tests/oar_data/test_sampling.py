import os

import numpy as np

from oar_data.convert import process_peak_rss_mb
from oar_data.sampling import face_areas, faces_by_object, object_rng, sample_object, sample_surface

# Two objects: a unit right triangle (object 1, area 0.5) and a 3 x 1 rectangle split in two (object 2, area 3).
VERTICES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                     [5, 0, 1], [8, 0, 1], [8, 1, 1], [5, 1, 1]], np.float32)
OBJECT_IDS = np.array([1, 1, 1, 2, 2, 2, 2], np.uint16)
FACES = np.array([[0, 1, 2], [3, 4, 5], [3, 5, 6], [2, 3, 4]])  # the last one mixes objects 1 and 2


def test_face_areas_literal():
    assert face_areas(VERTICES, FACES[:3]).tolist() == [0.5, 1.5, 1.5]


def test_faces_grouped_by_object_and_mixed_faces_dropped():
    groups = faces_by_object(OBJECT_IDS, FACES, VERTICES)
    assert sorted(groups) == [1, 2]
    assert groups[1][0].tolist() == [[0, 1, 2]] and groups[1][1].tolist() == [0.5]
    assert groups[2][0].tolist() == [[3, 4, 5], [3, 5, 6]] and groups[2][1].tolist() == [1.5, 1.5]
    assert faces_by_object(OBJECT_IDS, FACES)[2][1] is None  # no vertices given: no areas
    assert faces_by_object(OBJECT_IDS, np.zeros((0, 3), np.int64)) == {}
    only = faces_by_object(OBJECT_IDS, FACES, VERTICES, wanted=[2, 99])  # the same arrays for the wanted object
    assert list(only) == [2] and all(np.array_equal(a, b) for a, b in zip(only[2], groups[2]))


def test_surface_points_lie_on_the_triangles():
    pts = sample_surface(VERTICES, FACES[1:3], 500, np.random.default_rng(0))
    assert pts.shape == (500, 3) and pts.dtype == np.float32
    assert np.all(pts[:, 2] == 1) and pts[:, 0].min() >= 5 and pts[:, 0].max() <= 8
    assert pts[:, 1].min() >= 0 and pts[:, 1].max() <= 1


def test_sampling_is_area_weighted():
    # Object 1's triangle (area 0.5) against a triangle of area 1.5: a quarter of the points on the first.
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    pts = sample_surface(VERTICES, faces, 20000, np.random.default_rng(0))
    share = float((pts[:, 0] <= 1).mean())
    assert abs(share - 0.25) < 0.015


def test_given_areas_give_the_same_points_as_computed_ones():
    f, area = faces_by_object(OBJECT_IDS, FACES, VERTICES)[2]
    a = sample_surface(VERTICES, f, 64, np.random.default_rng(3))
    b = sample_surface(VERTICES, f, 64, np.random.default_rng(3), area)
    assert np.array_equal(a, b)


def test_zero_area_faces_fall_back_to_vertices():
    flat = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32)  # collinear: area 0
    pts = sample_object(flat, np.arange(3), np.array([[0, 1, 2]]), 5, np.random.default_rng(0))
    assert pts.shape == (5, 3) and set(map(tuple, pts.tolist())) <= {(0, 0, 0), (1, 0, 0), (2, 0, 0)}
    assert pts[:3].tolist() == flat.tolist()  # fewer vertices than points: all of them, then repeats


def test_vertex_sampling_without_replacement_when_enough():
    pts = sample_object(VERTICES, np.arange(7), None, 4, np.random.default_rng(0))
    assert len({tuple(p) for p in pts.tolist()}) == 4


def test_object_rng_depends_on_seed_scan_and_instance_only():
    draw = lambda *k: object_rng(*k).random(3).tolist()  # noqa: E731
    assert draw(0, "scan-a", 1) == draw(0, "scan-a", 1)
    assert len({tuple(draw(0, "scan-a", 1)), tuple(draw(1, "scan-a", 1)), tuple(draw(0, "scan-b", 1)),
                tuple(draw(0, "scan-a", 2))}) == 4


def test_peak_rss_covers_a_large_touched_allocation():
    block = np.ones(256 * 2**20 // 8)  # 256 MiB, every page written
    pages = int(open("/proc/self/statm").read().split()[1])  # resident pages now (Linux)
    resident_mb = pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    assert block[-1] == 1.0 and resident_mb > 256
    assert process_peak_rss_mb() >= resident_mb - 1
