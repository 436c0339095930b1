"""What `oar evaluate` shows and writes: text tables laid out like the paper's Tables 1-4 (one row per seed group,
mean ± std), metrics.json, metrics.csv (one row per checkpoint × frame), dense.csv, and PNGs; the dense sweep's
tables say what its directional metrics are scored against (the generator's rule labels, or nothing: C_ind
only). Every file is written through oar_data.atomic.atomic_path (a temporary name, renamed when complete, removed
on failure; a full disk is a DiskFullError naming the file), so a kill never leaves a half-written one.
"""
from __future__ import annotations

import csv
import io
from contextlib import ExitStack
from pathlib import Path

from oar_data.atomic import atomic_path, check_file_targets, dumps, names_full_disk
from oar_data.layout import (
    DENSE_CSV,
    DENSE_PNG,
    METRICS_CSV,
    METRICS_JSON,
    OVERALL_PNG,
    PER_PREDICATE_PNG,
    TABLES_TXT,
)
from oar_eval.metrics import SCENE_KEYS
from pipelines.reports.paper_tables import (
    TABLE1,
    TABLE2,
    TABLE2_K,
    TABLE3,
    TABLE4,
    cell,
    column_values,
    frames_mean_and_worst,
    signed,
    switches,
    table3_value,
)

# The files of `oar evaluate --out` (their names in oar_data.layout).
OUTPUTS = (METRICS_JSON, METRICS_CSV, TABLES_TXT, OVERALL_PNG, PER_PREDICATE_PNG)
DENSE_OUTPUTS = (DENSE_CSV, DENSE_PNG)

_FAMILIES = (("predcls", SCENE_KEYS), ("sgcls", SCENE_KEYS), ("object", ("R@1", "R@5")),
             ("predicate", ("R@1", "R@3")), ("triplet", ("R@50", "R@100")))


# ----------------------------------------------------------------------------------------------- text tables
def text_table(title: str, spans: list[tuple[str, int]], columns: list[str], rows: list[list[str]]) -> str:
    """A plain-text table: a spanning header (name, number of columns), column names, then the rows."""
    widths = [max(len(columns[c]), *(len(r[c]) for r in rows)) for c in range(len(columns))]
    col = 0
    for name, n in spans:  # widen a span's last column when its name is wider than the span
        need = len(name) - (sum(widths[col:col + n]) + 2 * (n - 1))
        if need > 0:
            widths[col + n - 1] += need
        col += n
    line = lambda cells: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    top, col = [], 0
    for name, n in spans:
        top.append(name.center(sum(widths[col:col + n]) + 2 * (n - 1)))
        col += n
    body = [line(columns)] + [line(r) for r in rows]
    rule = "-" * max(len(b) for b in body)
    return "\n".join([title, rule, "  ".join(top), *body[:1], rule, *body[1:], rule])


def reference_frame(result: dict) -> str:
    return "0" if 0 in result["frames"] else str(result["frames"][0])


def table1(result: dict) -> str:
    """Object R@1/5, Predicate R@1/3, Triplet R@50/100 in the reference frame (two decimals, as the paper)."""
    f = reference_frame(result)
    rows = []
    for label, g in result["groups"].items():
        rows.append([label] + [cell(m, s, c.digits) for m, s, c in zip(column_values(g, "mean", TABLE1, f),
                                                                         column_values(g, "std", TABLE1, f), TABLE1)])
    return text_table(f"Table 1: standard 3DSGG ({f}°)", [("", 1), ("Object", 2), ("Predicate", 2), ("Triplet", 2)],
                      ["Model", "R@1", "R@5", "R@1", "R@3", "R@50", "R@100"], rows)


def table2(result: dict) -> str:
    """SGCls / PredCls R@{20/50/100} and mR@{20/50/100} with graph constraint in the reference frame."""
    f = reference_frame(result)
    rows = []
    for label, g in result["groups"].items():
        m, s = column_values(g, "mean", TABLE2, f), column_values(g, "std", TABLE2, f)
        n = len(TABLE2_K)
        rows.append([label] + ["/".join(cell(m[i + j], s[i + j]) for j in range(n)) for i in range(0, len(m), n)])
    return text_table(f"Table 2: SGCls and PredCls, graph constraint ({f}°)", [("", 1), ("SGCls", 2), ("PredCls", 2)],
                      ["Method", "R@{20/50/100}", "mR@{20/50/100}", "R@{20/50/100}", "mR@{20/50/100}"], rows)


def table3(result: dict) -> str:
    """PredCls Overall R@50, Observer-Dependent and Observer-Independent mR@50 per frame, Δ against 0°.

    Δ is taken from the unrounded means, so it can differ by 0.1 from the difference of the printed cells
    (79.96 → "80.0", 68.24 → "68.2", Δ "-11.7")."""
    frames = [str(t) for t in result["frames"]]
    keys = TABLE3
    summary = len(frames) > 1  # the mean and the worst of the frames
    columns = ["Model"]
    for _ in keys:
        columns += [c for t in frames for c in ([f"{t}°"] if t == "0" or "0" not in frames else [f"{t}°", f"Δ{t}°"])]
        columns += ["mean", "worst"] if summary else []
    rows = []
    for label, g in result["groups"].items():
        row = [label]
        for key, _ in keys:
            for t in frames:
                row.append(cell(table3_value(g["mean"]["frames"][t], key), table3_value(g["std"]["frames"][t], key)))
                if t != "0" and "0" in frames:
                    row.append(signed(g["mean"]["delta"][t][key]))
            if summary:
                values = [table3_value(g["mean"]["frames"][t], key) for t in frames]
                row += [cell(v) for v in frames_mean_and_worst(values)]
        rows.append(row)
    per = (len(columns) - 1) // len(keys)
    return text_table("Table 3: PredCls under cardinal observer-frame reorientation",
                      [("", 1)] + [(name, per) for _, name in keys], columns, rows)


def table4(result: dict) -> str:
    """Ablation of components, laid out as the paper's Table 4 (plus 90° Triplet mR@50): the switches, then
    Triplet / SGCls / PredCls R@50 and mR@50 in the reference frame and PredCls at 90° (two decimals for Triplet,
    one otherwise, as the paper)."""
    f = reference_frame(result)
    rows = []
    for label, g in result["groups"].items():
        means, stds = column_values(g, "mean", TABLE4, f), column_values(g, "std", TABLE4, f)
        rows.append([label] + switches(g["model"]) + [cell(m, s, c.digits) for m, s, c in zip(means, stds, TABLE4)])
    return text_table(f"Table 4: ablation of components ({f}°; and 90° PredCls)",
                      [("", 4), ("Triplet", 2), ("SGCls", 2), ("PredCls", 2), ("90° PredCls", 2), ("90° Triplet", 1)],
                      ["Model", "FSOE", "Spec.", "OAGE", "R@50", "mR@50", "R@50", "mR@50", "R@50", "mR@50", "R@50",
                       "mR@50", "mR@50"], rows)


def table_dense(result: dict) -> str:
    """C_ind-restricted PredCls R@50 and mR@50 at every dense angle (see evaluate.dense_metrics)."""
    angles = [str(a) for a in result["dense_angles"]]
    rows = []
    for label, g in result["groups"].items():
        if "dense" in g["mean"]:
            rows.append([label] + [cell(g["mean"]["dense"][a][k], g["std"]["dense"][a][k])
                                   for k in ("cind_R@50", "cind_mR@50") for a in angles])
    columns = ["Model"] + [f"{a}°" for a in angles] * 2
    return text_table("Dense sweep: PredCls restricted to C_ind (22 predicates), every angle",
                      [("", 1), ("C_ind R@50", len(angles)), ("C_ind mR@50", len(angles))], columns, rows)


RULE_KEYS = (("rule_R@50", "PredCls R@50"), ("rule_dep_mR@50", "directional mR@50"))


def worst_angle(values: dict) -> tuple[str, float] | None:
    """values: {angle: number or None} -> (angle, lowest number), the first such angle; None when none is defined."""
    defined = [(a, v) for a, v in values.items() if v is not None]
    return min(defined, key=lambda av: av[1]) if defined else None


def table_rule(result: dict) -> str:
    """PredCls R@50 and directional mR@50 against the benchmark's rule labels at every dense angle that has them,
    with the worst angle and its drop from 0° (one row per model and metric)."""
    angles = [str(a) for a in result["dense_angles"]]
    rows = []
    for label, g in result["groups"].items():
        if "dense" not in g["mean"]:
            continue
        mean, std = g["mean"]["dense"], g["std"]["dense"]
        for key, name in RULE_KEYS:
            worst = worst_angle({a: mean[a].get(key) for a in angles})
            zero = mean.get("0", {}).get(key)
            drop = "-" if worst is None or zero is None else f"{worst[1] - zero:+.1f} at {worst[0]}°"
            rows.append([label, name] + [cell(mean[a].get(key), std[a].get(key)) for a in angles]
                        + ["-" if worst is None else cell(worst[1], None), drop])
    columns = ["Model", "metric"] + [f"{a}°" for a in angles] + ["worst", "worst - 0°"]
    return text_table("Dense sweep: PredCls against the generator's rule labels at each angle (generated data)",
                      [("", 2), ("angle θ", len(angles)), ("", 2)], columns, rows)


def dense_title(result: dict) -> str:
    """What the dense sweep shows, and at which step (a title)."""
    angles = result["dense_angles"]
    step = angles[1] - angles[0] if len(angles) > 1 else 360
    if result.get("dense_labels") == "rule":
        return (f"PredCls R@50 and directional mR@50 against the generator's rule labels, and the observer-independent "
                f"predicates, every {step}°")
    return f"observer-independent PredCls every {step}°"


def dense_note(result: dict) -> str:
    """One line: what the dense sweep's directional metrics are scored against."""
    if result.get("dense_labels") == "rule":
        return ("Dense sweep labels: the generator's rule at each angle (oar_directional_rule.json); the Table-3 "
                "columns at 0/90/180/270° use the reference labels re-indexed by Π_θ.")
    return ("Dense sweep labels: none beyond the reference frame (these shards hold no rule labels, as real data "
            "has none): off the cardinal frames only the 22 C_ind predicates are measured.")


def legend(result: dict) -> str:
    """Which checkpoints each row aggregates (mean ± sample std over seeds)."""
    lines = [f"Rows: {result['split']} split, {result['n_subgraphs']} sub-graphs of {result['shards']}; "
             "mean ± std (ddof 1) over checkpoints that differ only by seed"]
    for label, g in result["groups"].items():
        lines.append(f"  {label}: {g['n']} checkpoint(s), seeds {g['seeds']}: {', '.join(g['members'])}")
    return "\n".join(lines)


def render_tables(result: dict) -> str:
    parts = [table1(result), table2(result), table3(result), table4(result)]
    if result["dense_angles"]:
        parts.append(table_dense(result))
        if result.get("dense_labels") == "rule":
            parts.append(table_rule(result))
        parts.append(dense_note(result))
    return "\n\n".join(parts + [legend(result)]) + "\n"


# ----------------------------------------------------------------------------------------------- plots
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _nan(v) -> float:
    return float("nan") if v is None else float(v)


def save_png(fig, path: Path) -> None:
    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")  # format: the temporary name ends in .tmp
    finally:
        _pyplot().close(fig)


def plot_table(path: Path, title: str, columns: list[str], series: dict, reference: dict | None = None,
               ylabel: str = "%") -> None:
    """One table as grouped bars: a group per column, a bar per row label (height = mean, error bar = std).

    series: {label: [(mean, std), ...] one per column, None where undefined}; reference: {label: [value or None
    per column]}, published numbers for the same rows, drawn as black diamonds on the row's bars."""
    import numpy as np

    plt = _pyplot()
    labels = list(series)
    fig, ax = plt.subplots(figsize=(max(8.0, 0.55 * len(columns) * max(2, len(labels))), 4.2))
    width = 0.8 / max(1, len(labels))
    x = np.arange(len(columns))
    marked = False
    for k, label in enumerate(labels):
        offset = x + (k - (len(labels) - 1) / 2) * width
        means = [_nan(None if v is None else v[0]) for v in series[label]]
        errs = [0.0 if v is None or v[1] is None else v[1] for v in series[label]]
        ax.bar(offset, means, width, yerr=errs, capsize=2, label=label)
        ref = (reference or {}).get(label)
        if ref is not None:
            ax.plot(offset, [_nan(v) for v in ref], "D", color="black", markersize=4,
                    label=None if marked else "published (the paper)")
            marked = True
    ax.set_xticks(x)
    ax.set_xticklabels(columns, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=min(4, len(labels) + 1))
    save_png(fig, path)


def plot_frames(path: Path, frames: list[str], panels: list[tuple[str, str]], series: dict,
                reference: dict | None = None) -> None:
    """One panel per metric against the frame θ: a line (mean ± std) per row label; reference: {label: {metric:
    [value or None per frame]}} drawn dashed in the row's colour (published numbers for the same row).

    series: {label: {metric: [(mean, std) or None per frame]}}, the metrics the keys of ``panels`` (key, title)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.7 * len(panels), 4), sharex=True, squeeze=False)
    xs = [int(t) for t in frames]
    for ax, (key, name) in zip(axes[0], panels):
        for label, values in series.items():
            v = values[key]
            line = ax.errorbar(xs, [_nan(None if e is None else e[0]) for e in v],
                               yerr=[0.0 if e is None or e[1] is None else e[1] for e in v], marker="o", capsize=3,
                               label=label)
            ref = (reference or {}).get(label, {}).get(key)
            if ref is not None:
                ax.plot(xs, [_nan(r) for r in ref], "--", marker="x", color=line[0].get_color(),
                        label=f"{label}: the paper")
        ax.set_xticks(xs)
        ax.set_xlabel("frame θ (°)")
        ax.set_ylabel("%")
        ax.set_title(name)
    axes[0, 0].legend(fontsize=7)
    save_png(fig, path)


def plot_overall(result: dict, path: Path) -> None:
    """PredCls Overall R@50, dep mR@50 and ind mR@50 per frame, one line (mean ± std) per model compared."""
    frames = [str(t) for t in result["frames"]]
    panels = [(key, f"PredCls {name}") for key, name in TABLE3]
    series = {label: {key: [(table3_value(g["mean"]["frames"][t], key), table3_value(g["std"]["frames"][t], key))
                            for t in frames] for key, _ in TABLE3} for label, g in result["groups"].items()}
    plot_frames(path, frames, panels, series)


def plot_per_predicate(result: dict, path: Path) -> None:
    """Per-predicate PredCls R@50 bars, one panel per frame, one bar per model (directional names in red)."""
    import numpy as np

    plt = _pyplot()
    frames, groups = [str(t) for t in result["frames"]], list(result["groups"].items())
    pers = [g["mean"]["frames"][t]["per_predicate_R@50"] for _, g in groups for t in frames]
    names = [n for n in pers[0] if any(p[n] is not None for p in pers)]  # drop predicates that never occur
    fig, axes = plt.subplots(len(frames), 1, figsize=(max(12, 0.5 * len(names) * max(1, len(groups) / 2)),
                                                      2.8 * len(frames)), squeeze=False)
    width = 0.8 / len(groups)
    x = np.arange(len(names))
    for ax, t in zip(axes[:, 0], frames):
        for k, (label, g) in enumerate(groups):
            per = g["mean"]["frames"][t]["per_predicate_R@50"]
            ax.bar(x + (k - (len(groups) - 1) / 2) * width, [per[n] if per[n] is not None else 0.0 for n in names],
                   width, label=label)
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
        for tick in ax.get_xticklabels():
            tick.set_color("tab:red" if tick.get_text() in ("left", "right", "front", "behind") else "black")
        ax.set_ylabel(f"R@50 at {t}° (%)")
    axes[0, 0].legend(fontsize=7, ncol=min(4, len(groups)))
    save_png(fig, path)


def plot_dense(result: dict, path: Path) -> None:
    """C_ind-restricted PredCls R@50 / mR@50 against the angle; Table-3 values as markers at cardinal angles; with
    rule labels, PredCls R@50 / directional mR@50 against them as dashed lines at every angle that has them."""
    plt = _pyplot()
    angles = [str(a) for a in result["dense_angles"]]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, key, card, (rule, _) in zip(axes, ("cind_R@50", "cind_mR@50"), ("R@50", "dep_mR@50"), RULE_KEYS):
        for label, g in result["groups"].items():
            if "dense" not in g["mean"]:
                continue
            d = g["mean"]["dense"]
            line, = ax.plot([int(a) for a in angles], [_nan(d[a][key]) for a in angles], marker=".",
                            label=f"{label} {key}")
            at = [a for a in angles if card in d[a]]
            ax.plot([int(a) for a in at], [_nan(d[a][card]) for a in at], "s", mfc="none", color=line.get_color(),
                    label=f"{label} {card} (cardinal)")
            at = [a for a in angles if rule in d[a]]
            if at:
                ax.plot([int(a) for a in at], [_nan(d[a][rule]) for a in at], "--", marker="x",
                        color=line.get_color(), label=f"{label} {rule} (rule labels)")
        ax.set_xticks(range(0, 360, 30))
        ax.set_xlabel("scene rotation θ (°)")
        ax.set_ylabel("%")
        ax.legend(fontsize=7)
    axes[0].set_title("PredCls R@50")
    rule = result.get("dense_labels") == "rule"
    axes[1].set_title("mR@50 (C_ind at every angle; C_dep at " + ("every angle, rule labels)" if rule
                                                                   else "cardinal angles)"))
    save_png(fig, path)


# ----------------------------------------------------------------------------------------------- files
def csv_rows(result: dict) -> tuple[list[str], list[list]]:
    """metrics.csv: one row per checkpoint × frame; scalar metrics, Δ, then per-predicate PredCls R@50."""
    head = ["checkpoint", "label", "georule", "seed", "encoder", "specialize", "oage", "augment", "frame"]
    head += [f"{fam}_{k}" for fam, ks in _FAMILIES for k in ks] + ["dep_mR@50", "ind_mR@50"]
    head += ["delta_R@50", "delta_dep_mR@50", "delta_ind_mR@50"]
    rows = []
    for path, e in result["checkpoints"].items():
        for t, f in e["frames"].items():
            names = list(f["per_predicate_R@50"])
            d = e["delta"].get(t, {})
            rows.append([path, e["label"], e["georule"], e["seed"], *e["model"].values(), t]
                        + [f[fam][k] for fam, ks in _FAMILIES for k in ks] + [f["dep_mR@50"], f["ind_mR@50"]]
                        + [d.get("R@50"), d.get("dep_mR@50"), d.get("ind_mR@50")]
                        + [f["per_predicate_R@50"][n] for n in names])
    names = list(next(iter(next(iter(result["checkpoints"].values()))["frames"].values()))["per_predicate_R@50"])
    return head + [f"R@50[{n}]" for n in names], rows


def dense_rows(result: dict) -> tuple[list[str], list[list]]:
    keys = ("cind_R@50", "cind_mR@50", "R@50", "dep_mR@50", "ind_mR@50")
    keys += tuple(k for k, _ in RULE_KEYS) if result.get("dense_labels") == "rule" else ()
    rows = [[path, e["label"], e["seed"], a] + [d.get(k) for k in keys]
            for path, e in result["checkpoints"].items() if "dense" in e for a, d in e["dense"].items()]
    return ["checkpoint", "label", "seed", "angle", *keys], rows


def to_csv(head: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    w.writerows([["" if v is None else v for v in r] for r in rows])
    return buf.getvalue()


def output_names(dense: bool) -> tuple[str, ...]:
    """The files ``write_outputs`` writes into --out."""
    return OUTPUTS + (DENSE_OUTPUTS if dense else ())


def write_outputs(result: dict, out: Path) -> None:
    """metrics.json, metrics.csv, tables.txt, overall_r50.png, per_predicate_r50.png (+ dense.csv, dense.png): all
    written at their temporary names, then renamed together, so that a failure (a full disk) leaves all the old
    outputs or all the new ones, never a mix."""
    out.mkdir(parents=True, exist_ok=True)
    names = output_names(bool(result["dense_angles"]))
    # An earlier run's outputs this run does not write (its dense sweep) would be read as this run's: removed.
    stale = [out / n for n in output_names(True) if n not in names]
    check_file_targets([*(out / n for n in names), *stale])
    with ExitStack() as stack:
        tmp = {n: stack.enter_context(atomic_path(out / n)) for n in names}
        writers = {METRICS_JSON: lambda p: p.write_text(dumps(result, out / METRICS_JSON, indent=1), "utf-8"),
                   METRICS_CSV: lambda p: p.write_text(to_csv(*csv_rows(result)), "utf-8"),
                   TABLES_TXT: lambda p: p.write_text(render_tables(result), "utf-8"),
                   OVERALL_PNG: lambda p: plot_overall(result, p),
                   PER_PREDICATE_PNG: lambda p: plot_per_predicate(result, p),
                   DENSE_CSV: lambda p: p.write_text(to_csv(*dense_rows(result)), "utf-8"),
                   DENSE_PNG: lambda p: plot_dense(result, p)}
        for name in names:
            with names_full_disk(out / name):
                writers[name](tmp[name])
    for path in stale:
        path.unlink(missing_ok=True)
