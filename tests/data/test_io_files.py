"""npz, PC2, MDD and USD readers/writers: exact float32 round trips on real data."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.formats import read_raw, read_sequence, write_sequence
from dynsurf.data.formats.usd import triangulate
from dynsurf.errors import InputError, TopologyMismatchError
from tests.data.io_fixtures import real


def test_npz_round_trip_and_shared_layout(tmp_path: Path, shared_data: Path) -> None:
    v, f = real("pdance", 10, start=40)
    (p,) = write_sequence(tmp_path / "a.npz", v, f, "npz", fps=25.0)
    raw = read_raw(p)
    np.testing.assert_array_equal(raw.vertices, v)
    np.testing.assert_array_equal(raw.faces, f)
    assert raw.fps == 25.0
    # the layout of ../shared/data reads as is (frame names come from the file)
    raw = read_raw(shared_data / "samba.npz")
    assert raw.vertices.shape == (175, 9971, 3) and raw.frame_names[0] == "mesh_0000.obj"


@pytest.mark.parametrize("fmt", ["pc2", "mdd"])
def test_point_cache_round_trip_with_template(tmp_path: Path, fmt: str) -> None:
    v, f = real("chickenCrossing", 9)
    paths = write_sequence(tmp_path / f"walk.{fmt}", v, f, fmt, fps=50.0)
    assert [p.name for p in paths] == [f"walk.{fmt}", f"walk.{fmt}.obj"]  # cache + template
    v2, f2, _ = read_sequence(paths[0], template=paths[1])
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(f2, f)
    if fmt == "mdd":
        assert read_raw(paths[0], paths[1]).fps == 50.0  # from the per-frame times


def test_pc2_header_layout(tmp_path: Path) -> None:
    v, f = real("pdance", 3)
    (p, _) = write_sequence(tmp_path / "x.pc2", v, f, "pc2")
    magic, version, points, _start, _rate, samples = struct.unpack_from("<12siiffi",
                                                                        p.read_bytes())
    assert (magic, version, points, samples) == (b"POINTCACHE2\0", 1, v.shape[1], 3)


def test_mdd_with_blender_rest_frame(tmp_path: Path) -> None:
    v, f = real("pdance", 4)
    (p, tpl) = write_sequence(tmp_path / "b.mdd", v, f, "mdd")
    data = p.read_bytes()
    body = 8 + 4 * len(v)
    rest = (v[0] * 0.5).astype(">f4").tobytes()  # Blender writes a rest pose first
    p.write_bytes(data[:body] + rest + data[body:])
    v2, _, _ = read_sequence(p, template=tpl)
    np.testing.assert_array_equal(v2, v)


def test_truncated_point_cache_is_refused(tmp_path: Path) -> None:
    v, f = real("pdance", 4)
    (p, tpl) = write_sequence(tmp_path / "c.pc2", v, f, "pc2")
    p.write_bytes(p.read_bytes()[:-12])
    with pytest.raises(InputError, match=r"c\.pc2.*truncated or corrupt"):
        read_sequence(p, template=tpl)


def test_point_cache_template_vertex_count_mismatch(tmp_path: Path) -> None:
    v, f = real("pdance", 4)
    other_v, other_f = real("chickenCrossing", 1)
    (p,) = write_sequence(tmp_path / "c.mdd", v, f, "mdd", template=False)
    (tpl,) = write_sequence(tmp_path / "other", other_v, other_f, "ply")
    with pytest.raises(TopologyMismatchError, match=r"c\.mdd.*other_0000\.ply has 3030 "
                       r"vertices, the point cache has 7061"):
        read_sequence(p, template=tpl)
    with pytest.raises(InputError, match="--template"):
        read_sequence(p)


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_usd_round_trip(tmp_path: Path, suffix: str) -> None:
    v, f = real("samba", 5, start=100)
    (p,) = write_sequence(tmp_path / f"samba{suffix}", v, f, "usd", fps=24.0, up_axis="z",
                          units="cm")
    raw = read_raw(p)
    np.testing.assert_array_equal(raw.vertices, v)
    np.testing.assert_array_equal(raw.faces, f)
    assert (raw.fps, raw.up_axis, raw.units) == (24.0, "z", "cm")
    if suffix == ".usda":
        assert p.read_bytes().startswith(b"#usda")


def _usd_quads(path: Path, point_counts: list[int]) -> None:
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/Cap/Body")
    mesh.CreateFaceVertexCountsAttr([4, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 0, 2, 4])
    pts = mesh.CreatePointsAttr()
    for t, n in enumerate(point_counts):
        pts.Set([(float(i), float(t), 0.0) for i in range(n)], float(t))
    stage.GetRootLayer().Save()


def test_usd_polygons_are_fan_triangulated(tmp_path: Path) -> None:
    p = tmp_path / "quads.usda"
    _usd_quads(p, [5, 5, 5])
    raw = read_raw(p)
    assert raw.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 4]]
    assert raw.vertices.shape == (3, 5, 3) and raw.vertices[2, 0, 1] == 2.0
    assert any("fan-triangulated 1 polygons" in n for n in raw.notes)
    tris, split = triangulate(np.array([5]), np.arange(5), p)
    assert split == 1 and tris.tolist() == [[0, 1, 2], [0, 2, 3], [0, 3, 4]]


def test_usd_point_count_change_names_frame(tmp_path: Path) -> None:
    p = tmp_path / "grow.usda"
    _usd_quads(p, [5, 5, 6])
    with pytest.raises(TopologyMismatchError, match=r"grow\.usda, frame 2: .*6 points"):
        read_raw(p)


def test_usd_garbage_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "junk.usda"
    p.write_text("#usda 1.0\ndef Mesh \"m\" { int[] faceVertexCounts = [3\n")
    with pytest.raises(InputError, match=r"junk\.usda.*unreadable USD"):
        read_raw(p)
