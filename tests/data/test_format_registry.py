"""The format registry (`dynsurf.data.formats.FORMATS`): every dispatch (input detection,
frame probing, reading, writing, the export checks, the CLI help lists) comes from the
formats' declarations, so a format added as one module plus one line works everywhere."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.data import formats
from dynsurf.data.axes import to_y_up, up_index
from dynsurf.data.formats.base import Format, RawSequence, ReadOptions, WriteOptions
from dynsurf.data.importer import import_motions
from dynsurf.errors import InputError, InvalidValueError
from dynsurf.synth.root_motion import ground_basis
from dynsurf.view.viewer_scene import Ground
from tests.data.synthetic import grid

runner = CliRunner()


def test_declared_formats() -> None:
    assert formats.names("write") == ["obj", "ply", "npz", "pc2", "mdd", "usd"]
    assert formats.names("read") == ["mesh_folder", "obj", "ply", "npz", "pc2", "mdd", "usd"]
    assert len(set(formats.names())) == len(formats.FORMATS)  # names are unique
    for f in formats.FORMATS:
        assert all(s == s.lower() and s.startswith(".") for s in f.suffixes), f.name
        assert f.probe is not None or f.read is None, f.name
    assert [f.name for f in formats.FORMATS if f.needs_template] == ["pc2", "mdd"]
    assert formats.get_format("USD").suffixes == (".usd", ".usda", ".usdc")
    with pytest.raises(InputError, match=r"unknown export format 'mesh_folder' \(one of: obj, "
                       r"ply, npz, pc2, mdd, usd\)"):
        formats.get_format("mesh_folder", "write")


@pytest.mark.slow
def test_cli_help_lists_come_from_the_registry() -> None:
    exp = runner.invoke(app, ["export", "--help"], env={"COLUMNS": "400"})
    imp = runner.invoke(app, ["import", "--help"], env={"COLUMNS": "400"})
    assert exp.exit_code == 0 and imp.exit_code == 0
    assert "Dataset: obj, ply, npz, pc2, mdd or usd (required)" in " ".join(exp.stdout.split())
    assert formats.input_help() in " ".join(imp.stdout.split())
    for f in formats.FORMATS:
        assert f.label in formats.input_help()


# ---------------------------------------------------------------- a format added by declaration
# "xyz text": one `v x y z` line per vertex, frames separated by `frame` lines; faces from a
# template mesh, like a point cache. Written here only to show the registry needs nothing else.

def _read_xyz(path: Path, opts: ReadOptions) -> RawSequence:
    frames: list[list[list[float]]] = []
    for line in path.read_text().splitlines():
        if line == "frame":
            frames.append([])
        elif line.startswith("v "):
            frames[-1].append([float(x) for x in line.split()[1:]])
    if opts.template is None:
        raise InputError("needs --template", path=path)
    tpl = formats.read_raw(opts.template)
    opts.progress(len(frames))
    return RawSequence(np.asarray(frames, np.float32), tpl.faces, path,
                       [f"f{i}" for i in range(len(frames))])


def _write_xyz(path: Path, v: np.ndarray, f: np.ndarray, opts: WriteOptions) -> None:
    lines = []
    for frame in v:
        lines.append("frame")
        lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in frame.astype(np.float64).tolist()]
    path.write_text("\n".join(lines) + "\n")


def _probe_xyz(path: Path) -> int:
    return path.read_text().count("frame\n")


XYZ = Format("xyz", (".xyz",), ".xyz (with --template)", read=_read_xyz, probe=_probe_xyz,
             write=_write_xyz, needs_template=True)


def test_a_new_format_is_one_declaration(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    v, f = grid(frames=3)
    bad = tmp_path / "seq.xyz"
    bad.write_text("")
    with pytest.raises(InputError, match="unknown input format"):  # not registered yet
        formats.detect_format(bad)
    monkeypatch.setattr(formats, "FORMATS", (*formats.FORMATS, XYZ))

    assert "xyz" in formats.names("write") and formats.input_help().endswith(
        "or .xyz (with --template)")
    written = formats.write_sequence(tmp_path / "walk.xyz", v, f)  # format from the suffix
    assert written == [tmp_path / "walk.xyz", tmp_path / "walk.xyz.obj"]  # + its template
    assert formats.detect_format(written[0]) == "xyz"
    assert formats.probe_frames(written[0]) == 3
    got, faces, _ = formats.read_sequence(written[0], template=written[1])
    np.testing.assert_array_equal(got, v)
    np.testing.assert_array_equal(faces, f)
    with pytest.raises(InputError, match="exists"):  # the registry's atomic target checks
        formats.write_sequence(tmp_path / "walk.xyz", v, f, "xyz")
    # the importer's template rule reads the declaration too
    res = import_motions([written[0]], tmp_path / "ds", template=written[1])
    assert res.motions == [("walk", 3)]
    with pytest.raises(InputError, match=r"point caches \(\.pc2, \.mdd, \.xyz\)"):
        import_motions([tmp_path / "walk.xyz.obj"], tmp_path / "ds2", template=written[1])


# ---------------------------------------------------------------- one up-axis parser

@pytest.mark.parametrize("call", [up_index, to_y_up, ground_basis,
                                  lambda a: Ground.from_vertices(np.zeros((3, 3)), a)])
def test_every_up_axis_consumer_refuses_alike(call: Callable[[str], object]) -> None:
    with pytest.raises(InvalidValueError, match="up axis must be x, y or z, got 'w'"):
        call("w")
    call("Z")  # case and a leading "+" are ignored everywhere, as the viewer always did
    call("+y")


def test_up_axis_index_and_rotation_agree() -> None:
    for axis in "xyz":
        up = np.zeros(3)
        up[up_index(axis)] = 1.0
        np.testing.assert_allclose(to_y_up(axis) @ up, [0.0, 1.0, 0.0])
        h1, h2, u = ground_basis(axis)
        np.testing.assert_allclose(u, up)
        np.testing.assert_allclose(np.cross(h1, h2), up)
