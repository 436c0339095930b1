"""The one configuration of ``oar make-samples``."""
from __future__ import annotations

from dataclasses import dataclass

from oar_data.registry import GENERATORS, HEADINGS

# Vertices per square metre of surface at density 1.0: puts a furnished room at the 50k-150k vertices of real scans.
BASE_VERTICES_PER_M2 = 650.0
# Generator versions: 1 writes every face of every object (the benchmarks published before 2); 2 writes only what
# a scanner carried through the room sees (oar_samplegen.visibility); 3 also gives floors, walls and ceilings the
# thickness of real reconstructed surfaces (oar_samplegen.surfaces); 4 also cuts walls into the pieces of a real
# segmentation (oar_samplegen.wall_fragments). A version's output never changes.
DEFAULT_GENERATOR = 4  # the measured best on real scans (docs/results/sim-to-real)


@dataclass(frozen=True)
class SampleConfig:
    """out: folder that receives ``3RScan/`` and ``3DSSG_subset/``; scans: total number of scans (references and
    rescans); seed: every random draw derives from it; density: scales vertices per m^2 (1.0 = real size,
    0.05 = light); axis_aligned: walls along x/y instead of an arbitrary yaw per environment;
    heading: where a scan's frame faces in its room (oar_samplegen/heading.py): "entrance" (as the real rescan yaws
    measure: mostly from the door, looking in) or "uniform" (any heading); axis_aligned wins;
    val_fraction: the validation split's share of the scans, filled with whole environments (their rescans with
    them) while they fit (oar_samplegen.plan);
    rule_labels: also write the rule's directional labels at every 15° (oar_data/rule_labels.py) beside the 3DSSG
    files; overwrite: replace an existing sample set in out; progress: a progress bar (drawn by
    pipelines/make_samples.py; the generator does not read it);
    generator: the generator version (GENERATORS), recorded in the set (generate.SAMPLES_FILE)."""

    out: str
    scans: int = 12
    seed: int = 0
    density: float = 1.0
    axis_aligned: bool = False
    heading: str = "entrance"
    val_fraction: float = 0.25
    rule_labels: bool = True
    overwrite: bool = False
    progress: bool = True
    generator: int = DEFAULT_GENERATOR

    def __post_init__(self):
        if self.scans < 1:
            raise ValueError(f"scans: expected at least 1, got {self.scans}")
        if not 0.0 < self.density <= 4.0:
            raise ValueError(f"density: expected a value in (0, 4], got {self.density}")
        if self.heading not in HEADINGS:
            raise ValueError(f"heading: expected {' or '.join(HEADINGS)}, got {self.heading!r}")
        if self.generator not in GENERATORS:
            raise ValueError(f"generator: expected one of {GENERATORS}, got {self.generator}")
        if not 0.0 <= self.val_fraction <= 1.0:
            raise ValueError(f"val_fraction: expected a value in [0, 1], got {self.val_fraction}")

    @property
    def vertices_per_m2(self) -> float:
        return BASE_VERTICES_PER_M2 * self.density
