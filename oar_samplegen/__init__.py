"""Synthetic scans in the exact on-disk layout of real 3RScan v2 + 3DSSG (``oar make-samples``)."""
from oar_samplegen.config import SampleConfig
from oar_samplegen.generate import Summary, make_samples

__all__ = ["SampleConfig", "Summary", "make_samples"]
