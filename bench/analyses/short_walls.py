"""How long and how tall walls are, and what a model calls a short or low one: the measurement behind generator 4.

    python bench/analyses/short_walls.py --set "generator 3=B3-shards" --set "real dev=DEV-shards" \
        [--crop-shards B3-shards --checkpoint runs/A/best.pt ...] [--out FILE.md]

Sizes: for every distinct wall (scan, object id) of each SET (`oar preprocess` output, every split), its length
and height as the descriptors measure them (``oar_data.descriptors.object_stats``: L1, the extent of a uniform
segment with the standard deviation of its sampled points along its main horizontal axis, and Lz, their height
range), as quantiles and the share below SHORT_M. A real 3RScan wall often comes in pieces; a generated wall before
generator 4 is one or two pieces per side, of the room's height.

Crops (with ``--checkpoint``): every wall of the validation split of ``--crop-shards`` is cut to a window of L
metres along its length, or to a band of L metres of its height (its points redrawn from those inside, JITTER_M
of noise, the pair descriptors recomputed), and each checkpoint's object prediction for it is counted: how often
it still says "wall", and what it says instead. If the share falls at sizes that real walls often have, the
generated walls taught the model that a wall is long or tall. Figures on generated shards are figures of the
generator.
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
# (axis, metres): "along" the wall's length or "up" its height; None: the walls as they are
CROPS = ((None, None), ("along", 1.0), ("along", 0.5), ("along", 0.2), ("up", 1.2), ("up", 0.8), ("up", 0.5))
JITTER_M = 0.005


def wall_sizes(root: str) -> np.ndarray:
    """(W, 2) metres: each distinct wall's length and height (object_stats' L1 and Lz), over every split."""
    seen, out = set(), []
    for split in SPLITS:
        shardset = ShardSet(root, split)
        wall = shardset.manifest["classes"].index("wall")
        out += _sizes(shardset, wall, seen)
    return np.asarray(out).reshape(-1, 2)


def _sizes(shardset: ShardSet, wall: int, seen: set) -> list[tuple[float, float]]:
    out = []
    for k in range(len(shardset)):
        item = shardset.item(k)
        for j in np.flatnonzero(np.asarray(item["obj_labels"]) == wall):
            key = (item["scan"], int(item["object_ids"][j]))
            if key not in seen:
                seen.add(key)
                eta = object_stats(np.asarray(item["points"][j:j + 1]))["eta"][0]
                out.append((float(np.exp(eta[0])), float(np.exp(eta[4]))))
    return out


def crop_walls(item: dict, wall: int, axis: str | None, length: float | None, rng: np.random.Generator) -> dict:
    """``item`` with each wall's points redrawn from a window of ``length`` metres along its main horizontal axis
    (``axis`` "along") or its height ("up"), around one of its points (None or a wall no larger than that:
    unchanged), and the descriptors recomputed."""
    points = np.array(item["points"], np.float64)
    for j in np.flatnonzero(np.asarray(item["obj_labels"]) == wall):
        p = points[j]
        if axis is None:
            continue
        if axis == "up":
            t = p[:, 2]
        else:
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

    def __init__(self, shardset: ShardSet, axis: str | None, length: float | None, seed: int = 0):
        self.shardset, self.axis, self.length, self.seed = shardset, axis, length, seed
        self.predicates = shardset.predicates
        self.wall = shardset.manifest["classes"].index("wall")

    def __len__(self) -> int:
        return len(self.shardset)

    def items(self, idx, theta=0):
        return [crop_walls(item, self.wall, self.axis, self.length, np.random.default_rng([self.seed, k]))
                for k, item in zip(idx, self.shardset.items(idx, theta))]


def crop_recall(model, shardset: ShardSet, axis: str | None, length: float | None) -> tuple[float, Counter]:
    """(share of the cropped walls predicted "wall", Counter of the classes said instead)."""
    from pipelines.graphs.predict_shards import predict_items

    classes = shardset.manifest["classes"]
    wall = classes.index("wall")
    hit = total = 0
    instead: Counter = Counter()
    for item in predict_items(model, CroppedWalls(shardset, axis, length)):
        is_wall = np.asarray(item["gt_obj"]) == wall
        said = item["obj_probs"].argmax(1)[is_wall]
        hit += int((said == wall).sum())
        total += int(is_wall.sum())
        instead.update(classes[c] for c in said[said != wall])
    return hit / max(total, 1), instead


def size_table(sets: dict[str, np.ndarray]) -> list[str]:
    head = " | ".join(f"{int(q * 100)} %" for q in QUANTILES)
    lines = [f"| set | size | walls | {head} | below {SHORT_M} m |",
             "|---|---|---|" + "---|" * len(QUANTILES) + "---|"]
    for name, sizes in sets.items():
        for k, what in enumerate(("length", "height")):
            qs = " | ".join(f"{v:.2f}" for v in np.quantile(sizes[:, k], QUANTILES))
            lines.append(f"| {name} | {what} | {len(sizes)} | {qs} | {100 * (sizes[:, k] < SHORT_M).mean():.0f} % |")
    return lines


def crop_table(rows: list[tuple[str, str, float, Counter]]) -> list[str]:
    lines = ["| walls cut to | checkpoint | called a wall | called instead (most often) |", "|---|---|---|---|"]
    for length, name, recall, instead in rows:
        said = ", ".join(f"{c} {n}" for c, n in instead.most_common(4)) or "–"
        lines.append(f"| {length} | {name} | {100 * recall:.1f} % | {said} |")
    return lines


def crops(text: str) -> tuple:
    """"along:0.5,up:0.8" -> (("along", 0.5), ("up", 0.8)); "none" is the walls as they are."""
    out = []
    for spec in text.split(","):
        if spec.strip() == "none":
            out.append((None, None))
            continue
        axis, _, metres = spec.partition(":")
        if axis not in ("along", "up") or not metres:
            raise argparse.ArgumentTypeError(f"{spec!r}: expected along:METRES, up:METRES or none")
        out.append((axis, float(metres)))
    return tuple(out)


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=SHARDS", help="Shards whose walls to measure.")
    ap.add_argument("--crop-shards", help="Shards whose validation walls are cropped (generated, with --checkpoint).")
    ap.add_argument("--checkpoint", action="append", default=[], help="Checkpoints to ask (repeatable).")
    ap.add_argument("--crops", type=crops, default=CROPS, metavar="AXIS:M,...",
                    help="The crops to ask about, e.g. along:0.5,up:0.8 (default: as they are, and 1, 0.5, 0.2 m "
                         "long, 1.2, 0.8, 0.5 m high).")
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
            sets[name] = wall_sizes(path)
        lines += ["Wall sizes (metres: each wall's length L1 and height Lz, oar_data.descriptors.object_stats)", "",
                  *size_table(sets), ""]
    if args.checkpoint:
        from pipelines.training.checkpoint import load, model_from

        shardset = ShardSet(args.crop_shards, "validation")
        models = {path: model_from(load(path), path) for path in args.checkpoint}
        rows = []
        for axis, length in args.crops:
            for path, model in models.items():
                recall, instead = crop_recall(model, shardset, axis, length)
                what = "as they are" if axis is None else f"{length:g} m {'long' if axis == 'along' else 'high'}"
                rows.append((what, path, recall, instead))
        lines += [f"Walls of {args.crop_shards} (validation) cut to a window of their length or height", "",
                  *crop_table(rows), ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        from oar_data.atomic import write_text

        write_text(args.out, text)
    return text


if __name__ == "__main__":
    main()
