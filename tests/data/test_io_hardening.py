"""Bad capture files: one clear InputError naming the file (line, frame), never a traceback
and never a silently wrong result; exports that never clash or half-write. Synthetic data."""

from __future__ import annotations

import io
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.exporter import export_dataset
from dynsurf.data.formats import read_raw, read_sequence, template_path, write_sequence
from dynsurf.data.formats.obj import parse_obj
from dynsurf.data.formats.ply import parse_ply
from dynsurf.data.importer import import_motions
from dynsurf.errors import DynsurfError, InputError, TopologyMismatchError
from tests.data.io_fixtures import leftovers, snapshot
from tests.data.synthetic import grid, mdd_bytes, pc2_bytes, trimesh_obj

QUAD = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"


def refused(inputs: list[Path], out: Path, match: str, err: type[Exception] = InputError,
            **kw: object) -> None:
    with pytest.raises(err, match=match):
        import_motions(inputs, out, workers=1, **kw)  # type: ignore[arg-type]
    assert not out.exists() and leftovers(out.parent) == []


# --- OBJ -------------------------------------------------------------------------------------

def test_obj_colour_on_some_vertex_lines() -> None:
    data = (b"v 0 0 0\nv 1 0 0 0.5 0.5 0.5\nv 1 1 0\nv 0 1 0 1 1 1\nf 1 2 3\nf 1 3 4\n")
    fr = parse_obj(data, Path("c.obj"))
    assert fr.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    # 3 + 6 + 3 values: the old fast path read it as 3 vertices of 4 values
    fr = parse_obj(b"v 0 0 0\nv 1 0 0 0.5 0.5 0.5\nv 0 1 0\nf 1 2 3\n", Path("c.obj"))
    assert fr.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


@pytest.mark.parametrize("faces,match", [
    (b"f 1 2\nf 1 2 3 4\n", r"x\.obj: line 5: face with 2 corners"),
    (b"f 1.0 2 3\n", r"x\.obj: line 5: face corner is not an integer vertex index"),
    (b"f 1 2 3e0\n", r"x\.obj: line 5: face corner is not an integer"),
    (b"f 0 1 2\n", r"x\.obj: line 5: face corner index 0"),
    (b"f -9 1 2\n", r"x\.obj: line 5: relative index -9 reaches before the first vertex"),
])
def test_obj_bad_face_lines_are_refused_by_line(faces: bytes, match: str) -> None:
    with pytest.raises(InputError, match=match):
        parse_obj(QUAD + faces, Path("x.obj"))


def test_obj_bad_vertex_lines_are_refused_by_line() -> None:
    for bad, what in ((b"v 1 2\n", "with 2 values"), (b"v 1 2 \xff\n", r"\(not numbers\)"),
                      (b"v 1 2 3 4 5 6 7 8\n", "with 8 values")):
        with pytest.raises(InputError, match=rf"x\.obj: line 5: .*vertex line {what}"):
            parse_obj(QUAD + bad + b"f 1 2 3\n", Path("x.obj"))


def test_obj_leading_spaces_uv_normals_negative_and_quads() -> None:
    data = (b"  v 0 0 0\n\tv 1 0 0\nv 1 1 0 # corner\n v 0 1 0\nvt 0 0\nvn 0 0 1\n"
            b"  f 1/1/1 2/1/1 3/1/1 4//1\nf -4 -2 -1\n")
    fr = parse_obj(data, Path("x.obj"))
    assert fr.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    assert fr.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]
    assert fr.split == 1
    # the same faces from the fast path (no leading spaces) and from PLY: one fan rule
    plain = parse_obj(QUAD + b"f 1 2 3 4\n", Path("x.obj"))
    ply = (b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
           b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
           b"end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    assert plain.faces.tolist() == parse_ply(ply, Path("x.ply"))[1].tolist() == [[0, 1, 2],
                                                                                 [0, 2, 3]]


def test_obj_relative_faces_compared_by_place_not_bytes(tmp_path: Path) -> None:
    """Same `f -3 -2 -1` bytes after another vertex: other triangles, caught."""
    seq = tmp_path / "seq"
    seq.mkdir()
    (seq / "m_1.obj").write_bytes(QUAD + b"f -3 -2 -1\n")
    (seq / "m_2.obj").write_bytes(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf -3 -2 -1\nv 0 1 0\n")
    with pytest.raises(TopologyMismatchError, match=r"m_2\.obj, frame 1: face connectivity"):
        read_raw(seq, workers=1)


@pytest.mark.parametrize("names,match", [
    (["walk_1.obj", "walk_2.obj", "run_1.obj"], r"folder mixes frame files named differently "
     r"\(2 like walk_1\.obj, 1 like run_1\.obj\)"),
    (["a.obj", "b.obj"], r"folder mixes frame files named differently"),
    (["Take.obj", "take.obj"], r"frame files Take\.obj, take\.obj, \.\.\. have no frame "
     r"number"),
    (["cam1_f1.obj", "cam1_f2.obj", "cam2_f1.obj"], r"more than one number changes across "
     r"the frame names"),
    (["m_1.obj", "m_01.obj"], r"m_1\.obj and m_01\.obj are both frame 1"),
])
def test_mesh_folder_naming_is_one_numbered_sequence(tmp_path: Path, names: list[str],
                                                     match: str) -> None:
    v, f = grid(1)
    seq = tmp_path / "seq"
    seq.mkdir()
    for n in names:
        trimesh_obj(seq / n, v[0], f)
    refused([seq], tmp_path / "ds", match)


def test_mesh_folder_gap_and_stray_files(tmp_path: Path) -> None:
    v, f = grid(4)
    seq = tmp_path / "seq"
    seq.mkdir()
    for t in (0, 1, 3, 4):  # a constant number after the frame number is not the frame
        trimesh_obj(seq / f"take2_{t}_lod0.obj", v[min(t, 3)], f)
    (seq / "README.md").write_text("not a frame")
    (seq / "sub").mkdir()
    raw = read_raw(seq, workers=1)
    assert len(raw.vertices) == 4
    assert any("frame numbers skip in 1 place(s), first from 1 to 3" in n for n in raw.notes)
    (tmp_path / "empty").mkdir()
    refused([tmp_path / "empty"], tmp_path / "ds", r"empty: no \.obj or \.ply files")


# --- PLY -------------------------------------------------------------------------------------

def _ply(fmt: str, nv: int, nf: int, body: bytes) -> bytes:
    return (f"ply\nformat {fmt} 1.0\ncomment caf\xe9\nelement vertex {nv}\nproperty float x\n"
            f"property float y\nproperty float z\nproperty uchar red\nelement face {nf}\n"
            "property list uchar int vertex_indices\nend_header\n").encode("latin-1") + body


ASCII_BODY = b"0 0 0 9\n1 0 0 9\n1 1 0 9\n0 1 0 9\n"


@pytest.mark.parametrize("data,match", [
    (_ply("ascii", 4, 2, ASCII_BODY + b"3 0 1 2\n"), r"declares 6 element lines, the file "
     r"has 5"),
    (_ply("ascii", 10**12, 1, ASCII_BODY + b"3 0 1 2\n"), r"declares 1,000,000,000,001"),
    (_ply("ascii", 4, 2, ASCII_BODY + b"2 0 1\n3 0 1 2\n"), r"face 0 has 2 corners"),
    (_ply("ascii", 4, 1, ASCII_BODY + b"3 0 1 2.5\n"), r"face indices are not integers"),
    (_ply("binary_little_endian", 10**15, 0, b"\0" * 40), r"declares 1,000,000,000,000,000 "
     r"vertex elements"),
    (_ply("binary_little_endian", 1, 5, b"\0" * 13 + b"\3"), r"declares 5 face elements \(at "
     r"least 5 bytes\) but only 1 bytes follow"),
    (_ply("binary_little_endian", 1, 2, b"\0" * 13 + b"\3" + b"\0" * 12 + b"\4" + b"\0" * 8),
     r"ends inside face 1 of 2"),
    (_ply("binary_little_endian", 1, 0, b"\0" * 13 + b"\1" * 13),
     r"13 bytes after the last PLY element"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
     r"lacks x y z \(has x\)"),
    (b"ply\nformat ascii 1.0\nelement vertex two\nend_header\n", r"bad PLY header line 3"),
    (b"ply\nformat ascii 1.0\n" + b"comment " * 10000, r"without end_header"),
])
def test_ply_bad_files_are_refused(data: bytes, match: str) -> None:
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match=rf"x\.ply: .*{match}"):
            parse_ply(data, Path("x.ply"))
        assert tracemalloc.get_traced_memory()[1] < 50e6  # no allocation from header counts
    finally:
        tracemalloc.stop()


def test_ply_ascii_polygons_in_file_order_and_big_endian() -> None:
    data = _ply("ascii", 4, 2, ASCII_BODY + b"4 0 1 2 3\n3 3 1 0\n")
    v, f, split = parse_ply(data, Path("x.ply"))
    assert v.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [3, 1, 0]] and split == 1
    rec = np.array([(0, 0, 0, 9), (1, 0, 0, 9), (1, 1, 0, 9), (0, 1, 0, 9)],
                   dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("r", "u1")]).tobytes()
    faces = np.array([(3, (0, 1, 2)), (3, (3, 1, 0))],
                     dtype=[("n", "u1"), ("i", ">i4", (3,))]).tobytes()
    v2, f2, _ = parse_ply(_ply("binary_big_endian", 4, 2, rec + faces), Path("x.ply"))
    assert v2.tolist() == v.tolist() and f2.tolist() == [[0, 1, 2], [3, 1, 0]]


# --- point caches ----------------------------------------------------------------------------

def test_point_cache_template_with_another_vertex_order_is_refused(tmp_path: Path) -> None:
    v, f = grid(4, 8, 7)
    (tmp_path / "c.pc2").write_bytes(pc2_bytes(v))
    perm = np.random.default_rng(1).permutation(v.shape[1])
    inv = np.argsort(perm)
    trimesh_obj(tmp_path / "shuffled.obj", v[0][perm], inv[f])  # same mesh, other order
    refused([tmp_path / "c.pc2"], tmp_path / "ds", r"c\.pc2: template .*shuffled\.obj does not "
            r"fit the point cache: .*% of frame 0's edges", TopologyMismatchError,
            template=tmp_path / "shuffled.obj")
    # the same mesh in another pose and other units fits (faces are all a template gives)
    trimesh_obj(tmp_path / "posed_cm.obj", v[3] * 100.0, f)
    import_motions([tmp_path / "c.pc2"], tmp_path / "ok", template=tmp_path / "posed_cm.obj")
    np.testing.assert_allclose(Dataset.open(tmp_path / "ok").motion("c").captured(), v,
                               atol=1e-6)


@pytest.mark.parametrize("data,match", [
    (pc2_bytes(np.zeros((0, 30, 3), np.float32)), r"has 0 frames;"),
    (pc2_bytes(np.zeros((1, 30, 3), np.float32)), r"has 1 frame"),
    (pc2_bytes(grid(2)[0])[:-1], r"truncated or corrupt"),
    (b"POINTCACHE2\0" + np.array([1, 30], "<i4").tobytes() + np.array([0, 1], "<f4").tobytes()
     + np.array([2**31 - 1], "<i4").tobytes(), r"2147483647 frames x 30 points"),
])
def test_pc2_bad_files(tmp_path: Path, data: bytes, match: str) -> None:
    v, f = grid(1)
    trimesh_obj(tmp_path / "t.obj", v[0], f)
    (tmp_path / "c.pc2").write_bytes(data)
    refused([tmp_path / "c.pc2"], tmp_path / "ds", rf"c\.pc2: .*{match}",
            template=tmp_path / "t.obj")


def test_mdd_header_lies_and_fps_from_times(tmp_path: Path) -> None:
    v, f = grid(3)
    trimesh_obj(tmp_path / "t.obj", v[0], f)
    bad = tmp_path / "c.mdd"
    bad.write_bytes(np.array([2**30, 30], ">i4").tobytes() + mdd_bytes(v)[8:])
    refused([bad], tmp_path / "ds", r"c\.mdd: MDD header says 1073741824 frames",
            template=tmp_path / "t.obj")
    bad.write_bytes(mdd_bytes(v, fps=50.0))
    assert read_raw(bad, tmp_path / "t.obj").fps == 50.0


# --- NPZ -------------------------------------------------------------------------------------

def _npz_with_member(path: Path, key: str, header_shape: tuple[int, ...], payload: bytes,
                     **arrays: np.ndarray) -> None:
    """An .npz whose `key` member has a hand-written .npy header (shape may lie)."""
    np.savez(path, **arrays)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False,
                                               "shape": header_shape})
    with zipfile.ZipFile(path, "a") as z:
        z.writestr(f"{key}.npy", buf.getvalue() + payload)


@pytest.mark.parametrize("arrays,match", [
    ({"vertices": np.array([[["a", "b", "c"]] * 3] * 2), "faces": np.array([[0, 1, 2]])},
     r"vertices must be numbers, got <U1"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1], "fps": np.array([30.0, 25.0])},
     r"fps must be one number, got an array of shape \(2,\)"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1], "fps": np.array("30")},
     r"fps must be one number"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1], "fps": np.float64("nan")},
     r"fps must be more than 0 and at most 10000, got nan"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1], "fps": np.float64(0)}, r"at most 10000, got 0$"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1], "fps": np.int64(-24)}, r"got -24$"),
    ({"vertices": grid(2)[0], "faces": grid(2)[1].astype(float)}, r"faces must be integers"),
    ({"vertices": grid(2)[0], "faces": np.array([[0, 1, 999]])}, r"face 0 references vertex "
     r"999"),
    ({"vertices": np.where(np.arange(30)[None, :, None] == 7, np.inf, grid(2)[0]),
      "faces": grid(2)[1]}, r"frame 0: vertex 7 has a NaN/Inf"),
])
def test_npz_bad_arrays(tmp_path: Path, arrays: dict[str, np.ndarray], match: str) -> None:
    np.savez(tmp_path / "a.npz", **arrays)
    refused([tmp_path / "a.npz"], tmp_path / "ds", rf"a\.npz(: |, ).*{match}")


def test_npz_header_declaring_10_pib_is_refused_without_allocating(tmp_path: Path) -> None:
    v, f = grid(2)
    p = tmp_path / "big.npz"
    _npz_with_member(p, "vertices", (10 * 2**50 // 12, 1, 3), b"\0" * 64, faces=f)
    tracemalloc.start()
    try:
        refused([p], tmp_path / "ds", r"big\.npz: array 'vertices' declares shape "
                r"\(938249922368853, 1, 3\) of float32 \(10,485,760\.0 GiB unpacked\), more "
                r"than this machine's memory")
        # a smaller lie: the header promises more than the archive member holds
        _npz_with_member(p, "vertices", (1000, 10, 3), b"\0" * 64, faces=f)
        refused([p], tmp_path / "ds", r"big\.npz: array 'vertices' declares shape "
                r"\(1000, 10, 3\) of float32 \(120,128 bytes\) but the archive holds 192 bytes")
        assert tracemalloc.get_traced_memory()[1] < 50e6
    finally:
        tracemalloc.stop()


def test_npz_bad_frame_names_are_ignored_with_a_note(tmp_path: Path) -> None:
    v, f = grid(3)
    np.savez(tmp_path / "a.npz", vertices=v, faces=f, frame_names=np.array("one"))
    raw = read_raw(tmp_path / "a.npz")
    assert raw.frame_names[0] == "frame_00000"
    assert raw.notes == ["frame_names ignored: shape () of <U3, expected (3,) strings"]


# --- exports ---------------------------------------------------------------------------------

def _dataset(tmp_path: Path, frames: int = 3) -> Path:
    v, f = grid(frames)
    seq = tmp_path / "take"
    seq.mkdir()
    for t in range(frames):
        trimesh_obj(seq / f"shot_{t:03d}.obj", v[t], f)
    import_motions([seq], tmp_path / "ds", workers=1)
    return tmp_path / "ds"


def test_npz_export_keeps_frame_names(tmp_path: Path) -> None:
    ds = _dataset(tmp_path)
    (p,) = export_dataset(ds, tmp_path / "out.npz", "npz")
    assert read_sequence(p)[2] == ["shot_000.obj", "shot_001.obj", "shot_002.obj"]


def test_point_cache_exports_never_clash(tmp_path: Path) -> None:
    ds = _dataset(tmp_path)
    out = tmp_path / "out"
    written = []
    for fmt, name in (("pc2", "walk.pc2"), ("mdd", "walk.mdd"), ("obj", "walk.obj"),
                      ("obj", "walk")):
        written += export_dataset(ds, out / name, fmt)
    assert sorted(p.name for p in out.iterdir()) == ["walk", "walk.mdd", "walk.mdd.obj",
                                                     "walk.obj", "walk.pc2", "walk.pc2.obj"]
    v = Dataset.open(ds).motion("take").captured()
    for cache in ("walk.pc2", "walk.mdd"):
        got = read_sequence(out / cache, template=template_path(out / cache))[0]
        np.testing.assert_allclose(got, v, atol=1e-6)


def test_export_refuses_before_writing_anything(tmp_path: Path) -> None:
    ds = _dataset(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "walk.pc2.obj").mkdir()  # the template's place is taken by a folder
    for overwrite, why in ((False, "already exists"),
                           (True, "refusing to replace it: it is a directory")):
        with pytest.raises(DynsurfError, match=rf"walk\.pc2\.obj: {why}"):
            export_dataset(ds, out / "walk.pc2", "pc2", overwrite=overwrite)
        assert sorted(p.name for p in out.iterdir()) == ["walk.pc2.obj"]
    (out / "walk.pc2.obj").rmdir()
    export_dataset(ds, out / "walk.pc2", "pc2")
    before = snapshot(out)
    with pytest.raises(DynsurfError, match=r"walk\.pc2: already exists"):
        export_dataset(ds, out / "walk.pc2", "pc2")
    assert snapshot(out) == before
    (out / "walk.pc2").unlink()
    (out / "walk.pc2.obj").write_bytes(b"theirs")
    with pytest.raises(DynsurfError, match=r"walk\.pc2\.obj: already exists"):
        write_sequence(out / "walk.pc2", *grid(2), "pc2", overwrite=False)
    assert not (out / "walk.pc2").exists()  # neither half of the pair was written
    assert (out / "walk.pc2.obj").read_bytes() == b"theirs"
    (out / "file").write_text("x")
    with pytest.raises(DynsurfError, match=r"file: refusing to replace it: it is a regular file"):
        export_dataset(ds, out / "file", "obj", overwrite=True)
    with pytest.raises(DynsurfError, match=r"cannot be written: a parent of it is a regular file"):
        export_dataset(ds, out / "file" / "x.npz", "npz")
    assert leftovers(out) == []


def test_output_under_a_file_or_unwritable_place_is_an_input_error(tmp_path: Path) -> None:
    v, f = grid(3)
    np.savez(tmp_path / "a.npz", vertices=v, faces=f)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(DynsurfError, match=r"afile/ds: cannot be written: a parent of it is a "
                       r"regular file, not a directory \(.*afile\)"):
        import_motions([tmp_path / "a.npz"], tmp_path / "afile" / "ds")
    import_motions([tmp_path / "a.npz"], tmp_path / "ds")
    for fmt, out in (("obj", "afile/y"), ("pc2", "afile/z/y.pc2")):
        with pytest.raises(DynsurfError, match=r"cannot be written: a parent of it is a regular"):
            export_dataset(tmp_path / "ds", tmp_path / out, fmt)
    # /proc refuses new entries even to root: the OSError becomes an InputError naming it
    with pytest.raises(DynsurfError, match=r"/proc.*cannot (read or )?(write|be written)"):
        import_motions([tmp_path / "a.npz"], Path("/proc/dynsurf-test-ds"))
    with pytest.raises(DynsurfError, match=r"/proc.*cannot (read or )?(write|be written)"):
        export_dataset(tmp_path / "ds", Path("/proc/dynsurf-test.npz"), "npz")


# --- USD -------------------------------------------------------------------------------------

@pytest.mark.parametrize("arc", ['(\n    subLayers = [@../outside.usda@]\n)\n',
                                 'def Xform "x" (references = @/etc/hostname@</a>) {}\n',
                                 'def Xform "x" (payload = @sub/../../outside.usda@) {}\n'])
def test_usd_composition_outside_its_folder_is_refused(tmp_path: Path, arc: str) -> None:
    from tests.data.synthetic import pxr_usd

    v, f = grid(3)
    pxr_usd(tmp_path / "outside.usda", v, f)
    (tmp_path / "shared").mkdir()
    p = tmp_path / "shared" / "take.usda"
    p.write_text("#usda 1.0\n" + arc)
    refused([p], tmp_path / "ds", r"take\.usda: refers to '.*' outside its own folder")


def test_usd_reference_inside_its_folder_is_composed(tmp_path: Path) -> None:
    from tests.data.synthetic import pxr_usd

    v, f = grid(3)
    pxr_usd(tmp_path / "body.usda", v, f)
    p = tmp_path / "take.usda"
    p.write_text('#usda 1.0\ndef Xform "Take" (references = @./body.usda@) {}\n')
    raw = read_raw(p)
    np.testing.assert_allclose(raw.vertices, v, atol=1e-6)
    p.write_text('#usda 1.0\ndef Xform "Take" (references = @./missing.usda@) {}\n')
    refused([p], tmp_path / "ds", r"take\.usda: refers to './missing\.usda', which does not")


def test_overwrite_replaces_only_a_folder_that_looks_like_an_export(tmp_path: Path) -> None:
    ds = _dataset(tmp_path)
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "thesis.tex").write_text("years of work")
    (thesis / "figs").mkdir()
    import_motions([tmp_path / "take"] * 2, tmp_path / "ds2", names=["a", "b"], workers=1)
    for d, fmt in ((ds, "obj"), (tmp_path / "ds2", "npz")):  # one folder; several sequences
        with pytest.raises(DynsurfError, match=r"thesis: refusing to replace it: it is a "
                           r"directory holding other files \(such as (figs|thesis\.tex)\)"):
            export_dataset(d, thesis, fmt, overwrite=True)
    (thesis / "thesis.tex").unlink()
    (thesis / "figs" / "plot.png").write_bytes(b"png")
    with pytest.raises(DynsurfError, match=r"thesis: refusing to replace it: .*\(such as figs\)"):
        export_dataset(ds, thesis, "obj", overwrite=True)
    assert (thesis / "figs" / "plot.png").read_bytes() == b"png"
    # an earlier export (or an empty folder) is replaced
    export_dataset(ds, tmp_path / "frames", "obj")
    export_dataset(ds, tmp_path / "frames", "ply", overwrite=True)
    assert sorted(p.suffix for p in (tmp_path / "frames").iterdir()) == [".ply"] * 3


def test_polygon_folders_say_they_were_triangulated(tmp_path: Path) -> None:
    for suffix, data in ((".obj", QUAD + b"f 1 2 3 4\n"),
                         (".ply", _ply("ascii", 4, 1, ASCII_BODY + b"4 0 1 2 3\n"))):
        seq = tmp_path / suffix[1:]
        seq.mkdir()
        for t in range(2):
            (seq / f"q_{t}{suffix}").write_bytes(data)
        raw = read_raw(seq, workers=1)
        assert raw.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
        assert raw.notes == ["fan-triangulated 1 polygons with more than 3 corners"]


def test_template_without_a_point_cache_is_refused_not_ignored(tmp_path: Path) -> None:
    v, f = grid(3)
    np.savez(tmp_path / "a.npz", vertices=v, faces=f)
    trimesh_obj(tmp_path / "t.obj", v[0], f)
    refused([tmp_path / "a.npz"], tmp_path / "ds", r"t\.obj: a template mesh gives the faces "
            r"of point caches", template=tmp_path / "t.obj")


def test_usd_uneven_time_samples_are_noted_and_errors_are_readable(tmp_path: Path) -> None:
    from pxr import Usd, UsdGeom

    v, f = grid(3)
    p = tmp_path / "gaps.usda"
    stage = Usd.Stage.CreateNew(str(p))
    mesh = UsdGeom.Mesh.Define(stage, "/m")
    mesh.CreateFaceVertexCountsAttr([3] * len(f))
    mesh.CreateFaceVertexIndicesAttr(f.ravel().tolist())
    pts = mesh.CreatePointsAttr()
    for t, time in enumerate((0.0, 1.0, 5.0)):
        pts.Set([tuple(map(float, x)) for x in v[t]], time)
    stage.GetRootLayer().Save()
    raw = read_raw(p)
    assert raw.notes == ["points time samples are not evenly spaced (step 1, then 4 after time "
                         "1): imported as consecutive frames"]
    p.write_text('#usda 1.0\ndef Mesh "m" { int[] x = [3] point3f[] p = [] }\n')
    with pytest.raises(InputError, match=r"gaps\.usda: unreadable USD file \(.*gaps\.usda:2:\d+: "
                       r"Expected \}"):
        read_raw(p)
