"""Which environments a sample set holds: scan ids, rescans per environment, train/validation split."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oar_samplegen.config import SampleConfig

RESCANS_P = (0.3, 0.4, 0.3)  # 0, 1 or 2 rescans per environment
# Generator streams: environment k builds from (seed, k, scan); its size, the split and the ids have their own.
SIZE_STREAM = 1 << 20
SPLIT_STREAM = (1 << 20) + 1
ID_STREAM = (1 << 20) + 2


@dataclass(frozen=True)
class EnvPlan:
    """index: the environment's generator stream; scan_ids[0] is the reference, the rest its rescans."""

    index: int
    scan_ids: tuple[str, ...]
    split: str  # "train" | "validation"


def env_rng(seed: int, index: int, scan: int = 0) -> np.random.Generator:
    """The generator of environment ``index``; scan 0 builds the room, scan k >= 1 its k-th rescan."""
    return np.random.default_rng([seed, index, scan])


def _hex(rng: np.random.Generator, n: int) -> str:
    return "".join(f"{int(b):x}" for b in rng.integers(0, 16, n))


def scan_ids(rng: np.random.Generator, n: int) -> tuple[str, ...]:
    """n UUID-looking ids of one environment: like real 3RScan, they share the 2nd and 3rd groups."""
    first = int(rng.integers(0, 1 << 32))
    mid = f"{_hex(rng, 4)}-{_hex(rng, 4)}"
    out = []
    for _ in range(n):
        out.append(f"{first:08x}-{mid}-{_hex(rng, 4)}-{_hex(rng, 12)}")
        first = (first + int(rng.integers(1, 17))) % (1 << 32)
    return tuple(out)


def plan(cfg: SampleConfig) -> list[EnvPlan]:
    """Environments until cfg.scans scans (the last one's rescans cut to fit); whole environments per split."""
    sizes, total = [], 0
    while total < cfg.scans:
        n = 1 + int(env_rng(cfg.seed, len(sizes), SIZE_STREAM).choice(3, p=RESCANS_P))
        n = min(n, cfg.scans - total)
        sizes.append(n)
        total += n
    id_rng = np.random.default_rng([cfg.seed, ID_STREAM])
    ids, seen = [], set()
    for n in sizes:
        env_ids = scan_ids(id_rng, n)
        while seen & set(env_ids):  # practically never; keeps ids unique whatever the seed
            env_ids = scan_ids(id_rng, n)
        seen |= set(env_ids)
        ids.append(env_ids)
    val = _validation(sizes, cfg, np.random.default_rng([cfg.seed, SPLIT_STREAM]))
    return [EnvPlan(k, ids[k], "validation" if k in val else "train") for k in range(len(sizes))]


def _validation(sizes: list[int], cfg: SampleConfig, rng: np.random.Generator) -> set[int]:
    """Environments, in a seeded order, taken while they fit round(val_fraction * scans) validation scans."""
    target = round(cfg.val_fraction * cfg.scans)
    if target == 0:
        return set()
    chosen, count = set(), 0
    for k in rng.permutation(len(sizes)):
        if count + sizes[k] <= target or not chosen:
            chosen.add(int(k))
            count += sizes[k]
    if len(chosen) == len(sizes) and cfg.val_fraction < 1.0 and len(sizes) > 1:
        chosen.discard(max(chosen))  # keep a train environment unless everything was asked for
    return chosen
