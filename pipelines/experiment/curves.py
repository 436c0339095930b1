"""The training curves behind a report: validation SGCls mR@50 per epoch of every trained run, one line per seed,
and whether each training passed the convergence rule (``schedule.converged``), as a picture and a markdown table.
A row that evaluates another row's checkpoints has no curve of its own and is left out."""
from __future__ import annotations

import math
from pathlib import Path

from pipelines.experiment.schedule import CONVERGED_WITHIN, last_quarter_gain

PANELS_PER_LINE = 4


def trained_curves(runs: dict, order: list[str]) -> dict[str, dict[int, list]]:
    """{row: {seed: validation curve}} for the rows of ``order`` whose trainings recorded a curve the rule can
    read (at least 4 validated epochs), seeds in order."""
    out = {}
    for name in order:
        curves = {}
        for m in runs[name]:
            train = m.get("train") or {}
            curve = train.get("val_sgcls_mR@50")
            if curve and "evaluates" not in train and last_quarter_gain(curve) is not None:
                curves[m["seed"]] = curve
        if curves:
            out[name] = dict(sorted(curves.items()))
    return out


def curves_markdown(curves: dict[str, dict[int, list]]) -> list[str]:
    """The report's section: the rule, then per row how many trainings passed it and each seed's last-quarter gain
    and best epoch."""
    lines = [f"The rule: a training has converged when validation SGCls mR@50 over the last quarter of its epochs "
             f"is less than {CONVERGED_WITHIN:g} points above its best before them. The gain is that difference. A "
             "trained row not listed has no curve the rule can read in its metrics files (under 4 validated epochs, "
             "or none recorded).", "",
             "| row | epochs | converged | last-quarter gain by seed | best epoch by seed |", "|---|---|---|---|---|"]
    for name, by_seed in curves.items():
        gains = {s: last_quarter_gain(c) for s, c in by_seed.items()}
        passed = sum(g < CONVERGED_WITHIN for g in gains.values())
        epochs = sorted({len(c) for c in by_seed.values()})
        best = {s: _best_epoch(c) for s, c in by_seed.items()}
        lines.append(f"| {name} | {'/'.join(map(str, epochs))} | {passed} of {len(gains)} | "
                     + ", ".join(f"{s}: {g:+.1f}" for s, g in gains.items()) + " | "
                     + ", ".join(f"{s}: {b}" for s, b in best.items()) + " |")
    return lines


def _best_epoch(curve: list) -> int:
    """The epoch (from 1) of a curve's best value, the first of equal ones: the epoch best.pt holds."""
    values = [-math.inf if v is None else v for v in curve]
    return 1 + values.index(max(values))


def plot_curves(curves: dict[str, dict[int, list]], path: Path) -> None:
    """One panel per row: each seed's curve against the epoch, the last quarter (what the rule reads) shaded."""
    from pipelines.reports.evaluate_report import _pyplot, save_png

    plt = _pyplot()
    cols = min(PANELS_PER_LINE, len(curves))
    lines = math.ceil(len(curves) / cols)
    fig, axes = plt.subplots(lines, cols, figsize=(3.6 * cols, 2.8 * lines), squeeze=False, sharey=True)
    for ax, (name, by_seed) in zip(axes.flat, curves.items()):
        n = max(len(c) for c in by_seed.values())
        ax.axvspan(n - n // 4 + 0.5, n + 0.5, color="0.9", label="last quarter")
        for seed, c in by_seed.items():
            at = [e for e, v in enumerate(c) if v is not None]  # validated epochs only: a line, not dots
            ax.plot([e + 1 for e in at], [c[e] for e in at], marker=".", ms=3,
                    label=f"seed {seed} ({last_quarter_gain(c):+.1f})")
        passed = sum(last_quarter_gain(c) < CONVERGED_WITHIN for c in by_seed.values())
        ax.set_title(f"{name}: {passed} of {len(by_seed)} converged", fontsize=9)
        ax.set_xlabel("epoch", fontsize=8)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(curves):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("val. SGCls mR@50 (%)", fontsize=8)
    save_png(fig, path)
