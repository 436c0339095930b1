"""Reading a scan (pipelines/inputs/scan_input.py): every format gives the same Scan, and the points of its objects."""
import shutil
from pathlib import Path

import numpy as np
from tiny_dataset import OBJECTS, REF

from oar_data.layout import SEMSEG
from oar_data.vocab import bundled_vocabulary
from pipelines.inputs.scan_input import FORMATS, ScanRequest, read_scan, resolve_source, sample_points

LABELS_PLY = "labels.instances.align.annotated.v2.ply"


def test_a_folder_and_its_labels_ply_read_as_one_scan(tiny_shards, tmp_path):
    folder = Path(tiny_shards).parent / "3RScan" / REF
    ply = tmp_path / f"{REF}.ply"  # the stem is a mesh's scan id, the key of the seed rule
    shutil.copy(folder / LABELS_PLY, ply)
    shutil.copy(folder / SEMSEG, tmp_path / SEMSEG)
    classes = bundled_vocabulary().classes
    scans = {}
    for path in (folder, ply):
        src = resolve_source(ScanRequest(str(path)))
        scans[src.kind] = read_scan(src, ScanRequest(str(path)), classes)
    assert set(scans) == set(FORMATS) - {"scannet"}  # the third format: the test below
    one, other = scans["3rscan"], scans["mesh"]
    assert one.object_ids == other.object_ids == sorted(OBJECTS)
    assert one.given == other.given  # the semseg.v2.json beside the labels PLY, read with its own objectId
    assert one.source.scan_id == other.source.scan_id == REF
    np.testing.assert_array_equal(sample_points(one, 16, 0), sample_points(other, 16, 0))
    assert sample_points(one, 16, 0).shape == (len(OBJECTS), 16, 3)


def test_the_objects_asked_for_come_in_their_order(tiny_shards):
    folder = Path(tiny_shards).parent / "3RScan" / REF
    request = ScanRequest(str(folder), objects=(3, 1))
    scan = read_scan(resolve_source(request), request, bundled_vocabulary().classes)
    assert scan.object_ids == [3, 1]
    full = read_scan(resolve_source(ScanRequest(str(folder))), ScanRequest(str(folder)), bundled_vocabulary().classes)
    points = dict(zip(full.object_ids, sample_points(full, 16, 0)))
    np.testing.assert_array_equal(sample_points(scan, 16, 0), np.stack([points[3], points[1]]))


def test_every_format_reads_one_scene_as_the_same_scan(tmp_path):
    """A generated scan as a 3RScan folder, its labels PLY and a ScanNet scene folder: one Scan, one set of points."""
    from scannet_layout import write_scannet

    sample = Path(__file__).resolve().parents[2] / "samples" / "3RScan" / "79b5b5a9-08a8-5d60-5bcf-f5f83ed28a09"
    ply = tmp_path / f"{sample.name}.ply"
    shutil.copy(sample / LABELS_PLY, ply)
    shutil.copy(sample / SEMSEG, tmp_path / SEMSEG)
    scans = {}
    for path in (sample, ply, write_scannet(sample, tmp_path / "scannet")):
        src = resolve_source(ScanRequest(str(path)))
        scans[src.kind] = read_scan(src, ScanRequest(str(path)), bundled_vocabulary().classes)
    assert set(scans) == set(FORMATS)
    points = [sample_points(s, 32, 0) for s in scans.values()]
    assert len({tuple(s.object_ids) for s in scans.values()}) == 1
    assert all(np.array_equal(points[0], p) for p in points[1:])
    assert scans["scannet"].colors is not None and scans["3rscan"].colors is None
