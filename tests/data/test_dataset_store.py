"""Dataset on disk: build/append/extend atomically, centring, import->export round trips."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.centre import centre, root_trajectory
from dynsurf.data.dataset import Dataset
from dynsurf.data.exporter import export_dataset
from dynsurf.data.formats import read_raw, read_sequence, template_path, write_sequence
from dynsurf.data.importer import import_motions, parse_root_vertices
from dynsurf.errors import FormatError, InputError
from tests.data.io_fixtures import leftovers, mesh, snapshot, write_obj_folder


def test_multi_sequence_import_one_progress_total(tmp_path: Path) -> None:
    v1, f = mesh("pdance", 12)
    v2, _ = mesh("pdance", 7, start=100)
    write_obj_folder(tmp_path / "walk", v1, f)
    (b,) = write_sequence(tmp_path / "spin.npz", v2, f, "npz", fps=25.0)
    totals: list[int] = []
    ticks: list[int] = []
    res = import_motions([tmp_path / "walk", b], tmp_path / "ds", on_total=totals.append,
                           progress=ticks.append, workers=1)
    assert totals == [19] and sum(ticks) == 19
    assert res.motions == [("walk", 12), ("spin", 7)]
    ds = Dataset.open(tmp_path / "ds")
    assert ds.motion_names == ["walk", "spin"]
    assert ds.frame_offsets() == {"walk": 0, "spin": 12}
    assert ds.fps == 30.0  # the first input (a folder) has none; default
    assert any("file says 25 fps, dataset is 30 fps" in w for w in ds.meta.warnings)
    seq = ds.motion("spin")
    assert isinstance(seq.vertices, np.memmap) and seq.vertices.dtype == np.float32
    np.testing.assert_allclose(seq.captured(), v2, atol=1e-6)
    np.testing.assert_array_equal(ds.faces, f)


def test_centring_removes_centroid_and_keeps_it_as_root(tmp_path: Path) -> None:
    v, f = mesh("chickenCrossing", 10, start=200)
    (p,) = write_sequence(tmp_path / "c.npz", v, f, "npz")
    import_motions([p], tmp_path / "ds")
    seq = Dataset.open(tmp_path / "ds").motion("c")
    np.testing.assert_allclose(np.asarray(seq.vertices, np.float64).mean(axis=1), 0, atol=1e-4)
    np.testing.assert_allclose(seq.root, v.astype(np.float64).mean(axis=1), rtol=1e-6)
    # captured = centred + root, within float32 rounding of the subtraction
    scale = np.abs(v).max()
    assert np.abs(seq.captured() - v).max() <= 2 * np.finfo(np.float32).eps * scale
    assert seq.meta.root == "centroid" and seq.meta.centred


def test_root_vertices_and_no_centre(tmp_path: Path) -> None:
    v, f = mesh("samba", 5)
    (p,) = write_sequence(tmp_path / "s.npz", v, f, "npz")
    idx = parse_root_vertices("3, 17,99")
    import_motions([p], tmp_path / "a", root_vertices=idx)
    seq = Dataset.open(tmp_path / "a").motion("s")
    np.testing.assert_allclose(seq.root, v[:, [3, 17, 99]].astype(np.float64).mean(1),
                               rtol=1e-6)
    assert seq.meta.root == "vertices" and seq.meta.extra["root_vertices"] == [3, 17, 99]
    (tmp_path / "idx.txt").write_text("3\n17\n99\n")
    assert parse_root_vertices(str(tmp_path / "idx.txt")).tolist() == [3, 17, 99]
    with pytest.raises(InputError,
                       match=f"index 99999 out of range: motion 's' has {v.shape[1]}"):
        import_motions([p], tmp_path / "b", root_vertices=np.array([1, 99999]))
    assert not (tmp_path / "b").exists()
    import_motions([p], tmp_path / "c", centre=False)
    seq = Dataset.open(tmp_path / "c").motion("s")
    np.testing.assert_array_equal(seq.vertices, v)
    assert not seq.root.any() and seq.meta.root == "none"


@pytest.mark.parametrize(
    "fmt", ["npz", "pc2", "mdd", pytest.param("usd", marks=pytest.mark.slow), "obj", "ply"])
def test_import_export_round_trip(tmp_path: Path, fmt: str) -> None:
    v, f = mesh("pdance", 6, start=20)
    (p,) = write_sequence(tmp_path / "in.npz", v, f, "npz")
    import_motions([p], tmp_path / "raw", centre=False, names=["dance"])
    paths = export_dataset(tmp_path / "raw", tmp_path / "out", fmt)
    back = paths[0].parent if fmt in ("obj", "ply") else paths[0]
    tpl = paths[1] if fmt in ("pc2", "mdd") else None
    v2, f2, _ = read_sequence(back, template=tpl)
    np.testing.assert_array_equal(v2, v)  # exact for every format, obj text included
    np.testing.assert_array_equal(f2, f)
    # centred dataset: export re-applies the root (within float32 rounding) or, --centred, not
    import_motions([p], tmp_path / "cen")
    ds = Dataset.open(tmp_path / "cen")
    export_dataset(ds, tmp_path / "c1", fmt)
    export_dataset(ds, tmp_path / "c2", fmt, centred=True)
    for out, want in (("c1", v), ("c2", np.asarray(ds.motion("in").vertices))):
        path = tmp_path / out if fmt in ("obj", "ply") else (tmp_path / out).with_suffix(
            "." + ("usd" if fmt == "usd" else fmt))
        got = read_sequence(path, template=template_path(path) if tpl else None)[0]
        np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)


@pytest.mark.slow
def test_export_several_sequences_and_refusals(tmp_path: Path) -> None:
    v, f = mesh("pdance", 4)
    a = write_sequence(tmp_path / "a.npz", v, f, "npz")[0]
    b = write_sequence(tmp_path / "b.npz", v[::-1].copy(), f, "npz")[0]
    import_motions([a, b], tmp_path / "ds")
    paths = export_dataset(tmp_path / "ds", tmp_path / "all", "pc2")
    assert sorted(p.name for p in paths) == ["a.pc2", "a.pc2.obj", "b.pc2", "b.pc2.obj"]
    assert all(p.is_file() for p in paths)
    with pytest.raises(InputError, match="all: already exists"):
        export_dataset(tmp_path / "ds", tmp_path / "all", "pc2")
    with pytest.raises(InputError, match="has no motion 'c'"):
        export_dataset(tmp_path / "ds", tmp_path / "x", "npz", motions=["c"])
    with pytest.raises(InputError, match="format npz writes .npz, not .usd"):
        export_dataset(tmp_path / "ds", tmp_path / "x.usd", "npz", motions=["a"])
    assert not (tmp_path / "x").exists() and leftovers(tmp_path) == []


def test_build_is_atomic_on_error_and_interrupt(tmp_path: Path) -> None:
    v, f = mesh("pdance", 3)
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)), Dataset.build(tmp_path / "ds", f, v.shape[1]) as ds:
            ds.append_motion("a", v)
            raise exc
        assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


def test_extend_commits_only_on_success(tmp_path: Path) -> None:
    v, f = mesh("pdance", 3)
    with Dataset.build(tmp_path / "ds", f, v.shape[1]) as ds:
        ds.append_motion("a", v)
    before = snapshot(tmp_path / "ds")
    with pytest.raises(RuntimeError), Dataset.extend(tmp_path / "ds") as ds:
        ds.append_motion("b", v)
        raise RuntimeError("interrupted")
    assert snapshot(tmp_path / "ds") == before and leftovers(tmp_path) == []
    with Dataset.extend(tmp_path / "ds") as ds:
        ds.append_motion("b", v[::-1])
    ds = Dataset.open(tmp_path / "ds")
    assert ds.motion_names == ["a", "b"]
    np.testing.assert_array_equal(ds.motion("a").vertices, v)
    np.testing.assert_array_equal(ds.motion("b").vertices, v[::-1])


def test_open_refuses_corrupt_datasets(tmp_path: Path) -> None:
    v, f = mesh("pdance", 3)
    with Dataset.build(tmp_path / "ds", f, v.shape[1]) as ds:
        ds.append_motion("a", v)
    meta = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps({**meta, "version": 99}))
    with pytest.raises(FormatError, match="version 99 is not supported"):
        Dataset.open(tmp_path / "ds")
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps(meta))
    np.save(tmp_path / "ds" / "faces.npy", f[::-1])
    with pytest.raises(FormatError, match="faces do not match the topology hash"):
        Dataset.open(tmp_path / "ds")
    with pytest.raises(FormatError, match="no dataset.json"):
        Dataset.open(tmp_path)


def test_centre_helpers_agree() -> None:
    v, _ = mesh("samba", 4)
    c, r = centre(v)
    np.testing.assert_array_equal(r, root_trajectory(v))
    np.testing.assert_allclose(c + r[:, None], v, atol=1e-6)


@pytest.mark.slow
def test_usd_metadata_becomes_dataset_defaults(tmp_path: Path) -> None:
    v, f = mesh("pdance", 4)
    (p,) = write_sequence(tmp_path / "m.usda", v, f, "usd", fps=48.0, up_axis="z", units="cm")
    import_motions([p], tmp_path / "ds")
    ds = Dataset.open(tmp_path / "ds")
    assert (ds.fps, ds.meta.up_axis, ds.meta.units) == (48.0, "z", "cm")
    assert read_raw(p).frame_names[:2] == ["t0", "t1"]
