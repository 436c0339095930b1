import numpy as np

from oar_data.descriptors import all_pairs, pair_descriptors
from oar_data.frames import CARDINAL, rotate_points


def scene(seed=0, k=5, p=128):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-2, 2, (k, 1, 3))
    return (centres + rng.normal(0, 0.3, (k, p, 3)) * rng.uniform(0.2, 1, (k, 1, 3))).astype(np.float32)


def test_all_pairs_subject_major():
    assert all_pairs(3).tolist() == [[0, 1], [0, 2], [1, 0], [1, 2], [2, 0], [2, 1]]


def test_d_ind_identical_in_every_cardinal_frame():
    pts = scene()
    e = all_pairs(len(pts))
    ref = pair_descriptors(pts, e)["d_ind"]
    for t in CARDINAL:
        assert np.array_equal(pair_descriptors(rotate_points(pts, t), e)["d_ind"], ref)


def test_d_ind_invariant_under_any_yaw():
    pts = scene(1)
    e = all_pairs(len(pts))
    ref = pair_descriptors(pts, e)["d_ind"]
    assert np.abs(pair_descriptors(rotate_points(pts, 37.0), e)["d_ind"] - ref).max() < 1e-4


def test_d_dep_at_theta_is_the_rotated_scene_descriptor():
    pts = scene(2)
    e = all_pairs(len(pts))
    d0 = pair_descriptors(pts, e)["d_dep"]
    d90 = pair_descriptors(rotate_points(pts, 90), e)["d_dep"]
    # (Δx, Δy) -> (-Δy, Δx), (cos φ, sin φ) likewise; Δz, r^v, r^l unchanged.
    assert np.allclose(d90[:, 0], -d0[:, 1]) and np.allclose(d90[:, 1], d0[:, 0])
    assert np.allclose(d90[:, 2], -d0[:, 3]) and np.allclose(d90[:, 3], d0[:, 2])
    assert np.array_equal(d90[:, 4:], d0[:, 4:])
    assert not np.allclose(d90, d0)


def test_literal_two_boxes():
    a = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 2]], np.float32)  # μ = (1, 1, 0.5)
    b = a + np.float32([3, 4, 0])                                          # μ = (4, 5, 0.5)
    d = pair_descriptors(np.stack([a, b]), np.array([[0, 1]]))
    assert np.allclose(d["d_dep"][0, :5], [-3, -4, -0.6, -0.8, 0])
    assert np.allclose(d["d_ind"][0, :3], [5, 5, 0])
    assert np.allclose(d["d_dep"][0, 5:], 0, atol=1e-6)  # same shape: log ratios 0
    assert np.allclose(d["d_uni"][0, :3], [-3, -4, 0]) and np.allclose(d["d_uni"][0, 3:], 0, atol=1e-6)


def test_shapes():
    d = pair_descriptors(scene(3, k=4), all_pairs(4))
    assert d["d_ind"].shape == (12, 17) and d["d_dep"].shape == (12, 7) and d["d_uni"].shape == (12, 11)
    assert d["eta"].shape == (4, 6) and all(v.dtype == np.float32 for v in d.values())
