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

from bench_model import paper_batch  # noqa: E402
from bench_precision import seconds  # noqa: E402

from oar_model import ModelConfig, build_model  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ModelConfig()
    model, batch = build_model(cfg), paper_batch()  # the model's own two GNNs; 72 objects, 576 directed edges
    ind, dep = model.gnn_ind, model.gnn_dep
    src, dst = batch["edge_index"]
    h = torch.randn(len(batch["obj_batch"]), cfg.hidden, requires_grad=True)
    e_ind, e_dep = (torch.randn(len(src), cfg.hidden, requires_grad=True) for _ in range(2))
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
