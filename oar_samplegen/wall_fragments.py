"""Generator 4: walls in the pieces a real scan's segmentation leaves, not one or two instances per side.

A real 3RScan wall is often several instances: the reconstruction's segments break at corners, openings,
furniture in front of it and the scan's edge, so many are short, and the wall below a window is a low piece of
its own. Models trained on whole generated walls call a short or low piece of wall something else (a curtain, a
door, a lamp; a window, a tv, a radiator), and real short and low walls are common (docs/sample-statistics.md).
The wall below each window becomes its own instance (``rooms.Scene.cut_below``, called where the window is
placed). Each room draws how broken its walls are (rooms differ: a few real scans hold a
dozen wall instances in their sub-graphs, most four or five), then each wall piece of generator 3 is cut at the
points of a Poisson process of that rate along it; a cut closer than MIN_PIECE to another is dropped. The cuts
come from a random stream of their own, so the room and its objects (labels, places, sizes) are generator 3's; the
objects on a wall hang on the piece behind them (below a window: on the low piece), and the vertex noise is drawn
again.
"""
from __future__ import annotations

import numpy as np

MEAN_CUTS_PER_M = 1.0  # mean over rooms of the cut rate along walls (cuts per metre), exponentially distributed
MIN_PIECE = 0.15  # metres: no wall piece shorter than this
# The stream of oar_samplegen.plan.env_rng an environment's cuts come from (beside its scans' and surfaces').
WALL_STREAM = 1 << 21


def cut_rate(rng: np.random.Generator) -> float:
    """One room's rate of cuts per metre of wall."""
    return float(rng.exponential(MEAN_CUTS_PER_M))


def cut(cuts: list[float], rate: float, rng: np.random.Generator) -> list[float]:
    """cuts: sorted positions along a wall side, from 0 to its length (the ends included) -> the same with each
    piece cut again at Poisson(rate) points, no piece shorter than MIN_PIECE (a short end piece joins its
    neighbour). The original cuts are kept."""
    out = [cuts[0]]
    for u0, u1 in zip(cuts[:-1], cuts[1:]):
        inner = np.sort(rng.uniform(u0, u1, rng.poisson(rate * (u1 - u0))))
        for u in inner:
            if u - out[-1] >= MIN_PIECE and u1 - u >= MIN_PIECE:
                out.append(float(u))
        out.append(u1)
    return out
