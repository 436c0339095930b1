"""make_samples: environments -> scans on disk, 3RScan.json, the 3DSSG_subset files and, beside them, the rule's
directional labels at every 15° (oar_data/rule_labels.py)."""
from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.atomic import write_json
from oar_data.frames import rotation_z
from oar_data.layout import RSCAN_DIR, RSCAN_JSON, SSG_DIR
from oar_data.rule_labels import RULE_ANGLES, RULE_FILE, write_rule_file
from oar_data.vocab import bundled_vocabulary
from oar_samplegen import dataset_files
from oar_samplegen.catalog import CLASSES
from oar_samplegen.config import SampleConfig
from oar_samplegen.heading import frame_yaw, scan_heading
from oar_samplegen.meshing import mesh_scene
from oar_samplegen.plan import EnvPlan, env_rng, plan
from oar_samplegen.programs import furnish
from oar_samplegen.relations import object_geometry, scan_relationships, turned_directional
from oar_samplegen.rescan import rescan_objects, rescan_transform
from oar_samplegen.rooms import Obj, Scene
from oar_samplegen.subgraphs import sample_subgraphs, subgraph_rows
from oar_samplegen.surfaces import SURFACE_STREAM
from oar_samplegen.visibility import scanned
from oar_samplegen.wall_fragments import WALL_STREAM

# What made a sample set (the generator version and the options that shape its scans), an OAR extension beside
# the 3DSSG files: a benchmark names its generator.
SAMPLES_FILE = "oar_samples.json"


@dataclass(frozen=True)
class Summary:
    """What one make_samples call wrote."""

    out: str
    environments: int
    scans: dict  # split -> number of scans
    subgraphs: dict  # split -> number of sub-graphs
    vertices: tuple[int, ...]  # per scan, in writing order


def scan_yaw(rng: np.random.Generator, scene: Scene, cfg: SampleConfig) -> float:
    """Room -> scan frame yaw of one scan: a multiple of 90 degrees when axis_aligned, else by cfg.heading."""
    if cfg.axis_aligned:
        return float(rng.integers(4)) * np.pi / 2
    return frame_yaw(scan_heading(rng, scene, cfg.heading))


def env_frame(rng: np.random.Generator, scene: Scene, yaw: float) -> np.ndarray:
    """(4, 4) room -> reference frame: ``yaw`` about the room centre, and a shift of up to a metre."""
    out = np.eye(4)
    out[:3, :3] = rotation_z(yaw, radians=True)
    out[:3, 3] = -out[:3, :3] @ [scene.W / 2, scene.D / 2, 0.0] + [*rng.uniform(-1.0, 1.0, 2), 0.0]
    return out


def fragments(rng: np.random.Generator, scene: Scene) -> list[tuple]:
    """1-3 unlabelled lumps (objectId 0) along the walls, as reconstructions have."""
    out = []
    for _ in range(int(rng.integers(1, 4))):
        s = scene.sides[int(rng.integers(4))]
        p = s.origin + s.direction * rng.uniform(0.2, s.length - 0.2) + s.normal * 0.1
        out.append(("ell", (p[0], p[1], 0.04), (0.12, 0.08, 0.04)))
    return out


def _scan(folder: Path, scan_id: str, objects: list[Obj], unlabelled: list, frames: tuple, spacing: float,
          rng: np.random.Generator, reference: bool, rel_index: dict, room: tuple[float, float] | None,
          surface_rng: np.random.Generator | None = None) -> tuple[list[dict], int, list]:
    """Mesh, write and annotate one scan; returns its sub-graph entries, vertex count and rule rows at every 15°.
    room: (width, depth) to write only what a scanner sees of it (generator 2, oar_samplegen.visibility), None to
    write every face (generator 1). The annotation reads the whole objects either way. surface_rng: structure
    surfaces roughened (generator 3), None: planes."""
    room_to_ref, room_to_own = frames
    mesh = mesh_scene(objects, unlabelled, spacing, rng, surface_rng)
    written = mesh if room is None else scanned(mesh, scan_id, *room, objects, spacing)
    dataset_files.write_scan(folder / scan_id, scan_id, written, objects, room_to_ref, room_to_own, reference)
    ref_vertices = dataset_files.apply(room_to_ref, mesh.vertices)
    labelled = [o for o in objects if o.label in CLASSES]
    geom = object_geometry(ref_vertices, mesh.vertices, mesh.faces, mesh.object_ids, [o.oid for o in labelled])
    rows = scan_relationships(labelled, geom, rng)
    entries = []
    for k, members in enumerate(sample_subgraphs(labelled, geom, rng), start=1):
        labels = {m: mesh.labels[m] for m in members}
        rows_k = subgraph_rows(rows, members, rel_index)
        entries.append(dataset_files.subgraph_entry(scan_id, k, members, labels, rows_k))
    return entries, len(written.vertices), turned_directional(labelled, geom, RULE_ANGLES)


def _environment(cfg: SampleConfig, env: EnvPlan, rscan: Path, rel_index: dict, on_scan,
                 rule: dict) -> tuple[dict, list, list]:
    """All scans of one environment; returns its 3RScan.json entry, sub-graph entries, vertex counts; puts each
    scan's rule rows into ``rule``."""
    rng = env_rng(cfg.seed, env.index, 0)
    scene = furnish(rng, wall_rng=env_rng(cfg.seed, env.index, WALL_STREAM) if cfg.generator >= 4 else None)
    ref_yaw = scan_yaw(rng, scene, cfg)
    room_to_ref = env_frame(rng, scene, ref_yaw)
    lumps = fragments(rng, scene)
    spacing = 1.0 / np.sqrt(cfg.vertices_per_m2)
    room = (scene.W, scene.D) if cfg.generator >= 2 else None
    entries, counts, rescans = [], [], []
    for j, scan_id in enumerate(env.scan_ids):
        r = rng if j == 0 else env_rng(cfg.seed, env.index, j)
        if j == 0:
            objects, room_to_own = scene.objects, room_to_ref
        else:
            objects, changes = rescan_objects(scene, r)
            transform = rescan_transform(r, ref_yaw - scan_yaw(r, scene, cfg), tilted=not cfg.axis_aligned)
            room_to_own = np.linalg.inv(transform) @ room_to_ref
            rescans.append(dataset_files.rescan_entry(scan_id, transform, changes.removed, changes.moved, room_to_ref))
        surfaces = env_rng(cfg.seed, env.index, SURFACE_STREAM + j) if cfg.generator >= 3 else None
        e, n, rule[scan_id] = _scan(rscan, scan_id, objects, lumps, (room_to_ref, room_to_own), spacing, r, j == 0,
                                    rel_index, room, surfaces)
        entries += e
        counts.append(n)
        if on_scan is not None:
            on_scan(scan_id)
    return dataset_files.environment_entry(env.scan_ids[0], env.split, rescans), entries, counts


def _prepare(out: Path, overwrite: bool) -> None:
    """Refuse to mix a new set with an existing one, unless asked to replace it."""
    existing = [out / name for name in (RSCAN_DIR, SSG_DIR) if (out / name).exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]}: already there; expected an output folder without 3RScan/ and "
                              "3DSSG_subset/ (or overwrite=True to replace them)")
    for path in existing:
        shutil.rmtree(path)


def make_samples(cfg: SampleConfig, on_scan: Callable[[str], None] | None = None) -> Summary:
    """Write cfg.scans synthetic scans in the real 3RScan + 3DSSG layout under cfg.out; on_scan(scan_id) after each."""
    out = Path(cfg.out)
    rscan = out / RSCAN_DIR
    _prepare(out, cfg.overwrite)
    rscan.mkdir(parents=True)
    vocab = bundled_vocabulary()
    rel_index = {name: i for i, name in enumerate(vocab.relationships)}
    envs, entries, counts = [], {"train": [], "validation": []}, []
    split_ids = {"train": [], "validation": []}
    rule: dict = {}
    for env in plan(cfg):
        entry, sg, n = _environment(cfg, env, rscan, rel_index, on_scan, rule)
        envs.append(entry)
        entries[env.split] += sg
        split_ids[env.split] += list(env.scan_ids)
        counts += n
    dataset_files.write_rscan_json(rscan / RSCAN_JSON, envs)
    dataset_files.write_ssg(out / SSG_DIR, entries, split_ids)
    if cfg.rule_labels:
        write_rule_file(out / SSG_DIR / RULE_FILE, rule)
    write_json(out / SSG_DIR / SAMPLES_FILE, {"generator": cfg.generator, "scans": cfg.scans, "seed": cfg.seed,
                                             "density": cfg.density, "axis_aligned": cfg.axis_aligned,
                                             "heading": cfg.heading, "val_fraction": cfg.val_fraction})
    return Summary(str(out), len(envs), {k: len(v) for k, v in split_ids.items()},
                   {k: len(v) for k, v in entries.items()}, tuple(counts))
