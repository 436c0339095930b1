"""Small helpers shared by the preprocess tests."""
import pipelines.preprocess as pp
from oar_data.manifest import read_manifest


def cfg(rscan, ssg, out, **kw) -> pp.PreprocessConfig:
    return pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(out), progress=False, **kw)


def checksums(out) -> list[str]:
    return [s["checksum"] for s in read_manifest(out)["shards"]]
