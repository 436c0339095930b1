"""Shards of the literal tiny dataset and a checkpoint trained on them for one epoch (built once per session)."""
from __future__ import annotations

from pathlib import Path

import pytest
from tiny_dataset import REF, VIEW_YAWS, write_tiny_dataset


@pytest.fixture
def manifest_reads(monkeypatch):
    """The shard folders whose manifest.json is read (oar_data.manifest.read_manifest, as the stream calls it too)."""
    import oar_data.manifest
    import oar_data.stream

    reads = []
    real = oar_data.manifest.read_manifest
    counted = lambda root, *a, **kw: reads.append(root) or real(root, *a, **kw)  # noqa: E731
    monkeypatch.setattr(oar_data.manifest, "read_manifest", counted)
    monkeypatch.setattr(oar_data.stream, "read_manifest", counted)
    return reads


@pytest.fixture(scope="session")
def tiny_shards(tmp_path_factory):
    from pipelines.preprocess import PreprocessConfig, run

    root = tmp_path_factory.mktemp("tiny")
    rscan, ssg = write_tiny_dataset(root)
    run(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(root / "shards"), progress=False))
    return root / "shards"


@pytest.fixture(scope="session")
def sample_shards(tmp_path_factory):
    """The shipped samples' shards (the default preprocessing config): 40 train and 12 validation sub-graphs of
    several scans. Read them; never write into the folder."""
    from pipelines.preprocess import PreprocessConfig, run

    samples = Path(__file__).resolve().parents[2] / "samples"
    out = tmp_path_factory.mktemp("samples") / "sh"
    run(PreprocessConfig(rscan=str(samples / "3RScan"), ssg=str(samples / "3DSSG_subset"), out=str(out),
                         progress=False))
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_shards, tmp_path_factory):
    """best.pt of a 2-epoch OAR run (fsoe, specialised, OAGE) on the tiny shards, in fp32 (the labels of evaluate's
    groups name the precision; auto's depends on the machine)."""
    from oar_model import ModelConfig
    from pipelines.train import TrainConfig, run

    out = tmp_path_factory.mktemp("run")
    run(TrainConfig(shards=str(tiny_shards), out=str(out), epochs=2, warmup_epochs=1, progress=False,
                    precision="fp32"), ModelConfig())
    return out / "best.pt"


@pytest.fixture(scope="session")
def tiny_work(tmp_path_factory):
    """The tiny scale of experiments/paper.toml run once: oar and baseline (seed 0, 2 epochs), GeoRule-Hybrid:
    (work folder, what ``run`` returned). Read it; a test that changes a work folder changes a copy of it."""
    import pipelines.experiment as ex

    work = tmp_path_factory.mktemp("experiment") / "work"
    return work, ex.run(ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False))


@pytest.fixture(scope="session")
def predicted(tiny_checkpoint, tiny_shards, tmp_path_factory):
    """An `oar predict` folder of the reference scan in the frames of VIEW_YAWS."""
    from pipelines.predict_scan import PredictConfig
    from pipelines.predict_scan import run as predict

    out = tmp_path_factory.mktemp("predicted")
    rscan = Path(tiny_shards).parent / "3RScan"
    predict(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(rscan / REF), out=str(out / "p"),
                          yaw=VIEW_YAWS, progress=False))
    return out / "p"


@pytest.fixture(scope="session")
def exported(tiny_checkpoint, tiny_shards, tmp_path_factory):
    """An `oar export-graphs --format h5` folder of the tiny validation split (the rescan)."""
    from pipelines.export_graphs import ExportConfig
    from pipelines.export_graphs import run as export

    out = tmp_path_factory.mktemp("exported")
    export(ExportConfig(checkpoint=str(tiny_checkpoint), shards=str(tiny_shards), out=str(out), formats="h5",
                        progress=False))
    return out
