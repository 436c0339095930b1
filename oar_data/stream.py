"""Streaming reader over the shards: sub-graph items in any frame, batched, shuffled by (seed, epoch), per rank."""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.descriptors import pair_descriptors
from oar_data.errors import OARDataError, ShardError
from oar_data.frames import CARDINAL, column_permutation, is_cardinal, rotate_points
from oar_data.layout import MANIFEST, RULE_FILE
from oar_data.manifest import optional_arrays, read_manifest
from oar_data.registry import AUGMENTS
from oar_data.rule_labels import RULE_ANGLES, rule_index
from oar_data.schema import RULE_ARRAY, SPLITS
from oar_data.types import split_columns

# What ShardSet(directional=...) puts into an item's rel_labels: "permuted", the paper's protocol (directional
# columns re-indexed by Π_θ at cardinal θ; elsewhere the rule's labels where the shards have them); "rule", the
# rule's labels at every angle that has them, cardinal ones included.
DIRECTIONAL_SOURCES = ("permuted", "rule")

# A constant second seed word, so that the scan subset's draws are not those of the epoch order's (seed, epoch).
SUBSET_STREAM = 0x5CA7


class ShardSet:
    """The sub-graphs of one split in a shard folder. Shards load lazily, are checksum-verified on every load,
    and only the most recent one stays in memory (memory flat in the dataset size). ``directional``: one of
    DIRECTIONAL_SOURCES; "rule" needs shards that hold rule labels (``has_rule``). ``manifest``: the folder's
    manifest as read_manifest returned it to another set of the same folder (it is then not read again)."""

    def __init__(self, root: str | os.PathLike, split: str = "train", verify: bool = True,
                 directional: str = "permuted", manifest: dict | None = None):
        self.root, self.split, self.verify = Path(root), split, verify
        self.manifest = read_manifest(root) if manifest is None else manifest
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if directional not in DIRECTIONAL_SOURCES:
            raise ValueError(f"directional must be one of {DIRECTIONAL_SOURCES}, got {directional!r}")
        self.optional = optional_arrays(self.manifest)
        self.has_rule = RULE_ARRAY in self.optional
        if directional == "rule" and not self.has_rule:
            raise ShardError(self.root / MANIFEST, "no rule_labels",
                             f"rule labels at every 15° (as `oar train --augment yaw` needs): shards of a benchmark "
                             f"made by `oar make-samples` (its 3DSSG_subset/{RULE_FILE}); real data has directional "
                             "labels in the reference frame only")
        self.directional = directional
        self.predicates = tuple(self.manifest["relationships"][1:])
        self._dep = list(split_columns(self.predicates)[0])
        self.shards = self.manifest["shards"]
        self.index: list[tuple[int, int]] = []
        code = SPLITS.index(split)
        for s, sh in enumerate(self.shards):
            if sh["split_counts"].get(split, 0):
                tags = self._split_tags(s)
                self.index += [(s, int(i)) for i in np.flatnonzero(tags == code)]
        self._cache: tuple[int, dict] | None = None
        self._perms: dict[int, np.ndarray] = {}

    def _split_tags(self, s: int) -> np.ndarray:
        """Shard s's sg_split, checked against the manifest's S and split counts: a missing chunk file reads as
        zeros (train), so a damaged shard would otherwise lose its validation sub-graphs silently."""
        from oar_data.shard_io import read_array

        sh, path = self.shards[s], self.root / self.shards[s]["name"]
        tags = read_array(path, "sg_split")
        counts = {n: int((tags == i).sum()) for i, n in enumerate(SPLITS)}
        want = {n: sh["split_counts"].get(n, 0) for n in SPLITS}
        if tags.shape != (sh["S"],) or counts != want or sum(counts.values()) != len(tags):
            raise ShardError(path, f"sg_split: {len(tags)} sub-graphs, {counts}",
                             f"{sh['S']} sub-graphs, {want} as manifest.json records (a chunk file is missing or "
                             f"damaged: rerun `oar preprocess` with the same --out)")
        return tags

    def __len__(self) -> int:
        return len(self.index)

    def scans(self) -> list[str]:
        """The scan id of each entry of ``index``, in its order."""
        from oar_data.shard_io import read_array

        tags = {s: read_array(self.root / self.shards[s]["name"], "sg_scan") for s in {s for s, _ in self.index}}
        return [self.shards[s]["scans"][tags[s][j]] for s, j in self.index]

    def keep_scans(self, keep: set[str]) -> None:
        """Restrict the set to the sub-graphs of the scans in ``keep``."""
        self.index = [entry for entry, scan in zip(self.index, self.scans()) if scan in keep]

    def arrays(self, s: int) -> dict[str, np.ndarray]:
        """Shard s's arrays: checksum-verified on every load (with verify), and always checked against the
        manifest's S, K, E, points per object and scan list.

        Every load, not only the first: another process (`oar preprocess` rerun on the folder) may rewrite a shard
        between two loads, and a run would then train on data its checkpoints do not name (their shards_digest is
        the manifest's, read once at the start). Of the ways for readers and the writer to agree, this one needs no
        write by a reader (a lock could not be taken in a read-only or shared shard folder, and would stop a
        rerun of preprocess for as long as any run reads) and no change to the folder layout (a new folder per
        rewrite). It is cheap: read_shard decodes the bytes it hashed, one read of the files as before, plus
        sha256 over them in memory (docs/performance.md gives the measured cost)."""
        from oar_data.shard_io import ShardChangedError, read_shard

        if self._cache is None or self._cache[0] != s:
            sh, path = self.shards[s], self.root / self.shards[s]["name"]
            try:
                a = read_shard(path, sh["checksum"] if self.verify else None, {k: sh[k] for k in ("S", "K", "E")},
                               self.manifest["config"]["points"], self.optional)
            except ShardChangedError as e:
                raise self._changed(s, e) from None
            if len(a["sg_scan"]) and not 0 <= a["sg_scan"].min() <= a["sg_scan"].max() < len(sh["scans"]):
                raise ShardError(path, f"sg_scan from {a['sg_scan'].min()} to {a['sg_scan'].max()}",
                                 f"indices into the {len(sh['scans'])} scans manifest.json lists for it")
            self._cache = (s, a)
        return self._cache[1]

    def _changed(self, s: int, e: ShardError) -> ShardError:
        """The error for shard s whose checksum is not the manifest's: where manifest.json now on disk records
        another checksum for it (or is gone: a preprocess is rewriting the folder), the shard was rewritten after
        this set read the manifest, and the error says so; else ``e`` (a corrupted shard)."""
        sh = self.shards[s]
        try:
            now = read_manifest(self.root)
        except OARDataError:  # manifest.json gone (a preprocess is rewriting the folder) or changed
            now = None
        listed = {r["name"]: r["checksum"] for r in now["shards"]} if now is not None else {}
        if now is not None and listed.get(sh["name"]) == sh["checksum"]:
            return e
        return ShardError(self.root / sh["name"], f"{e.item}, rewritten after this run read manifest.json "
                          f"(which then recorded {sh['checksum'][:16]}…)",
                          "shards that stay as they are while a command reads them: another `oar preprocess` has "
                          "rewritten this folder since; what was done so far is of the old data: rerun on the new")

    def item(self, i: int, theta: float = 0) -> dict:
        """Sub-graph i of the split in frame θ: cardinal θ from the stored frame, any other θ recomputed.

        rel_labels: see ``directional``; "directional_defined" says whether its directional columns hold labels
        of frame θ (else they are the reference frame's and must not be scored). Where the shards hold rule labels
        at θ (every 15°), "rule_labels" is rel_labels with the directional columns the rule's."""
        return self._item(i, theta, descriptors=True)

    def items(self, indices: Sequence[int], theta: float = 0) -> list[dict]:
        """``[self.item(i, theta) for i in indices]``, the same arrays; off the cardinal frames the descriptors of
        all these sub-graphs are computed in one ``pair_descriptors`` call over their objects together (per
        object and per edge the same arithmetic; per sub-graph its many small numpy calls cost several times more)."""
        if is_cardinal(theta) or not len(indices):
            return [self.item(i, theta) for i in indices]
        out = [self._item(i, theta, descriptors=False) for i in indices]
        obj_off = np.cumsum([0] + [len(it["points"]) for it in out])
        edge_off = np.cumsum([0] + [len(it["edges"]) for it in out])
        d = pair_descriptors(np.concatenate([it["points"] for it in out]),
                             np.concatenate([it["edges"] + obj_off[b] for b, it in enumerate(out)]))
        merged = []
        for b, it in enumerate(out):
            # item()'s key order, and each item's own arrays (not views that keep the whole batch's alive).
            head = {"points": it.pop("points"), "edges": it.pop("edges")}
            own = {key: d[key][edge_off[b]:edge_off[b + 1]].copy() for key in ("d_ind", "d_dep", "d_uni")}
            merged.append(head | own | it)
        return merged

    def _permutation(self, theta: int) -> np.ndarray:
        """column_permutation(θ) for this set's predicates, computed once per cardinal θ."""
        if theta not in self._perms:
            self._perms[theta] = column_permutation(theta, self.predicates)
        return self._perms[theta]

    def _item(self, i: int, theta: float, descriptors: bool) -> dict:
        """``item``; with ``descriptors=False`` a non-cardinal θ leaves d_ind / d_dep / d_uni out (see ``items``)."""
        s, j = self.index[i]
        a = self.arrays(s)
        k0, k1 = a["obj_ptr"][j], a["obj_ptr"][j + 1]
        e0, e1 = a["edge_ptr"][j], a["edge_ptr"][j + 1]
        points = rotate_points(a["obj_points"][k0:k1], theta)
        edges = a["edge_pairs"][e0:e1].astype(np.int64)
        card = is_cardinal(theta)
        if card:
            f = CARDINAL.index(int(theta) % 360)
            d = {"d_ind": a["d_ind"][e0:e1], "d_dep": a["d_dep"][e0:e1, f], "d_uni": a["d_uni"][e0:e1, f]}
            labels = np.zeros_like(a["edge_labels"][e0:e1])
            labels[:, self._permutation(int(theta) % 360)] = a["edge_labels"][e0:e1]
        else:
            d = pair_descriptors(points, edges) if descriptors else {}
            labels = a["edge_labels"][e0:e1].copy()  # directional columns are undefined off the cardinal frames
        k = rule_index(theta) if self.has_rule else None
        rule = {}
        if k is not None:
            rule["rule_labels"] = labels.copy()
            rule["rule_labels"][:, self._dep] = a[RULE_ARRAY][e0:e1, k]
            if not card or self.directional == "rule":
                labels = rule["rule_labels"].copy()
        sh = self.shards[s]
        return {"points": points, "edges": edges, **{key: d[key] for key in ("d_ind", "d_dep", "d_uni") if key in d},
                "obj_labels": a["obj_class"][k0:k1].astype(np.int64), "object_ids": a["obj_instance"][k0:k1],
                "rel_labels": labels, **rule, "theta": theta, "cardinal": card,
                "directional_defined": card or k is not None,
                "scan": sh["scans"][a["sg_scan"][j]], "sg_number": int(a["sg_number"][j]), "split": self.split}


def scan_subset(set_: ShardSet, fraction: float, seed: int) -> set[str]:
    """``round(fraction * n)`` of the set's n scans (at least one), drawn without replacement from the sorted scan
    ids with ``default_rng([seed, SUBSET_STREAM])``: the same subset for the same scans, fraction and seed."""
    scans = sorted(set(set_.scans()))
    n = max(1, round(fraction * len(scans)))
    rng = np.random.default_rng([seed, SUBSET_STREAM])
    return {scans[i] for i in rng.choice(len(scans), size=n, replace=False)}


def collate(items: list[dict]):
    """Items -> the model's batch: objects and edges concatenated, edge indices made global."""
    import torch

    offsets = np.cumsum([0] + [len(it["obj_labels"]) for it in items])
    cat = lambda key: torch.from_numpy(np.concatenate([it[key] for it in items]))  # noqa: E731
    edge_index = np.concatenate([it["edges"] + offsets[b] for b, it in enumerate(items)]).T
    return {"points": cat("points").float(), "d_ind": cat("d_ind").float(), "d_dep": cat("d_dep").float(),
            "d_uni": cat("d_uni").float(), "obj_labels": cat("obj_labels").long(),
            "rel_labels": cat("rel_labels").float(), "edge_index": torch.from_numpy(np.ascontiguousarray(edge_index)),
            "obj_batch": torch.from_numpy(np.repeat(np.arange(len(items)), np.diff(offsets))),
            "edge_batch": torch.from_numpy(np.repeat(np.arange(len(items)), [len(it["edges"]) for it in items]))}


@dataclass(frozen=True)
class StreamConfig:
    root: str
    split: str = "train"
    batch_size: int = 8
    seed: int = 0
    shuffle: bool = True
    frame: int | str = 0          # a fixed θ; "random": one random cardinal frame per item; "all": every item in
                                  # all four cardinal frames (an epoch 4x as long: the paper's "(aug)" sample count);
                                  # "yaw": one random angle of RULE_ANGLES per item, with the rule's labels there
    rank: int = 0
    world_size: int = 1
    artefacts: bool = False       # redraw each object's points as a scanner would leave them (oar_data.artefacts)


def views_per_item(cfg: StreamConfig) -> int:
    """How often an epoch shows each item: 4 with ``frame="all"`` (once per cardinal frame), else 1."""
    return len(CARDINAL) if cfg.frame == "all" else 1


# StreamConfig.frame of each training augmentation (the names of oar_data.registry.AUGMENTS, in its order).
AUGMENT_FRAMES = dict(zip(AUGMENTS, (0, "random", "all", "yaw")))


def augment_frame(augment: str) -> int | str:
    """The stream's frame option that a name of AUGMENTS trains on."""
    if augment not in AUGMENT_FRAMES:
        raise ValueError(f"augment = {augment!r}; expected one of {AUGMENTS}")
    return AUGMENT_FRAMES[augment]


def augment_views(augment: str) -> int:
    """``views_per_item`` of the stream that augmentation ``augment`` trains on (4 for "cardinal4", else 1)."""
    return views_per_item(StreamConfig(root="-", frame=augment_frame(augment)))


def epoch_order(set_: ShardSet, cfg: StreamConfig, epoch: int) -> list[int]:
    """This rank's entries: shards in a (seed, epoch) order, entries shuffled within each shard, equal counts per
    rank. An entry is an item index, or with ``frame="all"`` ``item * 4 + k`` for the item in frame CARDINAL[k]."""
    views = views_per_item(cfg)
    by_shard: dict[int, list[int]] = {}
    for i, (s, _) in enumerate(set_.index):
        by_shard.setdefault(s, []).extend(range(i * views, (i + 1) * views))
    rng = np.random.default_rng([cfg.seed, epoch])
    shards = sorted(by_shard)
    if cfg.shuffle:
        shards = [shards[k] for k in rng.permutation(len(shards))]
    order = [i for s in shards for i in (rng.permutation(by_shard[s]).tolist() if cfg.shuffle else by_shard[s])]
    per_rank = math.ceil(len(order) / cfg.world_size)
    # wrap around (repeating the order as often as needed), as DistributedSampler does
    total = per_rank * cfg.world_size
    padded = (order * math.ceil(total / len(order)))[:total] if order else []
    return padded[cfg.rank::cfg.world_size]


def frame_for(cfg: StreamConfig, epoch: int, entry: int) -> tuple[int, int]:
    """(item index, θ) of an entry of ``epoch_order``."""
    if cfg.frame == "all":
        return entry // len(CARDINAL), CARDINAL[entry % len(CARDINAL)]
    if cfg.frame == "random":
        return entry, int(CARDINAL[np.random.default_rng([cfg.seed, epoch, entry, 7]).integers(4)])
    if cfg.frame == "yaw":
        return entry, RULE_ANGLES[int(np.random.default_rng([cfg.seed, epoch, entry, 11]).integers(len(RULE_ANGLES)))]
    return entry, int(cfg.frame)


def _torch_dataset_base():
    import torch

    return torch.utils.data.IterableDataset


class SubgraphStream(_torch_dataset_base()):
    """Yields collated batches (use ``DataLoader(stream, batch_size=None)``).

    ``len()`` is the batches of a whole epoch on this rank. Call ``set_epoch`` before iterating; with DataLoader
    workers keep ``persistent_workers=False`` (the default), so each epoch's workers copy the new epoch. An epoch's
    batches are a function of (seed, epoch) only: the trainer resumes at epoch boundaries (last.pt)."""

    def __init__(self, cfg: StreamConfig):
        if not (isinstance(cfg.frame, int) or cfg.frame in ("random", "all", "yaw")):
            raise ValueError(f"StreamConfig.frame: got {cfg.frame!r}, expected an angle, 'random', 'all' or 'yaw'")
        self.cfg = cfg
        self.set = ShardSet(cfg.root, cfg.split, directional="rule" if cfg.frame == "yaw" else "permuted")
        self.epoch = 0

    def batches(self, epoch: int) -> list[list[int]]:
        order = epoch_order(self.set, self.cfg, epoch)
        b = self.cfg.batch_size
        return [order[k:k + b] for k in range(0, len(order), b)]

    def __len__(self) -> int:
        entries = len(self.set) * views_per_item(self.cfg)
        return math.ceil(math.ceil(entries / self.cfg.world_size) / self.cfg.batch_size)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self):
        import torch

        info = torch.utils.data.get_worker_info()
        w, nw = (info.id, info.num_workers) if info else (0, 1)
        # The remaining batches are dealt to workers round-robin, as the DataLoader collects them.
        for batch in self.batches(self.epoch)[w::nw]:
            yield collate([self.entry(e) for e in batch])

    def entry(self, e: int) -> dict:
        """Entry ``e`` of this epoch's order as the model trains on it: its item in its frame, with scanning
        artefacts (oar_data.artefacts) drawn from (seed, epoch, entry) when the config asks for them."""
        item = self.set.item(*frame_for(self.cfg, self.epoch, e))
        if not self.cfg.artefacts:
            return item
        from oar_data.artefacts import with_artefacts

        return with_artefacts(item, np.random.default_rng([self.cfg.seed, self.epoch, e, 13]))
