"""Bad input is refused with a message naming the culprit, and nothing is left behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.formats import write_sequence
from dynsurf.data.importer import import_motions
from dynsurf.errors import InputError, TopologyMismatchError
from tests.data.io_fixtures import leftovers, mesh, snapshot, write_obj_folder


def refused(tmp_path: Path, inputs: list[Path], match: str, *, err=InputError, **kw) -> None:
    """Import must raise `err` matching `match`, leaving no dataset and no temp files."""
    out = tmp_path / "DATASET"
    with pytest.raises(err, match=match):
        import_motions(inputs, out, workers=kw.pop("workers", 1), **kw)
    assert not out.exists()
    assert leftovers(tmp_path) == []


def test_frame_with_other_vertex_count(tmp_path: Path) -> None:
    v, f = mesh("pdance", 8)
    paths = write_obj_folder(tmp_path / "seq", v, f)
    paths[5].write_bytes(paths[5].read_bytes().replace(b"v ", b"# v ", 1))  # drops a vertex
    refused(tmp_path, [tmp_path / "seq"], rf"mesh_5\.obj, frame 5: has {v.shape[1] - 1} vertices, "
            rf"the first frame \(mesh_0\.obj\) has {v.shape[1]}", err=TopologyMismatchError)


@pytest.mark.slow
def test_frame_with_other_connectivity_found_by_the_pool(tmp_path: Path) -> None:
    v, f = mesh("chickenCrossing", 60)
    write_obj_folder(tmp_path / "seq", v, f)
    g = f.copy()
    g[[10, 11]] = g[[11, 10]]  # same vertices, two triangles swapped
    write_obj_folder(tmp_path / "bad", v[:1], g)
    (tmp_path / "bad" / "mesh_0.obj").replace(tmp_path / "seq" / "mesh_47.obj")
    refused(tmp_path, [tmp_path / "seq"], r"mesh_47\.obj, frame 47: face connectivity differs "
            r"from the first frame \(mesh_0\.obj\); first differing triangle #10",
            err=TopologyMismatchError, workers=2)


def test_nan_coordinates_name_file_and_frame(tmp_path: Path) -> None:
    v, f = mesh("samba", 6)
    v[4, 123, 1] = np.nan
    (p,) = write_sequence(tmp_path / "nan.npz", v, f, "npz")
    refused(tmp_path, [p], r"nan\.npz, frame 4: vertex 123 has a NaN/Inf coordinate")
    paths = write_obj_folder(tmp_path / "seq", v, f)
    refused(tmp_path, [tmp_path / "seq"], rf"{paths[4].name}, frame 4: vertex 123 has a NaN/Inf")


@pytest.mark.slow
def test_inf_in_point_cache(tmp_path: Path) -> None:
    v, f = mesh("pdance", 5)
    v[2, 0, 0] = np.inf
    p, tpl = write_sequence(tmp_path / "c.pc2", v, f, "pc2")
    refused(tmp_path, [p], r"c\.pc2, frame 2: vertex 0 has a NaN/Inf", template=tpl)


def test_face_index_out_of_range(tmp_path: Path) -> None:
    v, f = mesh("pdance", 4)
    g = f.copy()
    g[7, 2] = v.shape[1]
    (p,) = write_sequence(tmp_path / "oob.npz", v, g, "npz")
    refused(tmp_path, [p], rf"oob\.npz: face 7 references vertex {v.shape[1]} \(0-based\), but the "
            rf"mesh has {v.shape[1]} vertices")
    g = f.copy()
    g[3, 0] = -1  # written 1-based as "f 0 ...": OBJ has no vertex 0
    write_obj_folder(tmp_path / "seq", v, g)
    line = v.shape[1] + 5  # a header line, the vertex lines, then faces 0..3
    refused(tmp_path, [tmp_path / "seq"], rf"mesh_0\.obj: line {line}: face corner index 0 \(OBJ "
            r"indices start at 1\): 'f 0 ")


def test_empty_and_unreadable_files(tmp_path: Path) -> None:
    v, f = mesh("pdance", 4)
    write_obj_folder(tmp_path / "seq", v, f)
    (tmp_path / "seq" / "mesh_2.obj").write_bytes(b"")
    refused(tmp_path, [tmp_path / "seq"], r"mesh_2\.obj, frame 2: empty file")
    (tmp_path / "empty.npz").write_bytes(b"")
    refused(tmp_path, [tmp_path / "empty.npz"], r"empty\.npz: empty file")
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 this is not a zip")
    refused(tmp_path, [tmp_path / "junk.npz"], r"junk\.npz: unreadable \.npz")
    (tmp_path / "plyseq").mkdir()
    write_sequence(tmp_path / "plyseq", v, f, "ply", overwrite=True)
    bad = sorted((tmp_path / "plyseq").iterdir())[1]
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nend_header\n")
    refused(tmp_path, [tmp_path / "plyseq"],
            rf"{bad.name}, frame 1: PLY vertex element lacks x y z \(has none\)")
    (tmp_path / "c.xyz").write_text("1 2 3\n")
    refused(tmp_path, [tmp_path / "c.xyz"], r"c\.xyz: unknown input format")


def test_fewer_than_two_frames(tmp_path: Path) -> None:
    v, f = mesh("samba", 1)
    write_obj_folder(tmp_path / "one", v, f)
    refused(tmp_path, [tmp_path / "one"], r"one: has 1 frame; a motion needs at least 2")
    (p,) = write_sequence(tmp_path / "one.npz", v, f, "npz")
    refused(tmp_path, [p], r"one\.npz: has 1 frame")
    refused(tmp_path, [tmp_path / "one" / "mesh_0.obj"], r"mesh_0\.obj: has 1 frame; .*pass the "
            "folder")


def test_template_that_does_not_match_the_cache(tmp_path: Path) -> None:
    v, f = mesh("pdance", 4)
    (p,) = write_sequence(tmp_path / "c.mdd", v, f, "mdd", template=False)
    ov, of = mesh("samba", 1)
    (tpl,) = write_sequence(tmp_path / "tpl", ov, of, "obj")
    refused(tmp_path, [p], rf"c\.mdd: template .*tpl_0000\.obj has {ov.shape[1]} vertices, the "
            rf"point cache has {v.shape[1]} points", err=TopologyMismatchError, template=tpl)


def test_inputs_of_different_topology(tmp_path: Path) -> None:
    first, second = mesh("pdance", 4), mesh("chickenCrossing", 4)
    a = write_sequence(tmp_path / "a.npz", *first, "npz")[0]
    b = write_sequence(tmp_path / "b.npz", *second, "npz")[0]
    refused(tmp_path, [a, b], rf"b\.npz: has {second[0].shape[1]} vertices, the first input "
            rf"\(.*a\.npz\) has {first[0].shape[1]}", err=TopologyMismatchError)
    v, f = mesh("pdance", 4)
    g = f.copy()
    g[0] = g[0, ::-1]  # same vertex count, one flipped triangle
    c = write_sequence(tmp_path / "c.npz", v, g, "npz")[0]
    refused(tmp_path, [a, c], r"c\.npz: face connectivity differs from the first input",
            err=TopologyMismatchError)


def test_append_refused_leaves_dataset_byte_identical(tmp_path: Path) -> None:
    v, f = mesh("pdance", 6)
    a = write_sequence(tmp_path / "a.npz", v, f, "npz")[0]
    out = tmp_path / "DATASET"
    import_motions([a], out)
    before = snapshot(out)
    ov = mesh("samba", 4)
    other = write_sequence(tmp_path / "o.npz", *ov, "npz")[0]
    good = write_sequence(tmp_path / "good.npz", mesh("pdance", 5, start=50)[0], f, "npz")[0]
    nan_v = v.copy()
    nan_v[3, 5, 0] = np.nan
    bad = write_sequence(tmp_path / "bad.npz", nan_v, f, "npz")[0]
    with pytest.raises(TopologyMismatchError, match=rf"o\.npz: has {ov[0].shape[1]} vertices, "
                       rf"dataset {out} has {v.shape[1]}"):
        import_motions([other], out, append=True)
    # the first input is fine and gets appended in the working copy; the second is refused
    with pytest.raises(InputError, match=r"bad\.npz, frame 3: vertex 5 has a NaN"):
        import_motions([good, bad], out, append=True)
    with pytest.raises(InputError, match="fps 60.0 conflicts"):
        import_motions([good], out, append=True, fps=60.0)
    with pytest.raises(InputError, match="already has a motion named 'a'"):
        import_motions([a], out, append=True)
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []
    assert Dataset.open(out).motion_names == ["a"]


def test_existing_dataset_needs_overwrite_or_append(tmp_path: Path) -> None:
    v, f = mesh("pdance", 3)
    a = write_sequence(tmp_path / "a.npz", v, f, "npz")[0]
    out = tmp_path / "DATASET"
    import_motions([a], out)
    before = snapshot(out)
    with pytest.raises(InputError, match="already exists"):
        import_motions([a], out)
    assert snapshot(out) == before
    with pytest.raises(InputError, match="no dataset at .*nope to append to"):
        import_motions([a], tmp_path / "nope", append=True)
    assert not (tmp_path / "nope").exists()
