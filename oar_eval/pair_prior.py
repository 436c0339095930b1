"""The class-pair prior: P(predicate | subject class, object class) from label counts alone, no geometry.

Fitted over every ordered pair i ≠ j of each training sub-graph (a pair with no row is ``none`` and counts in the
denominator), smoothed towards the global per-predicate rate with ``SMOOTHING`` pseudo-pairs:

    p(r | s, o) = (count(s, o, r) + SMOOTHING · rate(r)) / (n(s, o) + SMOOTHING),
    rate(r) = Σ count(·, ·, r) / Σ n(·, ·),

so a class pair never seen takes the global rates. It is scored as a model is: ``prior_item`` builds the arrays a
model gives for one sub-graph (predicate probabilities per edge from the GT classes; object probabilities one-hot
on the GT, since PredCls takes the objects as given), and the metrics of oar_eval.metrics read them unchanged.

Frames: the counts are of labels in the frame they were fitted in (the reference frame of the shards or of the
relationships JSON), and the prior sees no geometry, so it cannot tell a turned scene from the reference one. In
frame θ its directional columns are re-indexed by Π_θ exactly as the labels are (oar_data.frames.permute_labels):
it is told the turn. Its cardinal figures then repeat its 0° figures, except where an edge's best probabilities
tie between directional columns (PredCls breaks ties by column, which Π_θ moves): a prior fitted in one frame that
keeps what it learnt there when the observer turns, not a frame-blind one (whose labels would turn under it).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from oar_data.convert import multi_hot
from oar_data.descriptors import all_pairs
from oar_data.frames import permute_labels
from oar_data.types import SubGraph, Vocabulary

SMOOTHING = 2.0  # pseudo-pairs of the global rate added to each class pair's counts


@dataclass(frozen=True)
class PairPrior:
    """probs: (C, C, R) float64 p(r | s, o); counts: (C, C, R) int64 labelled pairs; pairs: (C, C) int64 ordered
    pairs counted (none pairs included); rate: (R,) float64 global rate of each predicate per ordered pair;
    subgraphs: how many sub-graphs were counted."""

    probs: np.ndarray
    counts: np.ndarray
    pairs: np.ndarray
    rate: np.ndarray
    subgraphs: int

    @property
    def n_pairs(self) -> int:
        return int(self.pairs.sum())


def fit(subgraphs: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]], n_classes: int, n_predicates: int,
        smoothing: float = SMOOTHING) -> PairPrior:
    """The prior of sub-graphs given as (classes (K,) ids, edges (E, 2) local (subject, object), labels (E, R)
    multi-hot), every edge an ordered pair of two objects. ValueError when there is no pair to count."""
    counts = np.zeros((n_classes * n_classes, n_predicates), np.int64)
    pairs = np.zeros(n_classes * n_classes, np.int64)
    n = 0
    for classes, edges, labels in subgraphs:
        classes, edges = np.asarray(classes, np.int64), np.asarray(edges, np.int64).reshape(-1, 2)
        # One flat index per class pair; np.add.at counts every repeat of an index (two chairs beside one table
        # are two chair-table pairs), where a fancy-indexed += would count it once.
        pair = classes[edges[:, 0]] * n_classes + classes[edges[:, 1]]
        np.add.at(pairs, pair, 1)
        np.add.at(counts, pair, np.asarray(labels, np.int64))
        n += 1
    if not pairs.sum():
        raise ValueError(f"class-pair prior: no ordered pair in {n} sub-graphs (expected sub-graphs of 2 or more "
                         "objects)")
    rate = counts.sum(0) / pairs.sum()
    probs = (counts + smoothing * rate) / (pairs[:, None] + smoothing)
    shape = (n_classes, n_classes)
    return PairPrior(probs.reshape(*shape, n_predicates), counts.reshape(*shape, n_predicates), pairs.reshape(shape),
                     rate, n)


def relationships_arrays(subgraphs: Iterable[SubGraph], vocab: Vocabulary):
    """(classes, edges, labels) of sub-graphs of a relationships JSON as `oar preprocess` makes them: objects
    outside the 160 classes (and their rows) already dropped (oar_data.ssg.filter_to_classes), the objects in JSON
    order, every ordered pair (all_pairs), labels by convert.multi_hot (self rows left out). Preprocess also drops
    objects without vertices in the mesh; a JSON alone cannot know them, so they stay."""
    for sg in subgraphs:
        ids = list(sg.objects)
        edges = all_pairs(len(ids))
        labels = multi_hot(sg, {oid: k for k, oid in enumerate(ids)}, edges, vocab.n_predicates)
        yield np.array([vocab.classes.index(sg.objects[i]) for i in ids], np.int64), edges, labels


def edge_probs(prior: PairPrior, gt_obj: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E, R) p(r | class of subject, class of object) of one sub-graph's edges, in the prior's frame."""
    gt_obj, edges = np.asarray(gt_obj, np.int64), np.asarray(edges, np.int64).reshape(-1, 2)
    return prior.probs[gt_obj[edges[:, 0]], gt_obj[edges[:, 1]]]


def prior_item(prior: PairPrior, item: dict, theta: int, predicates: tuple[str, ...]) -> dict:
    """The metrics item of the prior on one sub-graph in cardinal frame θ: ``item``'s edges, gt_obj and gt_rel
    (the labels at θ), obj_probs one-hot on gt_obj, rel_probs the prior's with its directional columns re-indexed by
    Π_θ (see the module docstring)."""
    gt_obj = np.asarray(item["gt_obj"], np.int64)
    obj = np.zeros((len(gt_obj), prior.probs.shape[0]))
    obj[np.arange(len(gt_obj)), gt_obj] = 1.0
    rel = permute_labels(edge_probs(prior, gt_obj, item["edges"]), theta, predicates)
    return {"obj_probs": obj, "rel_probs": rel, "edges": item["edges"], "gt_obj": gt_obj, "gt_rel": item["gt_rel"]}


def shard_arrays(shardset):
    """(classes, edges, labels in the reference frame) of each sub-graph of a ``oar_data.stream.ShardSet``, read
    from its shards: what ``fit`` counts for the sub-graphs a model trains on."""
    for shard, j in shardset.index:
        a = shardset.arrays(shard)
        k0, k1 = a["obj_ptr"][j], a["obj_ptr"][j + 1]
        e0, e1 = a["edge_ptr"][j], a["edge_ptr"][j + 1]
        yield a["obj_class"][k0:k1], a["edge_pairs"][e0:e1], a["edge_labels"][e0:e1]


# ------------------------------------------------------------------ the prior as a second expert beside a model
# A model's sigmoid reads the points; the prior reads the two classes. Taken as independent evidence about one
# predicate, their combination (a product of experts) adds the prior's log-odds to the model's and takes away the
# global rate's, which both already hold: logit p = logit p_model + logit p(r | s, o) - logit rate(r).
LOGIT_CLIP = 1e-6  # probabilities kept in [LOGIT_CLIP, 1 - LOGIT_CLIP] so that a 0 or 1 stays a finite log-odds


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(np.asarray(p, np.float64), LOGIT_CLIP, 1 - LOGIT_CLIP)
    return np.log(p) - np.log1p(-p)


def log_odds(prior: PairPrior, columns) -> np.ndarray:
    """(C, C, R) float32: logit p(r | s, o) - logit rate(r) on ``columns``, 0 elsewhere. A model fuses only the
    observer-independent columns: the prior sees no geometry, so on a directional column it could not turn with the
    observer (and the turned frames' predictions must stay exact permutations)."""
    out = np.zeros(prior.probs.shape, np.float32)
    cols = np.asarray(columns, np.int64)
    out[..., cols] = _logit(prior.probs[..., cols]) - _logit(prior.rate[cols])
    return out


def fused(rel_probs: np.ndarray, table: np.ndarray, subj_classes: np.ndarray, obj_classes: np.ndarray) -> np.ndarray:
    """(E, R) float64: a model's predicate probabilities (E, R) combined with the prior's ``log_odds`` ``table`` at
    each edge's subject and object classes (E,) (the given classes in PredCls, the model's own elsewhere). Where the
    table holds 0 (a directional column) the model's probability is kept exactly, unclipped."""
    rel = np.asarray(rel_probs, np.float64)
    bias = np.asarray(table, np.float64)[np.asarray(subj_classes, np.int64), np.asarray(obj_classes, np.int64)]
    return np.where(bias == 0, rel, 1.0 / (1.0 + np.exp(-(_logit(rel) + bias))))
