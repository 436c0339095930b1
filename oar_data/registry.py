"""The names of oar's interchangeable parts, in one place that imports nothing, so the command line can offer
them as choices without loading torch. Each name is implemented where its layer is (see docs/architecture.md):

- ENCODERS: object encoders, built by ``oar_model.oar.ENCODER_BUILDERS`` (one entry each);
- AUGMENTS: training augmentations (``oar_data.stream.augment_frame``: the shard stream's frame option of each);
- DEVICES: where a command runs the model (``pipelines.common.device.resolve_device``);
- PRECISIONS: how `oar train` runs the model's forward (``pipelines.training.precision``; its default, auto, picks one);
- LR_SCALINGS: how `oar train` scales its learning rate with the batch (``pipelines.training.lr_schedule.scaled_lr``);
- DEP_HEADS: the observer-dependent pathway of ``oar_model.oar.OARModel`` (``ModelConfig.dep_head``);
- SCALES: the benchmark sizes of an `oar experiment` plan (``pipelines.experiment.plan``);
- BACKENDS: where `oar experiment` runs its runs side by side (``pipelines.experiment.backend``);
- SPLITS: the dataset splits, in the shards' ``sg_split`` code order (``oar_data.schema``);
- HEADINGS: where a generated scan's frame faces (``oar_samplegen.heading``);
- COMPRESSORS: the shard codecs (``oar_data.shard_io.compressors``);
- BCE_REDUCTIONS: how the relation BCE reduces an edge's predicates (``oar_model.config``);
- CONTEXTS: how `oar predict` groups a scan's objects (``pipelines.predict_scan``);
- OBJECTIVES: what `oar pretrain`'s predictor predicts (``oar_model.pretrain.LatentPretrainer``).
"""
from __future__ import annotations

ENCODERS = ("fsoe", "pointnet")
# none: the reference frame; cardinal: one random cardinal frame per item and epoch; cardinal4: every item in all
# four cardinal frames per epoch (4x the steps: the paper's "(aug)" sample count); yaw: one random angle of the
# 24 of a generated benchmark's rule labels (every 15°) per item and epoch, with those labels.
AUGMENTS = ("none", "cardinal", "cardinal4", "yaw")
DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("fp32", "bf16")
# what `oar train` resolves to one of PRECISIONS (pipelines.training.precision.resolve_precision)
AUTO_PRECISION = "auto"
LR_SCALINGS = ("none", "linear", "sqrt")
DEP_HEADS = ("plain", "lifted", "lifted-zind")
SCALES = ("tiny", "small", "medium", "full")
BACKENDS = ("local", "dask")
SPLITS = ("train", "validation")
GENERATORS = (1, 2, 3, 4)  # `oar make-samples --generator` versions (what each does: oar_samplegen.config)
HEADINGS = ("entrance", "uniform")
COMPRESSORS = ("zstd", "lz4", "none")
# How the relation BCE terms (L_bce and both L_aux terms) reduce one edge's predicates: "mean" over them (the
# VL-SAT convention, the default) or "sum" (the paper's 1/|E| sum_ij BCE(s_ij, y_ij) read with a summed BCE).
BCE_REDUCTIONS = ("mean", "sum")
CONTEXTS = ("whole", "subgraphs")
# What the predictor predicts for the masked patches: the teacher's tokens ("latent", RI-MAE) or the patches' own
# points in their yaw frames ("reconstruct", Point-MAE's target made invariant, scored by Chamfer distance).
OBJECTIVES = ("latent", "reconstruct")
