"""`oar turn-dataset`'s PLY text path (pipelines/turn_dataset.py): the vectorised token move, byte for byte against
a row-by-row reference, across block boundaries, and the fallback to the general writer for irregular rows."""
from __future__ import annotations

import random

import numpy as np
import pytest

import pipelines.turn_dataset as td
from oar_data.errors import PLYFormatError
from oar_data.frames import rotate_points
from oar_data.ply import read_ply

HEADER = ("ply\nformat ascii 1.0\ncomment made by a test\nelement vertex {n}\nproperty float x\nproperty float y\n"
          "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
          "property ushort objectId\nproperty ushort globalId\nproperty uchar NYU40\nproperty uchar Eigen13\n"
          "property uchar RIO27\nelement face {m}\nproperty list uchar uint vertex_indices\nend_header\n")


def _token(rng: random.Random) -> str:
    """A coordinate as other writers spell it: any sign ('+' too), a bare 0, long and short mantissas, exponents."""
    mag = rng.choice(["0", "1", "0.5", "12.25", "3.14159274", "1e-3", "2.5E+2",
                      f"{rng.random() * 100:.{rng.randint(0, 9)}f}"])
    return rng.choice(["", "-", "+"]) + mag


def _text_ply(rows: list[str], faces: str = "3 0 1 2\n") -> bytes:
    return (HEADER.format(n=len(rows), m=faces.count("\n")) + "".join(r + "\n" for r in rows) + faces).encode()


def _rows(rng: random.Random, n: int) -> list[str]:
    return [" ".join([_token(rng), _token(rng), _token(rng), "1", "2", "3", "7", "8", "4", "5", "6"]) for _ in range(n)]


def _expected_row(row: str, theta: int) -> str:
    """The reference, one row at a time: x' and y' are ±y, ±x of rotate_points at θ, each written as its input
    magnitude with the new sign (a '+' is dropped), every other byte kept."""
    toks = row.split(" ")
    (nx, mx), (ny, my) = [(t.startswith("-"), t[1:] if t[:1] in "+-" else t) for t in toks[:2]]
    a, b = {90: ((not ny, my), (nx, mx)), 180: ((not nx, mx), (not ny, my)), 270: ((ny, my), (not nx, mx))}[theta]
    return " ".join([("-" if a[0] else "") + a[1], ("-" if b[0] else "") + b[1], *toks[2:]])


@pytest.mark.parametrize("block", [7, 100, td._BLOCK])  # 7: every row longer than a block; 100: rows straddle blocks
@pytest.mark.parametrize("theta", [90, 180, 270, 450])
def test_text_turn_is_the_row_by_row_reference(tmp_path, monkeypatch, block, theta):
    monkeypatch.setattr(td, "_BLOCK", block)
    rows = _rows(random.Random(theta + block), 200)
    src, dst = tmp_path / "in.ply", tmp_path / "out.ply"
    src.write_bytes(_text_ply(rows))
    assert td.turn_ply(src, dst, theta) == "ascii"
    key = theta % 360
    assert dst.read_bytes() == _text_ply([_expected_row(r, key) for r in rows])
    before, after = read_ply(src), read_ply(dst)
    np.testing.assert_array_equal(after.vertices, rotate_points(before.vertices, key))
    np.testing.assert_array_equal(after.faces, before.faces)


@pytest.mark.parametrize("theta", [90, 180, 270])
def test_long_x_beside_short_rows(tmp_path, theta):
    """An x token longer than a short row's tail: |x| is then moved byte by byte (a whole-width move would spill
    into the next row)."""
    rows = ["-0." + "7" * 40 + " 1 2 3 4 5 6 7 8 9 1", "1 -2 0 0 0 0 0 0 0 0 0", "+3 4 0 0 0 0 0 0 0 0 0"]
    src, dst = tmp_path / "in.ply", tmp_path / "out.ply"
    src.write_bytes(_text_ply(rows))
    td.turn_ply(src, dst, theta)
    assert dst.read_bytes() == _text_ply([_expected_row(r, theta) for r in rows])


def test_checked_bytes_are_the_turned_bytes(tmp_path):
    """Given the bytes, turn_ply checks and turns those (one read), not what the path holds by then."""
    rows = _rows(random.Random(3), 20)
    src, dst = tmp_path / "in.ply", tmp_path / "out.ply"
    src.write_bytes(b"not a PLY")
    td.turn_ply(src, dst, 90, _text_ply(rows))
    assert dst.read_bytes() == _text_ply([_expected_row(r, 90) for r in rows])
    with pytest.raises(PLYFormatError, match="in.ply"):  # the path is named in the error of bytes that fail the check
        td.turn_ply(src, tmp_path / "out2.ply", 90, _text_ply(rows)[:-40])
    assert not (tmp_path / "out2.ply").exists()


@pytest.mark.parametrize("bad", ["  ", "\t", "\r"])
def test_irregular_rows_rewritten_by_the_general_writer(tmp_path, bad):
    """Rows the token move cannot take (not single-space separated) are written anew from the checked values."""
    rows = _rows(random.Random(5), 30)
    rows[17] = rows[17].replace(" ", bad, 1)
    data = _text_ply(rows)
    start = td._data_start(data)
    assert td._turn_ascii(data, start, len(rows), 90) is None
    src, dst = tmp_path / "in.ply", tmp_path / "out.ply"
    src.write_bytes(data)
    td.turn_ply(src, dst, 90)
    np.testing.assert_array_equal(read_ply(dst).vertices, rotate_points(read_ply(src).vertices, 90))
    assert dst.read_bytes() != _text_ply([_expected_row(r, 90) for r in rows])


def test_no_vertices_and_binary_unchanged_in_layout(tmp_path):
    """No rows: the file as it is; a binary PLY keeps its header and faces byte for byte, its x y moved."""
    from oar_samplegen.ply_writer import write_ply

    data = _text_ply([], faces="")
    assert b"".join(td._turn_ascii(data, td._data_start(data), 0, 180)) == data
    s = read_ply(_write(tmp_path / "t.ply", _text_ply(_rows(random.Random(9), 40))))
    write_ply(tmp_path / "b.ply", s.vertices, s.colors, s.object_ids, s.global_ids, s.nyu40, s.eigen13, s.rio27,
              s.faces, binary=True)
    assert td.turn_ply(tmp_path / "b.ply", tmp_path / "b90.ply", 90) == "binary_little_endian"
    a, b = (tmp_path / "b.ply").read_bytes(), (tmp_path / "b90.ply").read_bytes()
    start, size = td._data_start(a), 22 * len(s.vertices)
    assert len(a) == len(b) and a[:start] == b[:start] and a[start + size:] == b[start + size:]
    np.testing.assert_array_equal(read_ply(tmp_path / "b90.ply").vertices, rotate_points(s.vertices, 90))


def _write(path, data: bytes):
    path.write_bytes(data)
    return path
