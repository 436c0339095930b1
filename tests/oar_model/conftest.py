"""Random-batch builder and rotation helpers for the model tests.

Batches follow the shard reader's layout (all objects of B sub-graphs concatenated, all ordered pairs i != j
within each sub-graph). Points are anisotropic blobs at random scene positions; descriptor *values* are random
(their geometry is tested in tests/oar_data), only their shapes and magnitudes matter here.
"""
from __future__ import annotations

import math

import pytest
import torch

from oar_data.descriptors import D_DEP, D_IND, D_UNI
from oar_data.frames import rotate_points

# The model sizes of the unit tests on random batches (their points: random_batch's default 32 per object).
SMALL = {"hidden": 32, "n_points": 32, "fsoe_patches": 8, "fsoe_k": 8, "fsoe_dim": 32, "gnn_heads": 4}


def random_batch(n_graphs: int = 2, n_objects: int = 4, n_points: int = 32, seed: int = 0,
                 n_classes: int = 160, n_predicates: int = 26) -> dict[str, torch.Tensor]:
    """B = n_graphs sub-graphs of n_objects objects each: K = B * n_objects, E = B * n * (n - 1)."""
    gen = torch.Generator().manual_seed(seed)
    n_obj = n_graphs * n_objects
    extent = 0.1 + torch.rand(n_obj, 1, 3, generator=gen)
    floor_xy = 6 * torch.rand(n_obj, 1, 2, generator=gen) - 3
    location = torch.cat([floor_xy, 2 * torch.rand(n_obj, 1, 1, generator=gen)], dim=-1)
    points = torch.randn(n_obj, n_points, 3, generator=gen) * extent + location
    obj_batch = torch.arange(n_graphs).repeat_interleave(n_objects)
    local = torch.tensor([(i, j) for i in range(n_objects) for j in range(n_objects) if i != j], dtype=torch.int64)
    offsets = (torch.arange(n_graphs) * n_objects).repeat_interleave(local.shape[0])
    edge_index = (local.repeat(n_graphs, 1) + offsets[:, None]).T.contiguous()
    n_edges = edge_index.shape[1]
    return {
        "points": points.float(),
        "obj_batch": obj_batch,
        "edge_index": edge_index,
        "edge_batch": obj_batch[edge_index[0]],
        "d_ind": torch.randn(n_edges, D_IND, generator=gen),
        "d_dep": torch.randn(n_edges, D_DEP, generator=gen),
        "d_uni": torch.randn(n_edges, D_UNI, generator=gen),
        "obj_labels": torch.randint(0, n_classes, (n_obj,), generator=gen),
        "rel_labels": (torch.rand(n_edges, n_predicates, generator=gen) < 0.15).float(),
    }


def yaw(points: torch.Tensor, degrees: float) -> torch.Tensor:
    """Rotate (..., 3) points about +z as the data pipeline does (oar_data.frames.rotate_points: cardinal angles
    exact coordinate swaps)."""
    return torch.from_numpy(rotate_points(points.detach().numpy(), degrees))


def tilt(points: torch.Tensor, degrees: float) -> torch.Tensor:
    """Rotate (..., 3) points about +x (a change of the vertical axis)."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    x, y, z = points.unbind(-1)
    return torch.stack([x, c * y - s * z, s * y + c * z], dim=-1)


@pytest.fixture
def single_thread():
    """Run a test with one intra-op thread: these tensors are tiny, and with other processes on the 2 cores
    two spinning OpenMP threads made a 100-step loop 20x slower (34 s instead of 1.7 s)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def make_batch():
    return random_batch


@pytest.fixture
def rotate_yaw():
    return yaw


@pytest.fixture
def rotate_tilt():
    return tilt
