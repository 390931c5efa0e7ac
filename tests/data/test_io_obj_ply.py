"""OBJ/PLY readers and writers: file vertex order kept, exact round trips on real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dynsurf.data.formats import read_sequence, write_sequence
from dynsurf.data.formats.mesh_folder import list_frames, read_mesh_folder
from dynsurf.data.formats.obj import format_obj, parse_obj, read_obj
from dynsurf.data.formats.ply import read_ply
from dynsurf.errors import InputError
from tests.data.io_fixtures import real, write_obj_folder

UV_SPLIT_OBJ = b"""# a quad whose corners carry different texture coordinates per face
v 0 0 0
v 1 0 0
v 0 1 0
v 1 1 0
v 2 2 2
vt 0 0
vt 1 0
vt 0 1
vt 1 1
vt 0.5 0.5
vn 0 0 1
f 4/1/1 2/2/1 3/3/1
f 2/4/1 1/5/1 3/1/1
"""


def test_obj_keeps_file_vertex_order_where_trimesh_splits_by_uv(tmp_path: Path) -> None:
    p = tmp_path / "uv.obj"
    p.write_bytes(UV_SPLIT_OBJ)
    fr = read_obj(p)
    expected = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 2]]
    assert fr.vertices.tolist() == expected  # every `v` line, in file order, none merged
    assert fr.faces.tolist() == [[3, 1, 2], [1, 0, 2]]
    # trimesh's default OBJ load would not do: it splits vertices by UV
    tm = trimesh.load(p, process=False)
    assert len(tm.vertices) != len(expected)


def test_obj_matches_trimesh_on_real_frame(tmp_path: Path) -> None:
    v, f = real("pdance", 1)
    (p,) = write_obj_folder(tmp_path, v, f)
    fr = read_obj(p)
    tm = trimesh.load(p, process=False, maintain_order=True)
    np.testing.assert_array_equal(fr.vertices, np.asarray(tm.vertices, np.float32))
    np.testing.assert_array_equal(fr.faces, tm.faces)
    np.testing.assert_array_equal(fr.vertices, v[0])  # 9 digits: float32 exact


def test_obj_polygons_negative_indices_and_comments(tmp_path: Path) -> None:
    data = (b"v 0 0 0 # origin\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0 0.5 0.5\n"
            b"g quad\nusemtl skin\nf -4 -3 -2 -1\nf 1//1 2//1 4//1\n")
    fr = parse_obj(data, Path("x.obj"))
    assert fr.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    assert fr.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 3]]  # quad fan-triangulated


def test_obj_bad_vertex_line_names_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.obj"
    p.write_bytes(b"v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match=r"bad\.obj.*bad vertex line"):
        read_obj(p)


@pytest.mark.slow
def test_natural_sort_of_frames(tmp_path: Path) -> None:
    v, f = real("samba", 12)
    write_obj_folder(tmp_path / "seq", v, f)
    names = [p.name for p in list_frames(tmp_path / "seq")]
    assert names[:3] == ["mesh_0.obj", "mesh_1.obj", "mesh_2.obj"] and names[10] == "mesh_10.obj"
    raw = read_mesh_folder(tmp_path / "seq", workers=1)
    np.testing.assert_array_equal(raw.vertices, v)  # frame order = natural order


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_mesh_folder_round_trip_real_data(tmp_path: Path, fmt: str) -> None:
    v, f = real("chickenCrossing", 6)
    paths = write_sequence(tmp_path / "out", v, f, fmt, name="chicken")
    assert [p.name for p in paths][:2] == [f"chicken_0000.{fmt}", f"chicken_0001.{fmt}"]
    v2, f2, names = read_sequence(tmp_path / "out")
    np.testing.assert_array_equal(v2, v)  # obj: 9 significant digits; ply: binary float32
    np.testing.assert_array_equal(f2, f)
    assert names == [p.name for p in paths]


def test_ply_reader_keeps_order_matches_trimesh_export(tmp_path: Path) -> None:
    v, f = real("pdance", 1)
    p = tmp_path / "t.ply"
    trimesh.Trimesh(v[0], f, process=False).export(p, encoding="ascii")
    v2, f2 = read_ply(p)
    np.testing.assert_allclose(v2, v[0], atol=1e-6)
    np.testing.assert_array_equal(f2, f)


@pytest.mark.slow
def test_pool_and_serial_reads_agree(tmp_path: Path) -> None:
    v, f = real("chickenCrossing", 60)
    write_obj_folder(tmp_path / "seq", v, f)
    a = read_mesh_folder(tmp_path / "seq", workers=1)
    b = read_mesh_folder(tmp_path / "seq", workers=2)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(b.vertices, v)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(3, 40), st.just(3)),
              elements=st.floats(-1e6, 1e6, width=32, allow_subnormal=False)))
def test_obj_text_round_trip_is_exact_for_any_float32(v: np.ndarray) -> None:
    f = np.array([[0, 1, 2]], np.int32)
    fr = parse_obj(format_obj(v, f), Path("p.obj"))
    np.testing.assert_array_equal(fr.vertices, v)
    assert fr.faces.tolist() == [[0, 1, 2]]
