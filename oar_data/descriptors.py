"""OAGE pair descriptors and the anchors' unified descriptor, from sampled object points.

All inputs are object points in one frame. Components (written down in docs/descriptors.md):
- per object: centroid μ (mean of points), σ (per-axis std), aabb extents l (max - min per axis);
  yaw-invariant statistics: σ1 ≥ σ2 (square roots of the eigenvalues of the xy covariance), σz, r_max (largest
  horizontal distance from the xy centroid), h (z extent); box lengths L1 = √12 σ1, L2 = √12 σ2, Lz = h give the
  yaw-invariant volume V = L1 L2 Lz and length L = max(L1, L2, Lz).
- η (6) = [log L1, log L2, log σz, log r_max, log h, σ2 / σ1].
- r^v = log(V_i / V_j), r^l = log(L_i / L_j).
- d_dep (7) = [Δx, Δy, cos φ, sin φ, Δz, r^v, r^l] with Δμ = μ_i - μ_j, φ = atan2(Δy, Δx).
- d_ind (17) = [ρ, d3D, Δz, r^v, r^l, η_i, η_j].
- d_uni (11) = [Δμ (3), σ_i - σ_j (3), log(l_i / l_j) (3), log(V^aabb_i / V^aabb_j), log(max l_i / max l_j)].
"""
from __future__ import annotations

import numpy as np

EPS = 1e-3  # metres: floor for lengths so flat objects (floor, walls, pictures) keep finite logs
D_IND, D_DEP, D_UNI, D_ETA = 17, 7, 11, 6
# The (x, y) component pairs of d_dep that turn with the frame: (Δx, Δy) and (cos φ, sin φ). Δz, r^v and r^l are
# yaw-invariant. A cardinal turn maps each pair by an integer rotation, so d_dep in frame θ + 90° is exactly
# d_dep in frame θ with those pairs rotated (what the lifted pathway relies on).
D_DEP_PLANAR = ((0, 1), (2, 3))


def object_stats(points: np.ndarray) -> dict[str, np.ndarray]:
    """points: (K, P, 3) -> dict of float64 arrays: mu, sigma, extent (K, 3); eta (K, 6); vol, length (K,)."""
    p = points.astype(np.float64)
    mu = p.mean(axis=1)
    c = p - mu[:, None]
    sigma = c.std(axis=1)
    extent = p.max(axis=1) - p.min(axis=1)
    cov = np.einsum("kpi,kpj->kij", c[..., :2], c[..., :2]) / p.shape[1]
    # Eigenvalues (not eigenvectors) of the xy covariance: stable even for round objects.
    tr, det = cov[:, 0, 0] + cov[:, 1, 1], cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
    disc = np.sqrt(np.maximum(tr**2 / 4 - det, 0.0))
    s1 = np.sqrt(np.maximum(tr / 2 + disc, 0.0))
    s2 = np.sqrt(np.maximum(tr / 2 - disc, 0.0))
    r_max = np.sqrt((c[..., :2] ** 2).sum(-1)).max(axis=1)
    h = extent[:, 2]
    l1, l2, lz = (np.maximum(v, EPS) for v in (np.sqrt(12.0) * s1, np.sqrt(12.0) * s2, h))
    eta = np.stack([np.log(l1), np.log(l2), np.log(np.maximum(sigma[:, 2], EPS)), np.log(np.maximum(r_max, EPS)),
                    np.log(lz), s2 / np.maximum(s1, 1e-12)], axis=1)
    return {"mu": mu, "sigma": sigma, "extent": extent, "eta": eta,
            "vol": l1 * l2 * lz, "length": np.maximum(np.maximum(l1, l2), lz)}


def all_pairs(k: int) -> np.ndarray:
    """(k (k - 1), 2) int64 ordered pairs i ≠ j, subject-major: (0,1), (0,2), …, (1,0), (1,2), …"""
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    mask = i != j
    return np.stack([i[mask], j[mask]], axis=1).astype(np.int64)


def _dep(stats: dict, edges: np.ndarray, rv: np.ndarray, rl: np.ndarray) -> np.ndarray:
    d = stats["mu"][edges[:, 0]] - stats["mu"][edges[:, 1]]
    rho = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(rho > 0, rho, 1.0)
    # Δx/ρ, Δy/ρ rather than cos(atan2(...)): equal, and exactly permuted by cardinal rotations.
    cos, sin = np.where(rho > 0, d[:, 0] / safe, 1.0), np.where(rho > 0, d[:, 1] / safe, 0.0)
    return np.stack([d[:, 0], d[:, 1], cos, sin, d[:, 2], rv, rl], axis=1)


def pair_descriptors(points: np.ndarray, edges: np.ndarray) -> dict[str, np.ndarray]:
    """points: (K, P, 3) one sub-graph's objects in one frame; edges: (E, 2) local (subject, object).

    Returns float32 d_ind (E, 17), d_dep (E, 7), d_uni (E, 11) and eta (K, 6).
    """
    st = object_stats(points)
    s, o = edges[:, 0], edges[:, 1]
    rv = np.log(st["vol"][s] / st["vol"][o])
    rl = np.log(st["length"][s] / st["length"][o])
    d = st["mu"][s] - st["mu"][o]
    rho = np.hypot(d[:, 0], d[:, 1])
    d_ind = np.concatenate([np.stack([rho, np.linalg.norm(d, axis=1), d[:, 2], rv, rl], axis=1),
                            st["eta"][s], st["eta"][o]], axis=1)
    ext = np.maximum(st["extent"], EPS)
    vol_aabb = ext.prod(axis=1)
    d_uni = np.concatenate([d, st["sigma"][s] - st["sigma"][o], np.log(ext[s] / ext[o]),
                            np.log(vol_aabb[s] / vol_aabb[o])[:, None],
                            np.log(ext[s].max(1) / ext[o].max(1))[:, None]], axis=1)
    f32 = np.float32
    return {"d_ind": d_ind.astype(f32), "d_dep": _dep(st, edges, rv, rl).astype(f32),
            "d_uni": d_uni.astype(f32), "eta": st["eta"].astype(f32)}
