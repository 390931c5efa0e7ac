"""`dynsurf import` / `dynsurf export` end to end through the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.data.dataset import Dataset
from dynsurf.data.formats import read_sequence, write_sequence
from dynsurf.data.importer import import_motions
from dynsurf.errors import TopologyMismatchError
from tests.data.io_fixtures import leftovers, mesh, snapshot, write_obj_folder

runner = CliRunner()


@pytest.mark.slow
def test_import_append_export_cli(tmp_path: Path) -> None:
    v, f = mesh("samba", 10, start=30)
    write_obj_folder(tmp_path / "frames", v, f)
    (cache, tpl) = write_sequence(tmp_path / "take2.pc2", v[::-1].copy(), f, "pc2")
    ds = tmp_path / "ds"
    r = runner.invoke(app, ["import", str(tmp_path / "frames"), "-o", str(ds), "--name",
                            "samba", "--fps", "50", "--units", "m", "--up-axis", "y",
                            "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "1 motion(s), 10 frames" in r.output
    r = runner.invoke(app, ["import", str(cache), "-o", str(ds), "--append", "--template",
                            str(tpl), "--no-centre"])
    assert r.exit_code == 0, r.output
    d = Dataset.open(ds)
    assert d.motion_names == ["samba", "take2"] and d.fps == 50.0
    assert d.motion("take2").meta.root == "none"
    r = runner.invoke(app, ["export", str(ds), "-o", str(tmp_path / "out.usda"), "--format",
                            "usd", "--sequence", "take2"])
    assert r.exit_code == 0, r.output
    v2, f2, _ = read_sequence(tmp_path / "out.usda")
    np.testing.assert_array_equal(v2, v[::-1])
    np.testing.assert_array_equal(f2, f)
    r = runner.invoke(app, ["export", str(ds), "-o", str(tmp_path / "objs"), "-f", "obj",
                            "--centred"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "objs").iterdir()) == ["samba", "take2"]
    got = read_sequence(tmp_path / "objs" / "samba")[0]
    np.testing.assert_array_equal(got, d.motion("samba").vertices)


def test_cli_refusal_names_the_frame_and_writes_nothing(tmp_path: Path) -> None:
    v, f = mesh("pdance", 6)
    paths = write_obj_folder(tmp_path / "frames", v, f)
    w = mesh("chickenCrossing", 1)
    write_obj_folder(tmp_path / "x", *w)
    (tmp_path / "x" / "mesh_0.obj").replace(paths[3])
    r = runner.invoke(app, ["import", str(tmp_path / "frames"), "-o", str(tmp_path / "ds")])
    assert isinstance(r.exception, TopologyMismatchError)
    assert f"mesh_3.obj, frame 3: has {w[0].shape[1]} vertices" in str(r.exception)
    assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


@pytest.mark.slow
def test_installed_entry_point_exit_code_and_message(tmp_path: Path) -> None:
    v, f = mesh("pdance", 3)
    (a,) = write_sequence(tmp_path / "a.npz", v, f, "npz")
    import_motions([a], tmp_path / "ds")
    before = snapshot(tmp_path / "ds")
    other = mesh("samba", 3)
    (b,) = write_sequence(tmp_path / "b.npz", *other, "npz")
    bad = subprocess.run([sys.executable, "-m", "dynsurf.cli", "import", str(b), "-o",
                          str(tmp_path / "ds"), "--append"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2
    assert "error:" in bad.stderr and f"b.npz: has {other[0].shape[1]} vertices" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert snapshot(tmp_path / "ds") == before


@pytest.mark.slow
def test_export_names_the_file_it_wrote_when_it_added_the_suffix(tmp_path: Path) -> None:
    from tests._artifacts import build_artifacts

    art = build_artifacts(tmp_path / "art")
    r = runner.invoke(app, ["export", str(art.dataset), "-o", str(tmp_path / "walk"),
                            "--format", "pc2", "--sequence", "walk"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "walk.pc2").is_file() and not (tmp_path / "walk").exists()
    assert f"to {tmp_path / 'walk.pc2'} " in r.output.replace("\n", "")


@pytest.mark.slow
def test_import_names_a_sequence_from_a_unicode_or_long_file_name(tmp_path: Path) -> None:
    """`wälk data.npz` became sequence 'wälk_data', which the name check refuses, so the
    import failed unless --name was given; a 250-character stem failed the same way."""
    from tests._artifacts import build_artifacts

    art = build_artifacts(tmp_path / "art")
    long = "x" * 250
    for stem in ("wälk data", "跑步", long):
        src = tmp_path / f"{stem}.npz"
        src.write_bytes(art.capture.read_bytes())
        out = tmp_path / f"ds_{len(stem)}"
        r = runner.invoke(app, ["import", str(src), "-o", str(out)])
        assert r.exit_code == 0, r.output
        (name,) = Dataset.open(out).motion_names
        assert name == {"wälk data": "walk_data", "跑步": "motion"}.get(stem, long[:200])
