"""Top-down pictures of one predicted sub-graph in one frame (x right, y up, in that frame's coordinates).

Objects: their points as a light scatter inside a filled convex hull, the predicted class at the centroid (red
with the ground truth beneath when wrong). Predicates: one arrow subject -> object per pair and kind, directional
(left/right/front/behind) and observer-independent in two colours, solid when in the ground truth, dashed when
not; missed ground-truth predicates faint and dotted. `close by` is left out (it joins most near pairs and hides
everything else) and only the ``max_arrows`` best-scored arrows are drawn; the footnote counts what was left out.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from oar_data.atomic import atomic_path
from oar_data.frames import rotate_points
from oar_data.vocab import DIRECTIONAL
from pipelines.inputs.observer import Observer

COLOURS = {"dependent": "#1f4e9c", "independent": "#d9730d", "missed": "#8c8c8c"}
SKIPPED = ("close by",)
MAX_MISSED = 6
MAX_NAMES = 3      # predicate names written on one arrow, then "+n"


@dataclass(frozen=True)
class Arrow:
    """Predicates of one kind drawn as one arrow from object ``subject`` to ``object`` (local indices)."""

    subject: int
    object: int
    names: tuple[str, ...]
    kind: str          # "dependent", "independent" or "missed"
    wrong: bool        # a predicted predicate not in the ground truth
    score: float       # the best probability among ``names``


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a, b: (..., 2) -> (...,) z of the 3D cross product (np.cross of 2-vectors is deprecated in numpy 2)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def convex_hull(points: np.ndarray) -> np.ndarray:
    """points: (N, 2) -> (H, 2) hull vertices counter-clockwise (Andrew's monotone chain); N <= 2 returned as is."""
    pts = np.unique(np.asarray(points, np.float64), axis=0)
    if len(pts) <= 2:
        return pts

    def half(seq):
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and cross2(out[-1] - out[-2], p - out[-2]) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def plan_arrows(item: dict, predicates: tuple[str, ...], threshold: float, max_arrows: int,
                show_missed: bool = True) -> tuple[list[Arrow], dict[str, int]]:
    """The arrows to draw and what was left out: {"skipped": predicted `close by` rows, "beyond_top": arrows}.

    item: rel_probs (E, 26), gt_rel (E, 26), edges (E, 2), cardinal. Off the cardinal frames the directional
    ground truth is undefined, so directional predicates are neither judged wrong nor reported missed.
    """
    probs, gt = np.asarray(item["rel_probs"]), np.asarray(item["gt_rel"]).astype(bool)
    judge_dir = bool(item.get("cardinal", True))
    predicted, missed, skipped = {}, {}, 0
    for e, (s, o) in enumerate(np.asarray(item["edges"]).tolist()):
        for c, name in enumerate(predicates):
            p, kind = float(probs[e, c]), "dependent" if name in DIRECTIONAL else "independent"
            judged = judge_dir or kind == "independent"
            if name in SKIPPED:
                skipped += int(p > threshold)
            elif p > threshold:
                key = (s, o, kind, judged and not gt[e, c])
                predicted.setdefault(key, []).append((p, name))
            elif gt[e, c] and judged:
                missed.setdefault((s, o), []).append((p, name))
    arrows = [Arrow(s, o, tuple(n for _, n in sorted(v, reverse=True)), kind, wrong, max(v)[0])
              for (s, o, kind, wrong), v in predicted.items()]
    arrows.sort(key=lambda a: -a.score)
    kept = arrows[:max_arrows]
    if show_missed:
        lost = [Arrow(s, o, tuple(n for _, n in v), "missed", False, max(v)[0]) for (s, o), v in missed.items()]
        kept += sorted(lost, key=lambda a: -a.score)[:MAX_MISSED]
    return kept, {"skipped": skipped, "beyond_top": max(0, len(arrows) - max_arrows)}


def spread_labels(xy: np.ndarray, lines: list[int], span: float) -> np.ndarray:
    """xy: (K, 2) label anchors -> (K, 2), each moved down until its box clears the earlier ones.

    Stacked objects (a lamp on a nightstand, a floor under a table) share a centroid in a top-down view; a label
    box is taken as 0.2 span wide and 0.035 span per text line high.
    """
    out = np.asarray(xy, np.float64).copy()
    half_h = 0.0175 * span * np.asarray(lines, np.float64)
    for k in range(len(out)):
        for _ in range(len(out)):
            hit = [j for j in range(k) if abs(out[j, 0] - out[k, 0]) < 0.2 * span
                   and abs(out[j, 1] - out[k, 1]) < half_h[j] + half_h[k]]
            if not hit:
                break
            out[k, 1] = min(out[j, 1] - half_h[j] for j in hit) - half_h[k] - 0.005 * span
    return out


def _draw_objects(ax, points: np.ndarray, labels: list[tuple[str, bool]], span: float | None = None) -> np.ndarray:
    """points: (K, P, 3) -> (K, 2) centroids; large objects (floors) drawn first so small ones stay visible.
    ``span``: the drawing's extent that spaces the labels (default: the points')."""
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    hulls = [convex_hull(p[:, :2]) for p in points]
    area = [0.5 * abs(cross2(h, np.roll(h, -1, axis=0)).sum()) if len(h) > 2 else 0.0 for h in hulls]
    for rank, k in enumerate(np.argsort(area)[::-1]):
        colour = cmap(int(k) % 10)
        if len(hulls[k]) > 2:
            ax.fill(*hulls[k].T, color=colour, alpha=0.12, lw=0.8, ec=colour, zorder=1 + rank * 0.01)
        ax.scatter(*points[k, :, :2].T, s=2, color=colour, alpha=0.35, lw=0, zorder=2)
    centroids = points[:, :, :2].mean(axis=1)
    if span is None:
        span = float(np.ptp(points[:, :, :2].reshape(-1, 2), axis=0).max()) or 1.0
    anchors = spread_labels(centroids, [t.count("\n") + 1 for t, _ in labels], span)
    for (text, wrong), (x, y) in zip(labels, anchors):
        ax.text(x, y, text, ha="center", va="center", fontsize=8, zorder=6, color="#c00000" if wrong else "black",
                weight="bold" if wrong else "normal", bbox=dict(boxstyle="round,pad=0.2", fc="white", alpha=0.8, lw=0))
    return centroids


def _draw_arrow(ax, a: Arrow, centroids: np.ndarray, rad: float) -> None:
    p0, p1 = centroids[a.subject], centroids[a.object]
    missed = a.kind == "missed"
    style = ":" if missed else ("--" if a.wrong else "-")
    ax.annotate("", xy=p1, xytext=p0, zorder=4, arrowprops=dict(
        arrowstyle="-|>", color=COLOURS[a.kind], lw=0.9 if missed else 1.4, linestyle=style,
        alpha=0.5 if missed else 0.9, shrinkA=14, shrinkB=14, connectionstyle=f"arc3,rad={rad}"))
    # The arc3 curve's midpoint (a quadratic Bézier with the control point at mid + rad * (dy, -dx)).
    d = p1 - p0
    mid = (p0 + p1) / 2 + 0.5 * rad * np.array([d[1], -d[0]])
    names = a.names[:MAX_NAMES] + ((f"+{len(a.names) - MAX_NAMES}",) if len(a.names) > MAX_NAMES else ())
    text = ", ".join(names) + (" ✗" if a.wrong else "")
    ax.text(*mid, text, fontsize=6.5, ha="center", va="center", color=COLOURS[a.kind], zorder=5,
            alpha=0.6 if missed else 1.0, style="italic" if missed else "normal",
            bbox=dict(boxstyle="round,pad=0.1", fc="white", alpha=0.6, lw=0))


def _legend(ax) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=COLOURS["dependent"], lw=1.4, label="directional (left/right/front/behind)"),
               Line2D([], [], color=COLOURS["independent"], lw=1.4, label="observer-independent"),
               Line2D([], [], color="black", lw=1.4, ls="--", label="predicted, not in GT (✗)"),
               Line2D([], [], color=COLOURS["missed"], lw=0.9, ls=":", label="GT, missed"),
               Line2D([], [], color="#c00000", marker="s", ls="", label="object class wrong (GT below)")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def subgraph_labels(item: dict, classes: tuple[str, ...]) -> list[tuple[str, bool]]:
    """Per object of a sub-graph with ground truth: "class [id]", wrong ones with the ground truth beneath."""
    pred = np.asarray(item["obj_probs"]).argmax(axis=1)
    return [(f"{classes[p]} [{int(i)}]" + ("" if p == g else f"\nGT: {classes[g]}"), p != g)
            for p, g, i in zip(pred.tolist(), np.asarray(item["gt_obj"]).tolist(), item["object_ids"])]


def draw_subgraph(item: dict, classes: tuple[str, ...], predicates: tuple[str, ...], threshold: float,
                  path: str | os.PathLike, max_arrows: int = 12) -> None:
    """One PNG for one predict_items item (with keep_points): points (K, P, 3) in the item's frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = subgraph_labels(item, classes)
    arrows, left_out = plan_arrows(item, predicates, threshold, max_arrows)
    fig, ax = plt.subplots(figsize=(9, 6.5))
    centroids = _draw_objects(ax, np.asarray(item["points"]), labels)
    seen: dict[tuple[int, int], int] = {}
    for a in arrows:
        # Several arrows on one ordered pair fan out by curvature; the opposite pair bends the other way itself.
        n = seen[(a.subject, a.object)] = seen.get((a.subject, a.object), -1) + 1
        _draw_arrow(ax, a, centroids, 0.12 + 0.14 * n)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    frame = f"{item['theta']}°" + ("" if item.get("cardinal", True) else " (directional GT undefined)")
    ax.set_title(f"{item['scan']}  sub-graph {item['sg_number']}  frame {frame}", fontsize=9)
    fig.text(0.01, 0.01, f"p > {threshold}; not drawn: {left_out['skipped']} predicted 'close by', "
             f"{left_out['beyond_top']} beyond the top {max_arrows}", fontsize=7, color="#555555")
    _legend(ax)
    # Fixed margins: tight_layout costs a sizeable share of a picture's drawing time.
    fig.subplots_adjust(left=0.07, right=0.7, bottom=0.1, top=0.94)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")  # format: the temporary name ends in .tmp
    finally:
        plt.close(fig)


# ----------------------------------------------------------------------------------------------- `oar predict`
def observer_in_frame(observer: Observer, points: np.ndarray) -> np.ndarray:
    """(2,) the observer's floor position in frame θ: its own when known, else just behind the scene (the
    observer looks along +y in frame θ), centred on it."""
    if observer.position is not None:
        return rotate_points(np.asarray([observer.position], np.float64), observer.theta)[0, :2]
    xy = points[..., :2].reshape(-1, 2)
    lo, hi = xy.min(0), xy.max(0)
    span = float((hi - lo).max()) or 1.0
    return np.array([(lo[0] + hi[0]) / 2, lo[1] - 0.12 * span])


def given_class_labels(item: dict, entry: dict) -> list[tuple[str, bool]]:
    """Per object of an `oar predict` entry: the class used and id; '*' where the model's class stands in for an
    unknown one; in red with the prediction beneath where it differs from a given class."""
    out = []
    for i in item["object_ids"]:
        key = str(int(i))
        pred, used = entry["objects"][key], entry["object_classes"][key]
        if key in entry["predicted_class_used"]:
            out.append((f"{pred}* [{key}]", False))
        elif pred != used:
            out.append((f"{used} [{key}]\npredicted: {pred}", True))
        else:
            out.append((f"{used} [{key}]", False))
    return out


def draw_view(item: dict, entry: dict, predicates: tuple[str, ...], observer: Observer, threshold: float,
              max_arrows: int, path: Path) -> None:
    """A top view in the observer's frame θ (forward = up, right = right): objects and the best-scored predicted
    relations as ``draw_subgraph`` draws them, and the observer at its position and heading. ``path`` is written
    as is (`oar predict` renames its outputs together)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = np.asarray(item["points"])
    arrows, left_out = plan_arrows(item, predicates, threshold, max_arrows, show_missed=False)
    me = observer_in_frame(observer, points)
    span = float(np.ptp(np.vstack([points[:, :, :2].reshape(-1, 2), me[None]]), axis=0).max()) or 1.0
    fig, ax = plt.subplots(figsize=(10, 8))
    centroids = _draw_objects(ax, points, given_class_labels(item, entry), span)
    seen: dict[tuple[int, int], int] = {}
    for a in arrows:  # no ground truth here: every predicted arrow solid (plan_arrows' `wrong` is meaningless)
        n = seen[(a.subject, a.object)] = seen.get((a.subject, a.object), -1) + 1
        _draw_arrow(ax, replace(a, wrong=False), centroids, 0.12 + 0.14 * n)
    ax.annotate("", xy=me + [0, 0.08 * span], xytext=me, zorder=7,
                arrowprops=dict(arrowstyle="-|>,head_width=0.5,head_length=0.8", color="black", lw=2.5))
    ax.plot(*me, marker="o", ms=9, color="black", zorder=7)
    ax.text(me[0], me[1] - 0.03 * span, f"observer (yaw {observer.yaw:g}°)", ha="center", va="top", fontsize=8,
            zorder=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x in frame θ (m): the observer's right")
    ax.set_ylabel("y in frame θ (m): the observer's forward")
    ax.set_title(f"{item['scan']}: as seen by the observer, frame θ = {observer.theta:g}° ({len(points)} objects)",
                 fontsize=9)
    fig.text(0.01, 0.01, f"p > {threshold}; blue: directional, orange: observer-independent; * class predicted "
             f"(label unknown); red: prediction differs from the given class. Not drawn: {left_out['skipped']} "
             f"'close by', {left_out['beyond_top']} beyond the top {max_arrows}", fontsize=6.5, color="#555555")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=0.95)
    try:
        fig.savefig(path, dpi=100, format="png")
    finally:
        plt.close(fig)
