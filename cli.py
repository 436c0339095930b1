"""The `oar` command line: parse options, build the stage's config, call ``pipelines.<stage>.run(cfg)``.

The commands are here; what makes them (``StageCommand``, ``option``, the checked parameter types) is
pipelines/common/commands.py.

Heavy imports (torch, zarr, numpy) happen inside the commands so ``oar --help`` answers instantly.
"""
from __future__ import annotations

import sys

import click

from oar_data.registry import (
    AUGMENTS,
    AUTO_PRECISION,
    BACKENDS,
    BCE_REDUCTIONS,
    COMPRESSORS,
    CONTEXTS,
    DEP_HEADS,
    DEVICES,
    ENCODERS,
    GENERATORS,
    HEADINGS,
    LR_SCALINGS,
    OBJECTIVES,
    PRECISIONS,
    SCALES,
    SPLITS,
)
from pipelines.common.commands import (
    AUTO_THREADS,
    COUNT,
    POSITIVE,
    SEED,
    THREADS,
    AngleList,
    FloatRange,
    StageCommand,
    option,
    take,
)
from pipelines.common.memory import keep_freed_memory
from pipelines.common.threads import passive_wait_env

FRAME_AVERAGE_HELP = ("Average each prediction over the four cardinal turns of the input, each mapped back by "
                      "Pi: exactly C4-equivariant for any checkpoint (docs/observer.md).")

passive_wait_env()  # before any command imports torch: idle OpenMP threads sleep instead of spinning
keep_freed_memory()  # freed arrays' pages are reused, not faulted in again (pipelines/common/memory.py)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="oar", prog_name="oar")  # the version of pyproject.toml, said there once
def main() -> None:
    """OAR: observer-aware 3D scene graph generation on 3RScan / 3DSSG."""


@main.command("make-samples", cls=StageCommand, configs=("oar_samplegen.config:SampleConfig",))
@click.argument("out", type=click.Path(file_okay=False))
@option("--scans", type=POSITIVE, help="Scans in all (references and rescans).")
@option("--seed", type=SEED)
@option("--density", type=FloatRange(min=0, min_open=True),
        help="Vertex density: 1.0 real size, e.g. 0.05 light.")
@option("--axis-aligned", is_flag=True, help="Walls along x/y instead of an arbitrary yaw per environment.")
@option("--heading", type=click.Choice(list(HEADINGS)),
        help="Where a scan's frame faces: from the door into the room (as real rescans), or anywhere "
             "(ignored with --axis-aligned).")
@option("--val-fraction", type=FloatRange(0, 1),
        help="Share of scans in validation (whole environments go to one split).")
@option("--rule-labels/--no-rule-labels",
        help="Also write the rule's directional labels at every 15 degrees (3DSSG_subset/"
             "oar_directional_rule.json, an OAR extension: docs/formats.md), for `oar evaluate --dense`.")
@option("--overwrite", is_flag=True, help="Replace an existing sample set in OUT.")
@option("--generator", type=click.IntRange(min(GENERATORS), max(GENERATORS)),
        help="4: as 3, walls in the pieces of a real segmentation; 3: what a scanner sees, floors and walls as "
             "thick as real ones; 2: what a scanner sees; 1: every face (published benchmarks).")
def make_samples(**options):
    """Write synthetic scans in the real 3RScan v2 + 3DSSG layout (for demos, tests and benchmarks).

    Environments with rescans in their own frame, multi-part meshes of the 160 classes, relationships derived from
    the geometry; scans start from the door looking in, as the real rescan headings measure. Deterministic by
    seed. samples/ holds a light set made this way (samples/README.md); its statistics against the real
    validation file: docs/sample-statistics.md."""
    from oar_samplegen import SampleConfig
    from pipelines.make_samples import run

    run(SampleConfig(**options))


@main.command("preprocess", cls=StageCommand, configs=("pipelines.preprocess:PreprocessConfig",))
@click.option("--rscan", required=True, type=click.Path(file_okay=False), help="3RScan folder (with 3RScan.json).")
@click.option("--ssg", required=True, type=click.Path(file_okay=False), help="3DSSG_subset folder.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Shard folder to write (resumable).")
@option("--split", type=click.Choice([*SPLITS, "all"]))
@option("--points", type=click.IntRange(min=1), help="Points sampled per object.")
@option("--jobs", type=click.IntRange(min=-1),
        help="Parallel processes (joblib; -1 = one per core).")
@option("--seed", type=SEED)
@option("--shard-size-mb", type=FloatRange(min=0, min_open=True),
        help="Uncompressed size of a shard (estimated from the JSON); zstd shards take about half that on disk. "
             "The writing process holds one shard, so its memory is a few times this, whatever the scan count.")
@option("--compressor", type=click.Choice(list(COMPRESSORS)))
@option("--tolerate-failures", is_flag=True, help="Exit 0 even if some scans failed (they are still recorded).")
def preprocess(**options):
    """Convert 3RScan + 3DSSG into zarr shards (points, OAGE descriptors for 0/90/180/270°, labels).

    Reads the folders as downloaded (docs/formats.md); the shard schema is oar_data/schema.py, the descriptors
    docs/descriptors.md. manifest.json holds the config hash, the vocabularies, Π_θ from the convention and from
    the data, label consistency per frame, per-shard counts, bytes and sha256, the failed scans and the time split.

    Scans with only the unaligned labels.instances.annotated.v2.ply are moved into their reference frame with the
    3RScan.json transform. Objects whose raw label is not exactly one of the 160 classes are dropped and counted;
    objects without vertices are skipped and recorded; the known bad scan fa79392f-7766-2d5c-869a-f5d6cfb62fc6 is
    skipped, as the anchor codebases do. A scan that fails is recorded with its reason and the run goes on (exit
    status 1 at the end unless --tolerate-failures).

    Writes are atomic and the shards byte-identical whatever --jobs. Rerun the same command to resume after a
    kill, or after fixing failed scans or editing the JSON: finished shards whose inputs are unchanged are kept."""
    from pipelines.inspect_shards import render, summary
    from pipelines.preprocess import PreprocessConfig, run

    cfg = PreprocessConfig(**options)
    m = run(cfg)
    click.echo(render(summary(m)))
    click.echo(f"shards written to {cfg.out} (manifest.json)")
    if m["failed"] and not cfg.tolerate_failures:
        click.echo(f"{len(m['failed'])} scan(s) failed (see above). Fix them and rerun the same command "
                   f"(only the shards "
                   f"holding failed scans are redone), or rerun with --tolerate-failures to accept them", err=True)
        sys.exit(1)


@main.command("inspect", cls=StageCommand, configs=("pipelines.inspect_shards:InspectConfig",))
@click.argument("shards", type=click.Path(exists=True, file_okay=False))
@option("--json", "as_json", is_flag=True, help="One JSON object instead of tables.")
def inspect_cmd(**options):
    """Counts, predicate histogram, label consistency per frame, Π_θ, size, failed scans."""
    from pipelines.inspect_shards import InspectConfig, run

    click.echo(run(InspectConfig(**options)))


@main.command("train", cls=StageCommand,
              configs=("pipelines.training.config:TrainConfig", "oar_model.config:ModelConfig"))
@click.option("--shards", required=True, type=click.Path(exists=True, file_okay=False),
              help="Folder from `oar preprocess`.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Run folder: *.pt, log.jsonl, curves.png.")
@option("--epochs", type=POSITIVE)
@option("--seed", type=SEED)
@option("--batch-size", type=POSITIVE, help="Sub-graphs per batch (per rank).")
@option("--lr", type=FloatRange(min=0, min_open=True),
        help="Peak learning rate (with --lr-scaling linear or sqrt: the one at the paper's batch of 8).")
@option("--lr-scaling", type=click.Choice(list(LR_SCALINGS)),
        help="none: --lr as given; linear / sqrt: --lr times (global batch / 8), or its square root, where "
             "the global batch is --batch-size times the torchrun processes.")
@option("--warmup-epochs", type=FloatRange(min=0),
        help="Linear warm-up over this many epochs (rounded to whole steps).")
@option("--warmup-steps", type=COUNT,
        help="Linear warm-up over this many optimiser steps instead (0: --warmup-epochs; given alone, it "
             "sets --warmup-epochs to 0).")
@option("--augment", type=click.Choice(list(AUGMENTS)),
        help="cardinal: one random cardinal frame per item and epoch; cardinal4: every item in all four "
             "cardinal frames per epoch (4x the steps, the paper's '(aug)' baselines); yaw: one random multiple "
             "of 15 degrees per item and epoch, with the rule labels of a benchmark from `oar make-samples`.")
@option("--artefacts/--no-artefacts", help="Redraw training objects as a scanner leaves them (oar_data/artefacts.py).")
@option("--encoder", type=click.Choice(list(ENCODERS)))
@option("--specialize/--no-specialize", help="Two relation GNNs with L_orth and L_aux, or one.")
@option("--oage/--no-oage",
        help="OAGE descriptors d_ind/d_dep, or the anchors' unified 11-d descriptor.")
@option("--lambda-orth", type=FloatRange(min=0),
        help="Weight of L_orth (0: the no_orth ablation).")
@option("--lambda-aux", type=FloatRange(min=0),
        help="Weight of L_aux (0: the no_aux ablation).")
@option("--bce-reduction", type=click.Choice(list(BCE_REDUCTIONS)),
        help="Relation BCE (L_bce, L_aux) per edge: mean or sum over its predicates (docs/model.md).")
@option("--shared-relation-gnn", is_flag=True, help="Both relation pathways share one set of GNN weights.")
@option("--dep-head", type=click.Choice(list(DEP_HEADS)),
        help="plain: the paper's observer-dependent pathway; lifted: run on the four cardinal turns of d_dep "
             "so that a 90-degree turn of the observer permutes the directional outputs exactly (C_ind from "
             "z_ind and the turns' mean; lifted-zind: z_ind alone). docs/observer.md.")
# On by default though ModelConfig's default is off: that is what every checkpoint from before the option recorded.
@click.option("--pair-prior/--no-pair-prior", default=True, show_default=True,
              help="Combine the predictions with the class-pair prior of the training labels on the "
                   "observer-independent predicates (docs/model.md).")
@option("--val-every", type=POSITIVE,
        help="Validate every N epochs (reference frame).")
@option("--resume", is_flag=True, help="Continue from RUN/last.pt.")
@option("--threads", type=THREADS,
        help=f"torch threads ({AUTO_THREADS}; divided among the ranks).")
@option("--device", type=click.Choice(list(DEVICES)),
        help="auto: CUDA when torch sees a GPU, else the CPU.")
@option("--max-steps-per-epoch", type=COUNT,
        help="Cap steps per epoch (smoke runs; 0: no cap).")
@option("--precision", type=click.Choice([AUTO_PRECISION, *PRECISIONS]),
        help="bf16: the forward under bfloat16 autocast where bf16 is fast (AVX512-BF16/AMX CPUs, CUDA); auto: "
             "bf16 on such a CPU, else fp32 (a resumed run keeps its own); evaluation is fp32 (docs/model.md).")
@click.option("--paper-schedule", is_flag=True, help="The paper's setting exactly: fp32 and the defaults of "
              "--epochs, --batch-size, --lr, --lr-scaling and the warm-up; any of them given otherwise is refused.")
@option("--init", type=click.Path(dir_okay=False), show_default=False,
        help="Start the encoder from P/encoder.pt of `oar pretrain` (same encoder sizes and points).")
@option("--train-fraction", type=FloatRange(0, 1, min_open=True),
        help="Train on this seeded share of the train scans (label scarcity; docs/model.md).")
def train(paper_schedule, **options):
    """Train OAR (or an ablation / baseline via the switches) on the CPU, streaming the shards.

    AdamW, a linear warm-up then cosine decay; the model config comes from the shards' vocabulary. RUN/best.pt is
    the epoch with the best reference-frame validation SGCls mR@50; RUN/last.pt resumes (--resume) to the
    uninterrupted result and refuses other switches, shards or options; a run folder is never overwritten.
    log.jsonl and curves.png (redrawn at most every 10 s, and after the last epoch) follow the run.

    The baseline is --encoder pointnet --no-specialize --no-oage. Where the model differs from the paper:
    docs/model.md. Several processes: torchrun --standalone --nproc_per_node=2 cli.py train ... (gloo)."""
    from pipelines.train import run
    from pipelines.training.config import TrainConfig
    from pipelines.training.lr_schedule import PAPER_SCHEDULE, schedule_options

    fields = take(TrainConfig, options)
    switches = options  # the rest: the model's, whose config is built from the manifest the trainer reads
    schedule = {n: fields[n] for n in PAPER_SCHEDULE}
    given = {n for n in schedule if click.get_current_context().get_parameter_source(n).name != "DEFAULT"}
    res = run(TrainConfig(**fields | schedule_options(schedule, given, paper_schedule)), switches)
    if res["rank"] == 0:
        click.echo(f"best validation SGCls mR@50 {res['best_sgcls_mR@50']:.2f}; checkpoints, log.jsonl and "
                   f"curves.png in {res['out']}")


@main.command("pretrain", cls=StageCommand, configs=("pipelines.pretrain:PretrainConfig",))
@click.option("--shards", required=True, type=click.Path(exists=True, file_okay=False),
              help="Folder from `oar preprocess`: its train objects (points only) are the data.")
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Run folder: encoder.pt, last.pt, log.jsonl, curves.png.")
@option("--epochs", type=POSITIVE)
@option("--mask-ratio", type=FloatRange(0, 1, min_open=True, max_open=True),
        help="Share of each object's patches the student does not see.")
@option("--objective", type=click.Choice(list(OBJECTIVES)),
        help="latent: predict the EMA teacher's features of the masked patches (RI-MAE); reconstruct: their "
             "points in each patch's yaw frame (Chamfer distance).")
@option("--seed", type=COUNT)
@option("--resume", is_flag=True, help="Continue from OUT/last.pt.")
@option("--threads", type=THREADS,
        help=f"torch threads ({AUTO_THREADS}).")
@option("--device", type=click.Choice(list(DEVICES)),
        help="auto: CUDA when torch sees a GPU, else the CPU.")
@option("--precision", type=click.Choice(list(PRECISIONS)),
        help="bf16: the forward under bfloat16 autocast, where bf16 is fast (see oar train).")
def pretrain(**options):
    """Pretrain the yaw-invariant encoder without labels (latent prediction, EMA teacher); a linear probe on
    validation objects reports each epoch. Then `oar train --init OUT/encoder.pt`."""
    from pipelines.pretrain import PretrainConfig, run

    # The model config: the defaults for the shards, from the manifest pretrain reads.
    res = run(PretrainConfig(**options), {})
    click.echo(f"{res['objects']} train objects; encoder.pt, last.pt, log.jsonl and curves.png in {res['out']}")


@main.command("evaluate", cls=StageCommand, configs=("pipelines.evaluate:EvaluateConfig",))
@click.option("--checkpoint", "checkpoints", multiple=True, type=click.Path(exists=True, dir_okay=False),
              help="Repeat to compare models side by side; runs differing only by seed are aggregated.")
@click.option("--predictions", multiple=True, type=click.Path(exists=True, dir_okay=False),
              help="Predictions made elsewhere (HDF5 or JSON, docs/export-format.md); repeatable, as --checkpoint.")
@click.option("--shards", required=True, type=click.Path(exists=True, file_okay=False))
@option("--split", type=click.Choice(list(SPLITS)))
@option("--frames", type=AngleList(integers=True),  # default: the config's, oar_data.frames.CARDINAL
        help="Cardinal frames, comma-separated.")
@option("--dense", is_flag=True, help="Also every --dense-step degrees, the scene rotated on the fly.")
@option("--dense-step", type=click.IntRange(1, 360),
        help="Degrees between the dense sweep's angles (a divisor of 360; 15 reaches every angle a generated "
             "benchmark's rule labels).")
@option("--georule", is_flag=True, help="Add '<model> + GeoRule-Hybrid' rows (the paper's control).")
@option("--frame-average", is_flag=True, help=FRAME_AVERAGE_HELP)
@click.option("--out", default=None, type=click.Path(file_okay=False), help="metrics.json, CSV, PNGs.")
@option("--threads", type=THREADS, help=f"torch threads ({AUTO_THREADS}).")
@option("--device", type=click.Choice(list(DEVICES)))
def evaluate(**options):
    """The benchmark's metrics (Tables 1-3 of the paper) in each observer frame, of checkpoints and predictions.

    Prints the tables (checkpoints that differ only by seed aggregated as mean ± std) and writes metrics.json,
    metrics.csv and PNGs with --out. Every metric and quirk: docs/metrics.md. All frames of a batch are predicted
    together, so what the model makes frame-invariant (with FSOE the object encoding, node GNN and
    observer-independent pathway) runs once."""
    from pipelines.evaluate import EvaluateConfig, run
    from pipelines.reports.evaluate_report import render_tables

    cfg = EvaluateConfig(**options)
    res = run(cfg)
    click.echo(render_tables(res) + (f"\nmetrics.json, metrics.csv, tables.txt and PNGs in {cfg.out}" if cfg.out
                                     else ""))


@main.command("export-graphs", cls=StageCommand, configs=("pipelines.export_graphs:ExportConfig",))
@click.option("--checkpoint", required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--shards", required=True, type=click.Path(exists=True, file_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False))
@option("--split", type=click.Choice(list(SPLITS)))
@option("--frames", type=AngleList(integers=False),  # default: the config's, oar_data.frames.CARDINAL
        help="Comma-separated angles in degrees.")
@option("--threshold", type=FloatRange(0, 1, max_open=True),
        help="Write predicates with probability above it.")
@click.option("--format", "formats", default="json,h5", show_default=True, help="json, h5 or both.")
@option("--pictures", is_flag=True, help="A top-down PNG per sub-graph and frame.")
@option("--frame-average", is_flag=True, help=FRAME_AVERAGE_HELP)
@option("--threads", type=THREADS,
        help=f"torch threads ({AUTO_THREADS}).")
@option("--device", type=click.Choice(list(DEVICES)))
def export_graphs(**options):
    """Write predicted scene graphs: 3DSSG-layout JSON per frame, dense HDF5, optional pictures.

    The formats: docs/export-format.md. All outputs appear together when the export is complete."""
    from pipelines.export_graphs import ExportConfig, run

    res = run(ExportConfig(**options))
    for tag, path in res["json"].items():
        click.echo(f"JSON frame {tag}: {path}")
    if res["h5"]:
        click.echo(f"HDF5: {res['h5']}")
    if res["pictures"]:
        click.echo(f"{len(res['pictures'])} pictures under {options['out']}/pictures")


@main.command("predict", cls=StageCommand, configs=("pipelines.predict_scan:PredictConfig",))
@click.option("--checkpoint", required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--scan", required=True, multiple=True, type=click.Path(exists=True), help="A ScanNet v2 scene or "
              "3RScan scan folder, a mesh (with --instances); repeat it, or a folder of scans: one result each.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="graph.json, graph.h5 (view.png).")
@click.option("--yaw", default=None, type=AngleList(integers=False), help="Observer heading ψ in degrees, "
              "counter-clockwise from +x (default 90: the reference frame); several (0,45,90): a graph per yaw.")
@click.option("--heading", default=None, metavar="X,Y", help="Observer heading as a floor-plane direction.")
@click.option("--observer", default=None, metavar="X,Y,Z", help="Observer position (with --look-at/--yaw/--heading).")
@click.option("--look-at", default=None, metavar="X,Y,Z", help="A point the observer looks at (with --observer).")
@click.option("--pose", default=None, type=click.Path(exists=True, dir_okay=False), help="A 3RScan camera pose file.")
@click.option("--rscan-json", default=None, type=click.Path(exists=True, dir_okay=False), help="Its 3RScan.json.")
@click.option("--instances", default=None, type=click.Path(exists=True, dir_okay=False),
              help="One instance id per vertex of the mesh (.npy or text); ids <= 0: no object.")
@click.option("--labels", default=None, type=click.Path(exists=True, dir_okay=False), help="JSON {id: class or null}")
@click.option("--objects", default="all", show_default=True, help="all, or comma-separated object ids.")
@option("--threshold", type=FloatRange(0, 1, max_open=True), help="Write predicates with probability above it.")
@click.option("--points", default=None, type=POSITIVE, help="Points per object (default: the checkpoint's).")
@option("--seed", type=SEED, help="Sampling seed (as `oar preprocess --seed`).")
@option("--context", type=click.Choice(list(CONTEXTS)), help="The whole graph at once, or 9-object neighbourhoods.")
@option("--pictures", is_flag=True, help="A top view per frame: DIR/view.png (view_<θ>.png with several yaws).")
@option("--frame-average", is_flag=True, help=FRAME_AVERAGE_HELP)
@option("--device", type=click.Choice(list(DEVICES)))
@option("--threads", type=THREADS, help=f"torch threads ({AUTO_THREADS}).")
def predict(**options):
    """The scene graph of a scan as an observer at a given pose sees it (every object, every pair).

    Several scans: OUT/<scan id>/ each, OUT/predict.json (reruns skip done ones). docs/observer.md, formats.md."""
    from pipelines.predict_batch import run
    from pipelines.predict_scan import PredictConfig

    cfg = PredictConfig(**options)
    res = run(cfg)
    if "record" in res:  # several scans
        click.echo(f"{len(res['done'])} scan(s) predicted, {len(res['skipped'])} already done, {len(res['failed'])} "
                   f"failed of {res['n_scans']} in {res['timing']['total']:.2f} s: {res['record']}"
                   + "".join(f"\n  failed {key}: {why}" for key, why in res["failed"].items()))
        sys.exit(1 if res["failed"] else 0)
    for f in res["frames"]:
        click.echo(f"{res['n_objects']} objects, {f['n_relationships']} relationships above {cfg.threshold} seen "
                   f"at yaw {f['yaw']:g}° (frame θ = {f['theta']:g}°)")
    if res["unmapped_labels"]:
        click.echo(f"{len(res['unmapped_labels'])} label(s) not in the class map, class predicted: "
                   + ", ".join(f"{i} {n!r}" for i, n in res["unmapped_labels"].items()))
    click.echo(f"{res['timing']['total']:.2f} s on {res['device']}")
    click.echo("\n".join(f"  {path}" for path in (res["json"], res["h5"], *res["pictures"])))


@main.command("view", cls=StageCommand, configs=("pipelines.view:ViewConfig",))
@click.argument("input", metavar="INPUT", type=click.Path(exists=True, file_okay=False))
@option("--out", type=click.Path(dir_okay=False),
        help="The HTML file to write (opens from disk, no network).")
@click.option("--scan", default=None, help="With an `oar export-graphs` folder: the scan to show.")
@click.option("--shards", default=None, type=click.Path(exists=True, file_okay=False),
              help="With an export: its shards, if they moved (default: the folder graphs.h5 names).")
def view(**options):
    """One scene graph as an offline HTML page: the scan in 3D, the relations, an observer to turn."""
    from pipelines.view import ViewConfig, run

    res = run(ViewConfig(**options))
    click.echo(f"{res['scan']}: {res['n_objects']} objects, {res['n_frames']} frame(s), "
               f"{res['bytes'] / 1e6:.2f} MB: {res['html']}")


@main.command("turn-dataset", cls=StageCommand, configs=("pipelines.turn_dataset:TurnConfig",))
@click.option("--rscan", required=True, type=click.Path(file_okay=False), help="3RScan folder (with 3RScan.json).")
@click.option("--ssg", required=True, type=click.Path(file_okay=False), help="3DSSG_subset folder.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Folder of the turned copies (resumable).")
@option("--frames", type=AngleList(integers=False), help="Frames θ (degrees): OUT/frame-<θ>/{3RScan,3DSSG_subset}.")
@option("--directional", type=click.Choice(["permuted", "rule"]),
        help="permuted: Π_θ at cardinal frames, a benchmark's rule labels at others; rule: the rule labels at all.")
@option("--jobs", type=click.IntRange(min=-1), help="Parallel processes (joblib; -1 = one per core).")
@option("--overwrite", is_flag=True, help="Replace the turned copies of another dataset in OUT.")
def turn_dataset(**options):
    """Copy the dataset, in its own formats, turned by each frame θ about +z, for other code bases
    (docs/observer.md). Resumable; a scan that fails is recorded (OUT/frame-<θ>.json), exit status 1."""
    from pipelines.turn_dataset import TurnConfig, run

    records = run(TurnConfig(**options))
    for theta, r in records.items():
        click.echo(f"frame {theta}: {r['turned']} turned, {r['kept']} kept, {len(r['failed'])} failed; labels "
                   f"{r['labels']}, rule file {r['rule_file']} -> {options['out']}/frame-{theta}")
    if any(r["failed"] for r in records.values()):
        click.echo("some scans failed (named in OUT/frame-<θ>.json): fix them and rerun the same command", err=True)
        sys.exit(1)


@main.command("experiment", cls=StageCommand, configs=("pipelines.experiment.config:ExperimentConfig",))
@click.option("--work", type=click.Path(file_okay=False), help="Work folder (resumable; per-run metrics files).")
@click.option("--report", "report_work", type=click.Path(exists=True, file_okay=False),
              help="Write the tables of a work folder instead of running (with --out).")
@click.option("--out", type=click.Path(file_okay=False), help="With --report: results.md and results/ go here.")
@click.option("--restore", "restore_from", type=click.Path(exists=True, file_okay=False), metavar="RESULTS",
              help="Start --work from a published OUT/results folder (docs/results): the next `oar experiment "
              "--work` skips its runs and runs only what is missing.")
@click.option("--project", is_flag=True, help="Print the projected time of --scale (with --plan, --only, --seeds, "
              "--parallel, --threads) from the plan's measured times, and run nothing.")
@click.option("--rscan", type=click.Path(exists=True, file_okay=False), help="A 3RScan folder instead of the "
              "scale's generated benchmark (with --ssg).")
@click.option("--ssg", type=click.Path(exists=True, file_okay=False), help="Its 3DSSG_subset folder.")
@option("--plan", help="A plan name in experiments/ or a .toml file.")
@option("--scale", type=click.Choice(list(SCALES)))
@click.option("--benchmark-seed", default=None, type=SEED,
              help="Generate the scale's benchmark with this make-samples seed instead of the plan's (a second "
                   "benchmark made by the same command).")
@click.option("--seeds", default=None, help="Comma-separated training seeds (default: the scale's).")
@click.option("--only", default="", help="Comma-separated row names to run.")
@option("--parallel", type=POSITIVE, help="Trainings side by side.")
@option("--threads", type=THREADS,
        help="torch threads in all, shared by the --parallel trainings (0: all the CPUs this process may use).")
@option("--precision", type=click.Choice(list(PRECISIONS)),
        help="Every training's --precision (see oar train); a work folder holds one.")
@option("--backend", type=click.Choice(list(BACKENDS)),
        help="Where --parallel runs execute: worker processes here, or the workers of a Dask cluster (with "
             "--scheduler; pip install 'oar[cluster]'; every worker must see --work at the same path).")
@option("--scheduler", metavar="ADDRESS",
        help="With --backend dask: the `dask scheduler` address, e.g. tcp://HOST:8786 (docs/experiments.md).")
def experiment(work, report_work, out, restore_from, project, **options):
    """The paper's protocol (Tables 1-4, several seeds) as one resumable command; --report publishes the tables.

    The plan (experiments/paper.toml) holds the rows, their switches and seeds, and the scales. A second
    invocation skips the finished runs and resumes a killed one. The published small scale is docs/results.md; to
    continue it elsewhere, --restore docs/results --work WORK, then the same oar experiment --work WORK ...: the
    benchmark is regenerated and the published runs are skipped."""
    from pipelines.experiment import ExperimentConfig, projected, report, restore, run
    from pipelines.experiment.estimates import fmt_duration

    if report_work:
        if not out:
            raise click.UsageError("--report needs --out")
        res = report(report_work, out)
        click.echo(f"tables, pictures and summary.json in {out}")
        return res
    if restore_from:
        if not work:
            raise click.UsageError("--restore needs --work (the new work folder)")
        keys = restore(restore_from, work)
        click.echo(f"restored {len(keys)} finished runs into {work}; continue with: oar experiment --work {work}")
        return keys
    cfg = ExperimentConfig(work=work or "-", **options)
    if project:
        p = projected(cfg)
        click.echo(f"{cfg.scale}: {p['runs']} runs on {p['subgraphs']['train']} train / "
                   f"{p['subgraphs']['validation']} validation sub-graphs: about {fmt_duration(p['seconds'])} "
                   f"({fmt_duration(p['prepare_s'])} to prepare the data, "
                   + (f"{fmt_duration(p['pretrain_s'])} of pretraining, " if p["pretrain_s"] else "")
                   + f"{fmt_duration(p['runs_s'])} of runs, {cfg.parallel} at a time)")
        return p
    if not work:
        raise click.UsageError("--work is required (or --report WORK --out DIR, or --project)")
    run(cfg)
    click.echo(f"runs and metrics in {work}; publish with: oar experiment --report {work} --out docs")


@main.command("demo", cls=StageCommand, configs=("pipelines.demo:DemoConfig",))
@option("--out", type=click.Path(file_okay=False))
@click.option("--samples", default=None, type=click.Path(file_okay=False),
              help="Sample set (default: the repo's samples/).")
@option("--epochs", type=POSITIVE)
@option("--lr", type=FloatRange(min=0, min_open=True),
        help="Higher than the paper's 1e-4: the demo run is short.")
@option("--jobs", type=click.IntRange(min=-1))
def demo(samples, **options):
    """End to end on the shipped samples: preprocess -> train -> evaluate 4 frames -> export.

    Run it again into the same folder and it reuses what is finished."""
    from pipelines.demo import DemoConfig, run

    run(DemoConfig(**options, **({"samples": samples} if samples else {})))


if __name__ == "__main__":
    main()
