"""Generator 3: floors, walls and ceilings as a real reconstruction leaves them, not as exact planes.

A generated structure surface is a plane with the 2 mm vertex noise every object gets (oar_samplegen.meshing), so
the points a model reads of it are about 1.4 mm thick; the real dev set's are 22-30 mm thick (the smallest
principal standard deviation of an object's points: floors 22, walls 24, ceilings 30 mm, medians;
docs/sample-statistics.md). A scanner's fused surface drifts over metres and is rough over centimetres, so each
structure object's vertices are moved along its own thin axis by a smooth field (a few plane waves of metre
wavelengths) plus a rough one, together of THICKNESS standard deviation. The plane fitted to an object's points
takes up part of the smooth field, so THICKNESS is larger than the thickness it gives. The displacement comes from
its own random stream, so the rooms, the objects and every other draw of generator 2 stay as they were.
"""
from __future__ import annotations

import numpy as np

STRUCTURE = ("floor", "wall", "ceiling")
THICKNESS = 0.035  # metres: gives the points the real structure objects' median thickness (docs/sample-statistics.md)
WAVE_SHARE = 0.7  # of the variance in the smooth field (drift over metres), the rest rough (centimetres)
WAVES = 3
WAVELENGTH_M = (1.0, 4.0)
# Streams of oar_samplegen.plan.env_rng per scan k of an environment: scan k builds with stream k, its surfaces
# with SURFACE_STREAM + k (environments have far fewer scans than this).
SURFACE_STREAM = 1 << 20


def thin_axis(v: np.ndarray) -> np.ndarray:
    """(3,) unit normal of the best-fitting plane of the vertices (the covariance's smallest eigenvector)."""
    c = v - v.mean(0)
    return np.linalg.eigh(c.T @ c)[1][:, 0]


def displacement(v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N,) metres along the thin axis for the vertices v (N, 3) of one structure object: zero mean, variance
    THICKNESS² (WAVE_SHARE of it smooth)."""
    k = rng.normal(size=(WAVES, 3))
    k *= (2 * np.pi / rng.uniform(*WAVELENGTH_M, WAVES) / np.linalg.norm(k, axis=1))[:, None]
    phase = rng.uniform(0, 2 * np.pi, WAVES)
    wave = np.sin(v @ k.T + phase).sum(1) * np.sqrt(2.0 / WAVES)  # unit variance over a surface of many waves
    rough = rng.normal(size=len(v))
    return THICKNESS * (np.sqrt(WAVE_SHARE) * wave + np.sqrt(1 - WAVE_SHARE) * rough)


def roughen(vertices: np.ndarray, ids: np.ndarray, labels: dict[int, str], rng: np.random.Generator) -> np.ndarray:
    """vertices (N, 3) room frame with each structure object's (``ids`` (N,) objectIds, ``labels`` objectId ->
    label) moved along its thin axis by ``displacement``; a copy, other objects' vertices unchanged."""
    out = vertices.copy()
    for oid in sorted(o for o, label in labels.items() if label in STRUCTURE):
        rows = np.flatnonzero(ids == oid)
        if len(rows) < 3:
            continue
        v = vertices[rows]
        out[rows] += displacement(v, rng)[:, None] * thin_axis(v)[None, :]
    return out
