"""How long walls are, and what a model calls a short one: the measurement behind generator 4.

    python bench/analyses/short_walls.py --set "generator 3=B3-shards" --set "real dev=DEV-shards" \
        [--crop-shards B3-shards --checkpoint runs/A/best.pt ...] [--out FILE.md]

Lengths: for every distinct wall (scan, object id) of each SET (`oar preprocess` output, every split), the
larger horizontal side of the box of its sampled points (``oar_data.descriptors``), as quantiles and the share
shorter than SHORT_M. A real 3RScan wall often comes in pieces; a generated wall before generator 4 is one or
two pieces per side.

Crops (with ``--checkpoint``): every wall of the validation split of ``--crop-shards`` is cut to a window of L
metres along its length (its points redrawn from those inside, JITTER_M of noise, the pair descriptors
recomputed), and each checkpoint's object prediction for it is counted: how often it still says "wall", and
what it says instead. If the share falls at lengths that real walls often have, whole generated walls taught
the model that a wall is long. Figures on generated shards are figures of the generator.
"""
from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from oar_data.descriptors import object_stats, pair_descriptors
from oar_data.schema import SPLITS
from oar_data.stream import ShardSet

SHORT_M = 1.2
QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
CROPS_M = (None, 2.0, 1.0, 0.5, 0.2)  # None: the walls as they are
JITTER_M = 0.005


def wall_lengths(root: str) -> np.ndarray:
    """(W,) metres: each distinct wall's larger horizontal box side, over the sub-graphs of every split."""
    seen, out = set(), []
    for split in SPLITS:
        shardset = ShardSet(root, split)
        wall = shardset.manifest["classes"].index("wall")
        out += _lengths(shardset, wall, seen)
    return np.asarray(out)


def _lengths(shardset: ShardSet, wall: int, seen: set) -> list[float]:
    out = []
    for k in range(len(shardset)):
        item = shardset.item(k)
        for j in np.flatnonzero(np.asarray(item["obj_labels"]) == wall):
            key = (item["scan"], int(item["object_ids"][j]))
            if key not in seen:
                seen.add(key)
                eta = object_stats(np.asarray(item["points"][j:j + 1]))["eta"][0]
                out.append(float(np.exp(max(eta[0], eta[1]))))
    return out


def crop_walls(item: dict, wall: int, length: float | None, rng: np.random.Generator) -> dict:
    """``item`` with each wall's points redrawn from a window of ``length`` metres along its main horizontal axis,
    around one of its points (None or a wall no longer than that: unchanged), and the descriptors recomputed."""
    points = np.array(item["points"], np.float64)
    for j in np.flatnonzero(np.asarray(item["obj_labels"]) == wall):
        p = points[j]
        c = p[:, :2] - p[:, :2].mean(0)
        t = c @ np.linalg.eigh(c.T @ c)[1][:, -1]
        if length is None or np.ptp(t) <= length:
            continue
        # a window around one of its points: a partly seen wall's points may leave gaps longer than the window
        start = np.clip(t[rng.integers(len(t))] - length / 2, t.min(), t.max() - length)
        inside = np.flatnonzero((t >= start) & (t <= start + length))
        points[j] = p[rng.choice(inside, len(p))] + rng.normal(0.0, JITTER_M, p.shape)
    points = points.astype(np.float32)
    d = pair_descriptors(points, item["edges"])
    return item | {"points": points, "d_ind": d["d_ind"], "d_dep": d["d_dep"], "d_uni": d["d_uni"]}


class CroppedWalls:
    """A ShardSet's items with their walls cropped (``crop_walls``), for pipelines.graphs.predict_shards; each
    item's draw is seeded by its index, so every checkpoint sees the same crops."""

    def __init__(self, shardset: ShardSet, length: float | None, seed: int = 0):
        self.shardset, self.length, self.seed = shardset, length, seed
        self.predicates = shardset.predicates
        self.wall = shardset.manifest["classes"].index("wall")

    def __len__(self) -> int:
        return len(self.shardset)

    def items(self, idx, theta=0):
        return [crop_walls(item, self.wall, self.length, np.random.default_rng([self.seed, k]))
                for k, item in zip(idx, self.shardset.items(idx, theta))]


def crop_recall(model, shardset: ShardSet, length: float | None) -> tuple[float, Counter]:
    """(share of the cropped walls predicted "wall", Counter of the classes said instead)."""
    from pipelines.graphs.predict_shards import predict_items

    classes = shardset.manifest["classes"]
    wall = classes.index("wall")
    hit = total = 0
    instead: Counter = Counter()
    for item in predict_items(model, CroppedWalls(shardset, length)):
        is_wall = np.asarray(item["gt_obj"]) == wall
        said = item["obj_probs"].argmax(1)[is_wall]
        hit += int((said == wall).sum())
        total += int(is_wall.sum())
        instead.update(classes[c] for c in said[said != wall])
    return hit / max(total, 1), instead


def length_table(sets: dict[str, np.ndarray]) -> list[str]:
    head = " | ".join(f"{int(q * 100)} %" for q in QUANTILES)
    lines = [f"| set | walls | {head} | shorter than {SHORT_M} m |", "|---|---|" + "---|" * len(QUANTILES) + "---|"]
    for name, lengths in sets.items():
        qs = " | ".join(f"{v:.2f}" for v in np.quantile(lengths, QUANTILES))
        lines.append(f"| {name} | {len(lengths)} | {qs} | {100 * (lengths < SHORT_M).mean():.0f} % |")
    return lines


def crop_table(rows: list[tuple[str, str, float, Counter]]) -> list[str]:
    lines = ["| walls cut to | checkpoint | called a wall | called instead (most often) |", "|---|---|---|---|"]
    for length, name, recall, instead in rows:
        said = ", ".join(f"{c} {n}" for c, n in instead.most_common(4)) or "–"
        lines.append(f"| {length} | {name} | {100 * recall:.1f} % | {said} |")
    return lines


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=SHARDS", help="Shards whose walls to measure.")
    ap.add_argument("--crop-shards", help="Shards whose validation walls are cropped (generated, with --checkpoint).")
    ap.add_argument("--checkpoint", action="append", default=[], help="Checkpoints to ask (repeatable).")
    ap.add_argument("--out", help="Also write the tables here (markdown).")
    args = ap.parse_args(argv)
    if not args.set and not args.checkpoint:
        ap.error("give --set NAME=SHARDS and/or --crop-shards with --checkpoint")
    if args.checkpoint and not args.crop_shards:
        ap.error("--checkpoint needs --crop-shards")
    return args


def main(argv=None) -> str:
    args = parse(argv)
    lines: list[str] = []
    if args.set:
        sets = {}
        for spec in args.set:
            name, _, path = spec.partition("=")
            sets[name] = wall_lengths(path)
        lines += ["Wall lengths (metres: the larger horizontal side of each wall's point box)", "",
                  *length_table(sets), ""]
    if args.checkpoint:
        from pipelines.training.checkpoint import load, model_from

        shardset = ShardSet(args.crop_shards, "validation")
        models = {path: model_from(load(path), path) for path in args.checkpoint}
        rows = []
        for length in CROPS_M:
            for path, model in models.items():
                recall, instead = crop_recall(model, shardset, length)
                rows.append(("as they are" if length is None else f"{length:g} m", path, recall, instead))
        lines += [f"Walls of {args.crop_shards} (validation) cut to a window along their length", "",
                  *crop_table(rows), ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        from oar_data.atomic import write_text

        write_text(args.out, text)
    return text


if __name__ == "__main__":
    main()
