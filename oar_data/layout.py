"""The on-disk layouts in one place: 3RScan v2 and 3DSSG, which oar reads and the sample generator writes
(docs/formats.md: folder and file names, and the encoding of 3RScan.json's rescan -> reference transforms), and
every folder oar writes itself, one section each, named by the command that writes it. No other module spells a
file name of these folders; the modules that own a folder build their tuples (RUN_FILES, OUTPUTS, ...) from these."""
from __future__ import annotations

import re

import numpy as np

RSCAN_JSON = "3RScan.json"
ALIGNED = "labels.instances.align.annotated.v2.ply"   # in the reference scan's frame
UNALIGNED = "labels.instances.annotated.v2.ply"       # in the scan's own frame (moved by its transform)
SEMSEG = "semseg.v2.json"
SEGS = "mesh.refined.0.010000.segs.v2.json"
# The two folders of a download, and of a sample set `oar make-samples` writes.
RSCAN_DIR = "3RScan"
SSG_DIR = "3DSSG_subset"
# 3DSSG_subset: the vocabularies, and per split the relationships and the scan list.
CLASSES_TXT = "classes.txt"
RELATIONSHIPS_TXT = "relationships.txt"
RULE_FILE = "oar_directional_rule.json"   # a generated benchmark's rule labels (oar_data.rule_labels)


# oar's own shard folder (`oar preprocess --out`): the manifest, written last (a folder that has one is complete),
# the config stamp, the shards and, in RECORDS_DIR, one record per shard written.
MANIFEST = "manifest.json"
SHARD_STAMP = "config.json"
RECORDS_DIR = "records"
SHARD_NAME = re.compile(r"shard-([0-9]{5,})\.zarr")   # a single path component: manifest names reach paths
RECORD_NAME = re.compile(r"shard-([0-9]{5,})\.json")
# What `oar preprocess` takes for its own in --out (pipelines/inputs/preprocess_folder.py), to replace or remove:
# shard folders and records of any number, and the `.tmp` temporaries a killed run left.
OUR_SHARD = re.compile(r"shard-([0-9]+)\.zarr(\.tmp)?")
OUR_RECORD = re.compile(r"shard-([0-9]+)\.json(\.tmp)?")


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.zarr"


def record_name(shard: str) -> str:
    """The record file of shard ``shard`` (a SHARD_NAME), inside RECORDS_DIR."""
    return shard.removesuffix(".zarr") + ".json"


RECORDS_GLOB = "*.json"   # every record in RECORDS_DIR (and any other JSON file there)


def record_shard(record: str) -> str:
    """The shard folder a record file names by its own name (the inverse of ``record_name``)."""
    return record.replace(".json", ".zarr")


# The run folder (`oar train --out`, `oar pretrain --out`): the checkpoint of the last finished epoch (what --resume
# continues), the best one, the log (one JSON record a line) and its plot; `oar pretrain` also writes the encoder
# `oar train --init` reads.
LAST, BEST, LOG, CURVES = "last.pt", "best.pt", "log.jsonl", "curves.png"
ENCODER_FILE = "encoder.pt"

# The export folder (`oar export-graphs --out`): one graphs_<frame tag>.json per frame, graphs.h5, and with
# --pictures one folder of drawings per frame, pictures/<frame tag>/.
EXPORT_H5, PICTURES_DIR = "graphs.h5", "pictures"
EXPORT_JSON = re.compile(r"graphs_(.+)\.json")   # the group: the frame tag
PICTURE_SUFFIX = ".png"   # pictures/<frame tag>/<sub-graph name>.png

# The predict folder (`oar predict --out`): graph.json, graph.h5 and with --pictures view.png (view_<frame tag>.png
# per frame with several yaws); `oar predict` of many scans writes one such folder per scan and PREDICT_RECORD.
GRAPH_JSON, GRAPH_H5, VIEW_PNG = "graph.json", "graph.h5", "view.png"
PREDICT_RECORD = "predict.json"

# The evaluation folder (`oar evaluate --out`): every figure, one CSV row per checkpoint × frame, the paper's tables
# and two plots; with a dense sweep also its CSV and plot.
METRICS_JSON, METRICS_CSV, TABLES_TXT = "metrics.json", "metrics.csv", "tables.txt"
OVERALL_PNG, PER_PREDICATE_PNG = "overall_r50.png", "per_predicate_r50.png"
DENSE_CSV, DENSE_PNG = "dense.csv", "dense.png"

# The experiment work folder (`oar experiment --work`), in the order of its layout: the record, the generated
# benchmark (its stamp inside, written when it is complete), the shards (the stamp of what they were prepared from
# beside them), the pretrainings, the run folders, the per-run metrics files and the report.
RECORD_FILE = "experiment.json"
BENCHMARK_DIR, BENCHMARK_STAMP = "benchmark", "benchmark.json"
SHARDS_DIR, PREPARED_STAMP = "shards", "prepared.json"
PRETRAIN_DIR, RUNS_DIR, METRICS_DIR, REPORT_DIR = "pretrain", "runs", "metrics", "report"

# The experiment report folder (`oar experiment --report WORK --out OUT`): OUT/results.md, a hand-written
# READING beside it (kept across reports), and OUT/RESULTS_DIR with the tables, their plots, summary.json,
# the published record (RECORD_FILE) and in PUBLISHED_DIR one metrics file per run, ROW-seedN.json.
RESULTS_DIR, RESULTS_MD, READING = "results", "results.md", "results-reading.md"
PUBLISHED_DIR = "runs"
SUMMARY_JSON = "summary.json"   # and TABLES_TXT, DENSE_PNG, CURVES, table_png(n)
# Every name a report writes in RESULTS_DIR (and their temporaries, which a kill -9 may leave).
REPORT_FILE = re.compile(r"(?:(?:table[1-5]|dense|curves)\.png|tables\.txt|summary\.json|experiment\.json)(?:\.tmp)?")
PUBLISHED_RUNS = "*-seed*.json"   # the glob of PUBLISHED_DIR's files

# The page `oar view` writes where --out names none.
VIEW_HTML = "view.html"

# The demo folder (`oar demo --out`): each stage's folder, named by what it holds, and the page of `oar view`.
DEMO_SHARDS, DEMO_RUN, DEMO_EVAL, DEMO_GRAPHS, DEMO_OBSERVER = "shards", "run", "eval", "graphs", "observer"
DEMO_VIEW = VIEW_HTML

# The turned datasets (`oar turn-dataset --out`): the stamp of the inputs, and per frame θ the dataset folder
# frame-<θ>/ (RSCAN_DIR, SSG_DIR), its log of the scans turned, frame-<θ>.log, and its record, frame-<θ>.json,
# written last; each at a `.tmp` temporary while written.
TURN_STAMP = "oar_turn.json"
TURN_FRAME = re.compile(r"frame-([0-9]+)(\.json|\.log)?(\.tmp)?")


def turn_frame(theta) -> str:
    """Frame θ's dataset folder in a turned-datasets folder."""
    return f"frame-{theta}"


def turn_record(theta) -> str:
    return f"frame-{theta}.json"


def turn_log(theta) -> str:
    return f"frame-{theta}.log"


def metrics_file(seed) -> str:
    """A run's metrics file in METRICS_DIR/<row>/ (``seed`` its number, or its digits)."""
    return f"seed{seed}.json"


def run_folder_name(seed: int, config_hash: str) -> str:
    """A run's folder in RUNS_DIR/<row>/: its seed and the first 8 digits of its config hash."""
    return f"seed{seed}-{config_hash[:8]}"


def export_json(tag: str) -> str:
    """The JSON file of frame ``tag`` (frame_tag; "*" gives the glob of them all)."""
    return f"graphs_{tag}.json"


def picture_file(name: str) -> str:
    """The drawing of sub-graph ``name`` in an export's PICTURES_DIR/<frame tag>/."""
    return name + PICTURE_SUFFIX


def view_png(tag: str) -> str:
    """`oar predict`'s picture of frame ``tag`` when it predicts several."""
    return f"view_{tag}.png"


def table_png(table: int) -> str:
    return f"table{table}.png"


def published_run(row: str, seed_name: str) -> str:
    """The file of a run in a report's PUBLISHED_DIR: ``seed_name`` is "seed<N>"."""
    return f"{row}-{seed_name}.json"


def relationships_file(split: str) -> str:
    return f"relationships_{split}.json"


def scans_file(split: str) -> str:
    return f"{split}_scans.txt"


def decode_transform(values) -> np.ndarray:
    """The 16 numbers of a 3RScan.json ``transform`` -> (4, 4) float64. They are column-major: ``T = reshape(4, 4).T``
    (translation in metres in the last column)."""
    return np.asarray(values, dtype=np.float64).reshape(4, 4).T


def encode_transform(transform: np.ndarray) -> list[float]:
    """(4, 4) -> the 16 column-major numbers of 3RScan.json (the inverse of ``decode_transform``)."""
    return [float(v) for v in np.asarray(transform, dtype=np.float64).T.ravel()]
