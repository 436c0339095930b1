"""`oar experiment --report`: Tables 1-4 in markdown beside the paper's numbers, one PNG per table, the dense
sweep, summary.json and copies of the per-run metrics files, from WORK/experiment.json and WORK/metrics alone.
The columns and cells are those of pipelines.reports.paper_tables, which `oar evaluate`'s text tables use too."""
from __future__ import annotations

import html
import json
import math
import re
from pathlib import Path

from oar_data.atomic import (
    atomic_path,
    check_file_targets,
    check_target,
    writable_error,
    write_text,
)
from oar_data.errors import DiskFullError, FolderError, JSONFormatError, MissingFileError
from oar_data.layout import (
    CURVES,
    DENSE_PNG,
    METRICS_DIR,
    PUBLISHED_DIR,
    READING,
    RECORD_FILE,
    REPORT_FILE,
    RESULTS_DIR,
    RESULTS_MD,
    SUMMARY_JSON,
    TABLES_TXT,
    published_run,
    table_png,
)
from pipelines.experiment.estimates import fmt_duration
from pipelines.experiment.plan import TABLES
from pipelines.experiment.publish import portable, published_record
from pipelines.experiment.work import metrics_path, read_metrics, read_record
from pipelines.reports.paper_tables import (
    CARDINAL_FRAMES,
    MARKDOWN,
    TABLE1,
    TABLE2,
    TABLE2_K,
    TABLE3,
    TABLE4,
    Column,
    cell,
    column_values,
    frames_mean_and_worst,
    signed,
    switches,
    table3_value,
)

# Markdown's inline punctuation that would make text of a plan into markup: emphasis, code, links, table cells.
_MD_PUNCTUATION = re.compile(r"([\\`*_\[\]|~])")


def md_text(value) -> str:
    """A string from a plan (a row's label, a published row's name or source) as literal text in results.md:
    HTML escaped (a `<script>` or `<img onerror>` in a label would run where the page is rendered), markdown
    punctuation backslash-escaped (no links, emphasis or split table cells), on one line (a newline would end the
    list item or table row it is in)."""
    return html.escape(_MD_PUNCTUATION.sub(r"\\\1", " ".join(str(value).split())), quote=False)


def metrics_row(plan_rows: dict, row: str) -> str:
    """The row whose metrics files hold ``row``'s results: a GeoRule row's source, else the row itself (a
    frame-average row has evaluation-only runs of its own)."""
    t = plan_rows.get(row, {})
    return row if t.get("frame_average") else t.get("derive") or row


def collect(work: Path, rec: dict) -> tuple[dict, list[str]]:
    """{row: [metrics of its finished runs, by seed]} for the rows of the record; and the runs not finished.

    A GeoRule row's entries are its source runs' GeoRule entries."""
    rows = rec["plan_data"].get("rows", {})
    finished, missing = {}, []
    for row, seeds in rec["rows"].items():
        source = metrics_row(rows, row)
        got = []
        for seed in seeds:
            key = f"{source}/seed{seed}"
            path = metrics_path(work, source, seed)
            m = read_metrics(path) if key in rec["runs"] and path.exists() else None
            if m is not None and m["config_hash"] == rec["runs"][key]:
                if source != row:
                    if m.get("georule") is None:
                        raise JSONFormatError(path, "georule", f"GeoRule-Hybrid metrics (row {row} derives from it)")
                    m = m | {"result": m["georule"], "row": row}
                got.append(m)
            else:
                missing.append(f"{row}/seed{seed}")
        if got:
            finished[row] = got
    return finished, missing


AS_TRAINED = ".as_trained"


def with_retrained_sources(plan_rows: dict, runs: dict) -> dict:
    """The plan's rows, and before each evaluation-only row whose source was trained again to another checkpoint
    (its metrics hold ``source_result``: schedule._trained_source) a row ``<row>.as_trained`` of those same
    checkpoints measured as trained; ``runs`` gains its entries. So the row is compared with its own checkpoints,
    not with the recorded source run's."""
    out = {}
    for name, t in plan_rows.items():
        got = [m for m in runs.get(name, []) if "source_result" in m]
        if got:
            shown = name + AS_TRAINED
            runs[shown] = [m | {"result": m["source_result"], "row": shown,
                                "model": {**m["model"], "frame_average": False}} for m in got]
            out[shown] = {"label": f"the checkpoints of `{name}` as trained (its source row trained again here, "
                                   "to another checkpoint than the recorded one)", "tables": t.get("tables", [])}
        out[name] = t
    return out


def group_of(row: str, label: str, runs: list[dict]) -> dict:
    """evaluate's seed-group shape (members, seeds, model, n, mean, std) for one row's runs."""
    from pipelines.evaluate import aggregate

    return {"members": [m.get("run_dir", m["row"]) for m in runs], "seeds": [m["seed"] for m in runs],
            "model": runs[0]["model"], "georule": False, "n": len(runs), "label": label,
            **aggregate([m["result"] for m in runs])}


def result_for(groups: dict, runs: dict, names: list[str]) -> dict:
    """An evaluate-shaped result of the named rows (what the evaluate_report tables and plots take)."""
    from pipelines.reports.evaluate_report import RULE_KEYS

    first = next(runs[n][0] for n in names if n in runs)  # the named rows' own: another row may have no sweep
    sweep = first["result"].get("dense") or {}
    # the runs' own records say whether the sweep was scored against rule labels, as evaluate's result does
    rule = any(key in angle for angle in sweep.values() for key, _ in RULE_KEYS)
    return {"split": first.get("split", "validation"), "n_subgraphs": first["n_subgraphs"], "shards": "shards",
            "frames": [int(f) for f in first["result"]["frames"]], "dense_angles": first.get("dense_angles", []),
            **({"dense_labels": "rule" if rule else "none"} if sweep else {}),
            "groups": {n: groups[n] for n in names if n in groups}}


CARDINAL_KEYS = ("predcls_R@50", "dep_mR@50", "ind_mR@50", "sgcls_mR@50")


def summary(scale: str, groups: dict, runs: dict, rec: dict) -> dict:
    """docs/results/summary.json: per row its seeds, epochs and optimiser steps per run and, per frame, PredCls R@50
    mean and std, Observer-Dependent and -Independent mR@50, SGCls mR@50 and R@50 and object R@1 (percent, means
    over seeds; std null for one seed); "cardinal": the mean and the worst of the first four over the cardinal
    frames; "steps_by_seed" where the seeds' steps differ; "dense": the sweep's values per angle and, per key, the
    worst angle and its value (null for a row the plan gives no sweep);
    "train_fraction" (rows on a share of the train scans) and "pretrain" (rows whose encoder starts from `oar
    pretrain`: pretraining_of)."""
    out = {}
    for name, g in groups.items():
        frames = {}
        for t, m in g["mean"]["frames"].items():
            s = g["std"]["frames"][t]
            frames[t] = {"predcls_R@50": m["predcls"]["R@50"], "predcls_R@50_std": s["predcls"]["R@50"],
                         "dep_mR@50": m["dep_mR@50"], "ind_mR@50": m["ind_mR@50"], "sgcls_mR@50": m["sgcls"]["mR@50"],
                         "object_R@1": m["object"]["R@1"], "sgcls_R@50": m["sgcls"]["R@50"]}
        row = {"seeds": g["seeds"], "epochs": _same(r["train"].get("epochs") for r in runs[name] if "train" in r),
               "steps": _same(_steps(r, rec) for r in runs[name]), "frames": frames,
               "cardinal": _mean_and_worst(frames, CARDINAL_KEYS)}
        fraction = _same(_train_fraction(r) for r in runs[name])
        if fraction != 1:
            row["train_fraction"] = fraction
        pretraining = pretraining_of(runs[name])
        if pretraining is not None:
            row["pretrain"] = pretraining
        if row["steps"] is None and len(runs[name]) > 1:  # e.g. rows on a share of the scans: each seed its own
            row["steps_by_seed"] = {str(r["seed"]): _steps(r, rec) for r in runs[name]}
        dense = g["mean"].get("dense")
        row["dense"] = None if dense is None else {"angles": dense,
                                                   "worst": _mean_and_worst(dense, _dense_keys(dense))["worst"]}
        out[name] = row
    return {"scale": scale, "rows": out}


def _same(values):
    """The one value all runs of a row share (None when they differ or none is known)."""
    values = set(v for v in values if v is not None)
    return values.pop() if len(values) == 1 else None


def _train_fraction(run: dict) -> float:
    return run.get("config", {}).get("train", {}).get("train_fraction", 1.0)


def pretraining_of(runs: list[dict]) -> dict | None:
    """The one pretraining a row's runs start from (their metrics' train.pretrain): its key, options, train objects,
    linear-probe accuracies and seconds (wall_s: the sitting that finished it; epoch_seconds: its steps); None for
    a row from random weights or one whose runs started from different pretrainings."""
    records = [r.get("train", {}).get("pretrain") for r in runs]
    if not records or records[0] is None or any(p is None or p["hash"] != records[0]["hash"] for p in records):
        return None
    return {k: records[0][k] for k in ("key", "options", "objects", "probe_acc", "epoch_seconds", "wall_s",
                                       "resumed", "threads")}


def _steps(run: dict, rec: dict) -> int | None:
    """Optimiser steps of a run: recorded by the trainer, or for records from before that, its epochs times the
    batches of one epoch on one process (world size 1, as `oar experiment` trains)."""
    train = run.get("train", {})
    if "steps" in train:
        return train["steps"]
    from oar_data.stream import augment_views

    views = augment_views(run.get("model", {}).get("augment", "none"))
    batch = run.get("config", {}).get("train", {}).get("batch_size", 8)
    n = rec.get("shards", {}).get("subgraphs", {}).get("train")
    return None if n is None or "epochs" not in train else train["epochs"] * math.ceil(n * views / batch)


def _dense_keys(dense: dict) -> tuple[str, ...]:
    first = next(iter(dense.values()), {})
    return tuple(k for k in first if isinstance(first[k], (int, float)) or first[k] is None)


def _mean_and_worst(by_angle: dict, keys: tuple[str, ...]) -> dict:
    """{"mean": {key: mean over the angles}, "worst": {key: {"angle", "value"}}} (angles without the key skipped)."""
    mean, worst = {}, {}
    for key in keys:
        values = {a: v[key] for a, v in by_angle.items() if v.get(key) is not None}
        if values:
            mean[key] = sum(values.values()) / len(values)
            angle = min(values, key=lambda a: values[a])
            worst[key] = {"angle": int(angle), "value": values[angle]}
    return {"mean": mean, "worst": worst}


def _nan_to_none(values: list) -> list:
    return [None if v is None or (isinstance(v, float) and math.isnan(v)) else v for v in values]


def _md(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


# Table 5 (not the paper's): what pretraining the encoder gives, with all and with a share of the train scans.
PRETRAINING_COLUMNS = (Column("Object R@1", "object", "R@1", 2), Column("SGCls R@50", "sgcls", "R@50"),
                       Column("SGCls mR@50", "sgcls", "mR@50"), Column("PredCls R@50", "predcls", "R@50"),
                       Column("90° PredCls R@50", "predcls", "R@50", frame="90"))
PRETRAINING_LEAD = ["pretrained", "train scans", "steps"]
COLUMNS = {1: TABLE1, 2: TABLE2, 4: TABLE4, 5: PRETRAINING_COLUMNS}  # Table 3 is its keys at every cardinal frame
TABLE3_FRAMES = len(CARDINAL_FRAMES)


def table_values(g: dict, table: int, part: str, ref: str = "0") -> list:
    """One row of a table as numbers (mean or std), in the column order of the table's published values."""
    if table == 3:
        frames = g[part]["frames"]
        return [table3_value(frames[t], key) if t in frames else None for key, _ in TABLE3 for t in CARDINAL_FRAMES]
    return column_values(g, part, COLUMNS[table], ref)


def published_row(plan_data: dict, table: int, row: str) -> dict | None:
    """{"name", "values"} the paper publishes for ``row`` in ``table`` (NaN -> None), or None."""
    entry = plan_data.get("published", {}).get(f"table{table}", {}).get(row)
    if not isinstance(entry, dict):
        return None
    return {"name": entry.get("name", row), "values": _nan_to_none(list(entry.get("values", [])))}


def pretraining_lead(runs: list[dict], rec: dict) -> list[str]:
    """Table 5's first cells of a row: pretrained or not, its share of the train scans, its fine-tuning steps (their
    range where the seeds' subsets of the scans differ in size)."""
    fraction = _same(_train_fraction(r) for r in runs)
    steps = sorted(set(s for s in (_steps(r, rec) for r in runs) if s is not None))
    return ["✓" if pretraining_of(runs) else "", "–" if fraction is None else f"{100 * fraction:g} %",
            "–" if not steps else str(steps[0]) if len(steps) == 1 else f"{steps[0]}–{steps[-1]}"]


def markdown_table(table: int, groups: dict, plan_data: dict, lead: dict | None = None) -> str:
    """Our rows (mean ± std over seeds) with the paper's published numbers for the same rows beneath them;
    ``lead``: Table 5's first cells per row (pretraining_lead)."""
    source = plan_data.get("published", {}).get("source", "the paper")
    per = len(TABLE2_K)
    if table == 2:
        head = [f"{c.name}/{'/'.join(map(str, TABLE2_K[1:]))}" for c in TABLE2[::per]]
    elif table == 3:
        short = {"R@50": "R@50", "dep_mR@50": "dep mR@50", "ind_mR@50": "ind mR@50"}
        head = [h for key, _ in TABLE3 for h in [f"{short[key]} {t}°" + ("" if t == "0" else " (Δ)")
                                                for t in CARDINAL_FRAMES] + [f"{short[key]} {w}" for w in ("mean",
                                                                                                      "worst")]]
    else:
        head = {4: ["FSOE", "Spec.", "OAGE"], 5: PRETRAINING_LEAD}.get(table, []) + [c.name for c in COLUMNS[table]]

    def cells(mean: list, std: list | None) -> list[str]:
        std = std or [None] * len(mean)
        if table == 2:
            return ["/".join(cell(mean[i + j], std[i + j], style=MARKDOWN) for j in range(per))
                    for i in range(0, len(TABLE2), per)]
        if table == 3:
            out = []
            for i in range(0, len(TABLE3) * TABLE3_FRAMES, TABLE3_FRAMES):
                base = mean[i]
                for j in range(TABLE3_FRAMES):
                    v = mean[i + j]
                    delta = "" if j == 0 else \
                        f" ({signed(None if v is None or base is None else v - base, MARKDOWN)})"
                    out.append(cell(v, std[i + j], style=MARKDOWN) + delta)
                out += [cell(v, style=MARKDOWN) for v in frames_mean_and_worst(mean[i:i + TABLE3_FRAMES])]
            return out
        return [cell(m, s, c.digits, MARKDOWN) for m, s, c in zip(mean, std, COLUMNS[table])]

    rows = []
    for name, g in groups.items():
        pre = switches(g["model"]) if table == 4 else (lead or {}).get(name, ["", "", ""]) if table == 5 else []
        rows.append([f"`{name}` ({g['n']} seed{'s' if g['n'] > 1 else ''})", *pre,
                     *cells(table_values(g, table, "mean"), table_values(g, table, "std") if g["n"] > 1 else None)])
        pub = published_row(plan_data, table, name)
        if pub is not None:
            values = (pub["values"] + [None] * len(head))[:len(head) - len(pre)] if table != 2 else pub["values"]
            rows.append([f"↳ {md_text(source)}: {md_text(pub['name'])}", *[""] * len(pre), *cells(values, None)])
    return _md(["row", *head], rows)


def plot_for(table: int, groups: dict, plan_data: dict, path: Path) -> None:
    """The table's picture: Table 3 per frame (evaluate_report.plot_frames), the others as grouped bars
    (evaluate_report.plot_table); the paper's numbers for the same rows as markers."""
    from pipelines.reports.evaluate_report import plot_frames, plot_table

    def ref(name: str) -> list | None:
        pub = published_row(plan_data, table, name)
        return None if pub is None else pub["values"]

    if table == 3:
        def per_key(values: list) -> dict:
            return {key: values[i * TABLE3_FRAMES:(i + 1) * TABLE3_FRAMES] for i, (key, _) in enumerate(TABLE3)}

        series = {n: {k: list(zip(m, s)) for (k, m), s in zip(per_key(table_values(g, 3, "mean")).items(),
                                                              per_key(table_values(g, 3, "std")).values())}
                  for n, g in groups.items()}
        reference = {n: per_key(ref(n)) for n in groups if ref(n)}
        plot_frames(path, list(CARDINAL_FRAMES), [(k, f"PredCls {name}") for k, name in TABLE3], series, reference)
        return
    series = {n: list(zip(table_values(g, table, "mean"), table_values(g, table, "std"))) for n, g in groups.items()}
    plot_table(path, f"Table {table}", [c.name for c in COLUMNS[table]], series,
               {n: ref(n) for n in groups if ref(n)})


TABLE_TITLES = {1: "Table 1: standard 3DSGG (reference frame)",
                2: "Table 2: SGCls and PredCls with graph constraint (reference frame)",
                3: "Table 3: PredCls under cardinal observer-frame reorientation",
                4: "Table 4: ablation of components",
                5: "Table 5 (not in the paper): FSOE pretrained without labels, with all and with 10 % of the train "
                   "scans"}


def pretraining_text(result: dict, lead: dict) -> str:
    """Table 5 as text: the lead cells (pretraining_lead), then PRETRAINING_COLUMNS in the reference frame."""
    from pipelines.reports.evaluate_report import reference_frame, text_table

    f = reference_frame(result)
    rows = [[label, *lead[label], *(cell(m, s, c.digits) for m, s, c in
                                    zip(column_values(g, "mean", PRETRAINING_COLUMNS, f),
                                        column_values(g, "std", PRETRAINING_COLUMNS, f), PRETRAINING_COLUMNS))]
            for label, g in result["groups"].items()]
    return text_table(f"Table 5: pretraining and label scarcity ({f}°; and 90° PredCls), generated data",
                      [("", 4), ("Object", 1), ("SGCls", 2), ("PredCls", 1), ("90° PredCls", 1)],
                      ["Model", "pretrained", "scans", "steps", "R@1", "R@50", "mR@50", "R@50", "R@50"], rows)


def pretraining_notes(names: list[str], runs: dict) -> list[str]:
    """One markdown line per pretraining the rows ``names`` start from: its options and what it cost."""
    seen, lines = {}, []
    for name in names:
        p = pretraining_of(runs[name])
        if p is not None:
            seen.setdefault(p["key"], (p, []))[1].append(f"`{name}`")
    for key, (p, rows) in seen.items():
        o, probe = p["options"], [f"{a:.1f}" for a in p["probe_acc"] if a is not None]
        lines.append(f"- `{key}` ({', '.join(rows)}): {o['epochs']} epochs of `oar pretrain` (mask ratio "
                     f"{o['mask_ratio']}, seed {o['seed']}, objective {o['objective']}) on the benchmark's "
                     f"{p['objects']} train objects, labels unread: {fmt_duration(p['wall_s'])} of wall time "
                     f"({fmt_duration(p['epoch_seconds'])} of steps; {p['threads']} thread(s)"
                     f"{', resumed' if p['resumed'] else ''}) on the machine that ran it; linear probe on "
                     f"validation after each epoch: {', '.join(probe) or '–'} %.")
    return lines


def report(work: str, out: str) -> dict:
    """Tables 1-4 (text and markdown beside the paper's numbers), one PNG per table, the dense sweep plot,
    summary.json and copies of the per-run metrics files, from WORK/experiment.json and WORK/metrics alone.

    Writes OUT/results.md and OUT/results/{summary.json, tables.txt, table1..5.png, dense.png, curves.png (the
    validation curves, where trainings recorded them), runs/*.json}; a link to OUT/results-reading.md (the
    reading of the numbers, written by hand), if there, ends results.md.
    Returns {"rows", "missing", "files"}.

    OUT is held while it is written (oar_data.folders.owned_folder: one writer, no write through a link in it);
    WORK is only read."""
    from oar_data.folders import owned_folder

    work_p = Path(work)
    rec = read_record(work_p)
    if rec is None:
        raise MissingFileError(work_p / RECORD_FILE, "experiment record",
                               "a work folder of `oar experiment` (it writes experiment.json first)")
    runs, missing = collect(work_p, rec)
    if not runs:
        raise ValueError(f"{work_p / METRICS_DIR}: no finished run of {', '.join(rec['rows'])}; expected at least one "
                         "(run `oar experiment` first)")
    with owned_folder(out, "oar experiment --report") as out_p:
        return _written(work_p, out_p, rec, runs, missing)


def check_old_results(res_dir: Path) -> None:
    """OUT/results, which this report replaces as a whole, holds only what a report writes there (REPORT_FILE, and
    runs/*.json): a link in it is a FolderError (check_target), any other entry one naming it; nothing is deleted."""
    check_target(res_dir)
    if not res_dir.exists():
        return
    if not res_dir.is_dir():
        raise FolderError(res_dir, "not a folder", "the folder of a report's tables and files: move it away, then "
                          "rerun")
    for p in sorted(res_dir.rglob("*")):
        check_target(p)
        rel = p.relative_to(res_dir).parts
        ours = (rel == (PUBLISHED_DIR,) and p.is_dir()) or (p.is_file() and (
            (len(rel) == 1 and REPORT_FILE.fullmatch(p.name) is not None)
            or (len(rel) == 2 and rel[0] == PUBLISHED_DIR and p.name.endswith((".json", ".json.tmp")))))
        if not ours:
            raise FolderError(p, "not a file `oar experiment --report` writes",
                              f"only a report's own files in {res_dir}, which a new report replaces as a whole: move "
                              "it away, then rerun")


def _written(work_p: Path, out_p: Path, rec: dict, runs: dict, missing: list[str]) -> dict:
    """``report``'s files, with OUT held: written whole or not at all. OUT/results is built under a temporary
    folder and results.md under a temporary name, both renamed at the end (a rename needs no disk space), so a
    full disk, a failed plot or a kill leaves the earlier report as it was and no temporary."""
    res_dir, md_path = out_p / RESULTS_DIR, out_p / RESULTS_MD
    check_old_results(res_dir)
    check_file_targets([md_path])
    with atomic_path(md_path) as md_tmp, atomic_path(res_dir) as tmp:
        (tmp / PUBLISHED_DIR).mkdir(parents=True)
        try:
            order, md, files = _compose(work_p, out_p, tmp, rec, runs, missing)
        except DiskFullError as e:  # name the file meant, not its place in the temporary folder
            inside = Path(e.path).is_relative_to(tmp)
            raise (DiskFullError(res_dir / Path(e.path).relative_to(tmp), e.item, e.expected) if inside else e) from e
        try:  # before results/ is renamed into place; a failure here is results.md's, named as such
            md_tmp.write_text("\n".join(md) + "\n", encoding="utf-8")
        except OSError as e:
            raise writable_error(md_path, e) from None
    files = [res_dir / f.relative_to(tmp) for f in files] + [md_path]
    return {"rows": order, "missing": missing, "files": [str(f) for f in files]}


def _compose(work_p: Path, out_p: Path, res_dir: Path, rec: dict, runs: dict, missing: list[str]):
    """The report's files written into ``res_dir`` (the temporary of OUT/results); returns the rows shown, the
    lines of results.md and the files written."""
    from pipelines.experiment.curves import curves_markdown, plot_curves, trained_curves
    from pipelines.reports.evaluate_report import (
        dense_note,
        dense_title,
        plot_dense,
        table1,
        table2,
        table3,
        table4,
        table_dense,
        table_rule,
    )

    plan_rows = with_retrained_sources(rec["plan_data"].get("rows", {}), runs)
    order = [n for n in plan_rows if n in runs]
    groups = {n: group_of(n, plan_rows[n].get("label", n), runs[n]) for n in order}
    files = []
    texts = []
    md = [f"# Results: the paper's Tables 1-4 with `oar experiment` ({rec['scale']} scale)", "",
          "Reproduce with:", "", "```bash", *map(portable, rec["commands"]), "```", "",
          f"Benchmark: `{rec.get('make_samples', '')}`, then `oar preprocess` ({rec['shards']['points']} points per "
          f"object): {rec['shards']['subgraphs']['train']} train / {rec['shards']['subgraphs']['validation']} "
          "validation sub-graphs. Every number is on the validation split, in percent, mean ± sample std over the "
          "seeds. Published numbers are from the paper (OAR, ICCV 2025) on real 3DSSG, beside the row that stands "
          "in for the paper's row; they are a reference for the shape of the results, not a target.", ""]
    if rec.get("precision", "fp32") != "fp32":
        md += [f"Every training ran its forward in {rec['precision']} (`--precision {rec['precision']}`); "
               "evaluation in fp32.", ""]
    lead = {n: pretraining_lead(runs[n], rec) for n in order}
    render = {1: table1, 2: table2, 3: table3, 4: table4, 5: lambda result: pretraining_text(result, lead)}
    for table in TABLES:
        names = [n for n in order if table in plan_rows[n].get("tables", [])]
        if not names:
            continue
        result = result_for(groups, runs, names)
        texts.append(render[table](result))
        png = res_dir / table_png(table)
        plot_for(table, result["groups"], rec["plan_data"], png)
        files.append(png)
        md += [f"## {TABLE_TITLES[table]}", ""]
        if table == 5:
            md += ["On the generated benchmark above, not on real 3DSSG: the paper has no such table. FSOE's "
                   "encoder starts from `oar pretrain` (self-supervised on the benchmark's own train objects) or "
                   "from random weights; the rows on one share F of the train scans make the same fine-tuning steps "
                   "(they train 1/F times the epochs), the pretraining's steps not counted.", "",
                   *pretraining_notes(names, runs), ""]
        md += [markdown_table(table, result["groups"], rec["plan_data"], lead), "",
               f"![{TABLE_TITLES[table]}]({RESULTS_DIR}/{png.name})", ""]
    dense = [n for n in order if plan_rows[n].get("dense") and runs[n][0]["result"].get("dense")]
    if dense:
        result = result_for(groups, runs, dense)
        texts += [table_dense(result)] + ([table_rule(result)] if result.get("dense_labels") == "rule" else [])
        plot_dense(result, res_dir / DENSE_PNG)
        files.append(res_dir / DENSE_PNG)
        md += [f"## Dense sweep: {dense_title(result)}", "", dense_note(result), "",
               f"![dense sweep]({RESULTS_DIR}/{DENSE_PNG})", ""]
    curves = trained_curves(runs, [n for n in order if metrics_row(plan_rows, n) == n])  # a GeoRule row: its source's
    if curves:
        plot_curves(curves, res_dir / CURVES)
        files.append(res_dir / CURVES)
        md += ["## Training curves", "", *curves_markdown(curves), "",
               f"![training curves]({RESULTS_DIR}/{CURVES})", ""]
    planned = rec["plan_data"].get("rows", {})  # its labels are text; with_retrained_sources' own are markdown
    labels = {n: md_text(plan_rows[n].get("label", n)) if plan_rows[n] is planned.get(n) else plan_rows[n]["label"]
              for n in order}
    md += ["## Rows", ""] + [f"- `{n}`: {labels[n]}; seeds {groups[n]['seeds']}" for n in order]
    if missing:
        md += ["", f"Not finished yet (not in the tables): {', '.join(missing)}."]
    if (out_p / READING).is_file():  # written by hand, kept across reports; linked, so its text lives in one file
        md += ["", "## Reading", "", f"What these numbers say, written by hand: [{READING}]({READING})."]
    write_text(res_dir / TABLES_TXT, "\n\n".join(texts) + "\n")
    write_text(res_dir / SUMMARY_JSON,
               json.dumps(summary(rec["scale"], groups, runs, rec), indent=1, allow_nan=False))
    for name in (n for n in order if not n.endswith(AS_TRAINED)):  # those are in their row's files
        for m in runs[name]:
            src = metrics_path(work_p, metrics_row(plan_rows, name), m["seed"])
            dst = res_dir / PUBLISHED_DIR / published_run(src.parent.name, src.stem)
            write_text(dst, src.read_text(encoding="utf-8"))
    write_text(res_dir / RECORD_FILE, json.dumps(published_record(rec), indent=1, allow_nan=False))
    files += [res_dir / TABLES_TXT, res_dir / SUMMARY_JSON, res_dir / RECORD_FILE]
    return order, md, files

