"""What the bench scripts share: the paper batch, timing, the machine's matmul throughput and fresh-process runs.

The scripts run with the installed package (`pip install -e .`): ``python bench/<script>.py`` from anywhere; this
module is found beside them. They time the product's own code (``pipelines.train.train_step`` for a training
step), so a figure is a figure of `oar`, not of a copy.
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import time

EPOCH_SUBGRAPHS = 4000  # about the real 3DSSG train split: what an epoch projection multiplies by
PAPER_BATCH = 8         # sub-graphs per batch, as the paper and `oar train`


def paper_batch(n_graphs: int = PAPER_BATCH, n_objects: int = 9, n_points: int = 128, seed: int = 0) -> dict:
    """A training batch of the paper's size: 8 sub-graphs x 9 objects = 72 objects, 576 directed edges; random
    blobs, descriptors of the shard widths and labels of the real vocabulary's sizes."""
    import torch

    from oar_data.descriptors import D_DEP, D_IND, D_UNI
    from oar_data.vocab import N_CLASSES, N_PREDICATES

    gen = torch.Generator().manual_seed(seed)
    k = n_graphs * n_objects
    points = torch.randn(k, n_points, 3, generator=gen) * (0.1 + torch.rand(k, 1, 3, generator=gen))
    points = points + 3 * torch.randn(k, 1, 3, generator=gen)
    pairs = [(g * n_objects + i, g * n_objects + j) for g in range(n_graphs)
             for i in range(n_objects) for j in range(n_objects) if i != j]
    edge_index = torch.tensor(pairs, dtype=torch.int64).T.contiguous()
    e = edge_index.shape[1]
    obj_batch = torch.arange(n_graphs).repeat_interleave(n_objects)
    return {"points": points, "obj_batch": obj_batch, "edge_index": edge_index, "edge_batch": obj_batch[edge_index[0]],
            "d_ind": torch.randn(e, D_IND, generator=gen), "d_dep": torch.randn(e, D_DEP, generator=gen),
            "d_uni": torch.randn(e, D_UNI, generator=gen),
            "obj_labels": torch.randint(0, N_CLASSES, (k,), generator=gen),
            "rel_labels": (torch.rand(e, N_PREDICATES, generator=gen) < 0.1).float()}


def times(fn, repeats: int, warmup: int = 2) -> list[float]:
    """Seconds of each of ``repeats`` calls of fn, after ``warmup`` calls that are not timed."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def seconds(fn, repeats: int, warmup: int = 2) -> float:
    """Median seconds of ``repeats`` calls of fn (the median: other processes on a shared machine inflate single
    calls)."""
    return statistics.median(times(fn, repeats, warmup))


def matmul_flops_per_s(m: int, k: int, n: int, repeats: int = 30) -> float:
    """Best fp32 FLOP/s of an (m x k) @ (k x n) product (the machine's throughput, not a typical call)."""
    import torch

    a, b = torch.randn(m, k), torch.randn(k, n)
    return 2 * m * k * n / min(times(lambda: a @ b, repeats, warmup=3))


def fresh_process(args: list[str], env: dict | None = None) -> str:
    """Run ``python ARGS`` in a new interpreter (a setting read once at start-up, a clean heap) and return its
    stdout; a failing child raises with its stderr."""
    res = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"python {' '.join(args)[:200]}: exit {res.returncode}\n{res.stderr[-2000:]}")
    return res.stdout
