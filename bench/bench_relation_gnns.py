"""How much could batching the two relation GNNs save? An upper bound, measured on the paper batch.

OAR runs two relation GNNs of the same shape (observer-independent and -dependent pathways) on the same graph.
Running them as one batched GNN (stacked weights) would halve their kernel count but not their FLOPs. This script
times forward + backward of the two GNNs as the model runs them, against ONE GNN over both edge sets at once
(2E edges, the node part once): the same edge FLOPs in half the kernels, so the most that batching could save.

    PYTHONPATH=. python bench/bench_relation_gnns.py [--threads 1] [--rounds 3]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_precision import seconds  # noqa: E402

from oar_model import ModelConfig  # noqa: E402
from oar_model.graph import RelationGNN  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ModelConfig()
    graphs, objects = 8, 9  # bench_model.py's paper batch: 72 objects, 576 directed edges
    pairs = [(g * objects + i, g * objects + j) for g in range(graphs)
             for i in range(objects) for j in range(objects) if i != j]
    src, dst = torch.tensor(pairs, dtype=torch.int64).T
    ind, dep = RelationGNN(cfg.hidden, cfg.gnn_heads), RelationGNN(cfg.hidden, cfg.gnn_heads)
    h = torch.randn(graphs * objects, cfg.hidden, requires_grad=True)
    e_ind, e_dep = (torch.randn(len(pairs), cfg.hidden, requires_grad=True) for _ in range(2))
    both_src, both_dst = torch.cat([src, src]), torch.cat([dst, dst])

    def two():
        _, z_ind = ind(h, e_ind, src, dst)
        _, z_dep = dep(h, e_dep, src, dst)
        (z_ind.sum() + z_dep.sum()).backward()

    def one_over_both():
        _, z = ind(h, torch.cat([e_ind, e_dep]), both_src, both_dst)
        z.sum().backward()

    for r in range(args.rounds):
        a, b = seconds(two, 15), seconds(one_over_both, 15)
        print(f"round {r + 1}: two relation GNNs {a * 1e3:.1f} ms, one over both edge sets {b * 1e3:.1f} ms "
              f"(forward + backward, {args.threads} thread(s)): batching saves at most {(a - b) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
