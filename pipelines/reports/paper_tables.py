"""The paper's Tables 1-4 as data: which metric each column reads, how many digits it shows, and how a cell is
written. The text tables of `oar evaluate` (evaluate_report) and the markdown tables of `oar experiment`
(experiment.report) both lay out these columns, so a column, its digits and the cell format are said here once.

A metrics frame is evaluate's ``{family: {key: value}, "dep_mR@50": .., "ind_mR@50": ..}`` for one observer frame;
a seed group holds ``group[part]["frames"][frame]`` with part "mean" or "std" (see pipelines.evaluate.aggregate).
"""
from __future__ import annotations

from dataclasses import dataclass

from oar_data.frames import CARDINAL

FAMILY_NAMES = {"object": "Object", "predicate": "Predicate", "triplet": "Triplet", "sgcls": "SGCls",
                "predcls": "PredCls"}
CARDINAL_FRAMES = tuple(str(t) for t in CARDINAL)  # Table 3's columns, as the frames' keys in metrics


@dataclass(frozen=True)
class Column:
    """One column: ``family`` / ``key`` of a metrics frame, read in ``frame`` (None: the table's reference frame)."""

    name: str
    family: str
    key: str
    digits: int = 1
    frame: str | None = None


def _column(family: str, key: str, digits: int = 1, frame: str | None = None) -> Column:
    prefix = "" if frame is None else f"{frame}° "
    return Column(f"{prefix}{FAMILY_NAMES[family]} {key}", family, key, digits, frame)


# Table 1: object, predicate and triplet recall in the reference frame, two decimals as the paper.
TABLE1 = tuple(_column(f, k, 2) for f, k in (("object", "R@1"), ("object", "R@5"), ("predicate", "R@1"),
                                               ("predicate", "R@3"), ("triplet", "R@50"), ("triplet", "R@100")))
# Table 2: SGCls and PredCls R and mR at K = 20 / 50 / 100, shown three to a cell ("R@20/50/100").
TABLE2_K = (20, 50, 100)
TABLE2 = tuple(_column(f, f"{kind}@{k}") for f in ("sgcls", "predcls") for kind in ("R", "mR") for k in TABLE2_K)
# Table 3: PredCls per cardinal frame; each key is a scalar of the frame (R@50 is PredCls R@50).
TABLE3 = (("R@50", "Overall R@50"), ("dep_mR@50", "Observer-Dependent mR@50"),
          ("ind_mR@50", "Observer-Independent mR@50"))
# Table 4: the ablation, plus 90° Triplet mR@50 (two decimals for Triplet, one otherwise, as the paper).
TABLE4 = (_column("triplet", "R@50", 2), _column("triplet", "mR@50", 2), _column("sgcls", "R@50"),
          _column("sgcls", "mR@50"), _column("predcls", "R@50"), _column("predcls", "mR@50"),
          _column("predcls", "R@50", frame="90"), _column("predcls", "mR@50", frame="90"),
          _column("triplet", "mR@50", 2, frame="90"))
TABLE4_COLUMNS = tuple(c.name for c in TABLE4)


def column_values(group: dict, part: str, columns: tuple[Column, ...], ref: str) -> list:
    """``group[part]`` ("mean" or "std") read at ``columns``; None where the frame or the metric is absent
    (a frame not evaluated; Triplet mR@50 in metrics that predate it)."""
    frames = group[part]["frames"]
    out = []
    for c in columns:
        f = frames.get(c.frame or ref)
        out.append(None if f is None else f[c.family].get(c.key))
    return out


def frames_mean_and_worst(values: list) -> tuple:
    """(mean, lowest) of a Table-3 key's values at the cardinal frames; None for both unless all are known."""
    if not values or any(v is None for v in values):
        return None, None
    return sum(values) / len(values), min(values)


def table3_value(frame: dict, key: str):
    """A Table-3 key of one metrics frame."""
    return frame["predcls"]["R@50"] if key == "R@50" else frame[key]


def switches(model: dict) -> list[str]:
    """The paper's Table-4 check marks: FSOE (the frame-stable encoder), Spec. (two specialised relation
    pathways), OAGE (observer-aware descriptors)."""
    mark = lambda on: "✓" if on else ""  # noqa: E731
    return [mark(model.get("encoder") == "fsoe"), mark(model.get("specialize")), mark(model.get("oage"))]


# ----------------------------------------------------------------------------------------------- cells
@dataclass(frozen=True)
class CellStyle:
    plus_minus: str   # between a mean and its std
    missing: str      # an undefined value
    minus: str        # the sign of a negative difference


TEXT = CellStyle("±", "-", "-")         # fixed-width text tables: ASCII, as narrow as possible
MARKDOWN = CellStyle(" ± ", "–", "−")   # results.md: typographic dash and minus


def cell(mean, std=None, digits: int = 1, style: CellStyle = TEXT) -> str:
    """"86.0", "86.0±0.3" for a seed group, the style's dash when undefined."""
    if mean is None:
        return style.missing
    return f"{mean:.{digits}f}" + (f"{style.plus_minus}{std:.{digits}f}" if std is not None else "")


def signed(value, style: CellStyle = TEXT) -> str:
    """A difference with its sign ("+1.2", "-3.4"), the style's dash when undefined."""
    return style.missing if value is None else f"{value:+.1f}".replace("-", style.minus)
