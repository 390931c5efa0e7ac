"""`dynsurf sample` on the command line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.data.dataset import Dataset


def test_sample_verb_writes_a_dataset_and_refuses_to_clobber(tmp_path) -> None:
    out = tmp_path / "s"
    r = CliRunner().invoke(app, ["sample", str(out), "--clips", "run", "--resolution", "low",
                                 "--fps", "24"])
    assert r.exit_code == 0, r.output
    ds = Dataset.open(out)
    assert ds.motion_names == ["run"] and ds.fps == 24
    assert ds.motion("run").vertices.shape == (19, 1229, 3)  # 0.8 s cycle at 24 fps
    before = np.asarray(ds.motion("run").vertices).copy()
    r = CliRunner().invoke(app, ["sample", str(out), "--clips", "walk", "--resolution", "low"])
    assert r.exit_code != 0 and "already exists" in str(r.exception)
    assert np.array_equal(Dataset.open(out).motion("run").vertices, before)


@pytest.mark.slow
def test_unknown_clip_fails_cleanly_with_the_valid_names(tmp_path) -> None:
    out = tmp_path / "s"
    p = subprocess.run(
        [sys.executable, "-c", "from dynsurf.cli import main; main()", "sample", str(out),
         "--clips", "walk,moonwalk"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 2
    assert "moonwalk" in p.stderr and "dance_a" in p.stderr and "Traceback" not in p.stderr
    assert not out.exists()


def test_default_resolution_is_the_full_anny_mesh(tmp_path) -> None:
    out = tmp_path / "full"
    r = CliRunner().invoke(app, ["sample", str(out), "--clips", "run"])
    assert r.exit_code == 0, r.output
    ds = Dataset.open(out)
    assert ds.num_vertices == 13718 and ds.faces.shape == (27420, 3)
    world = ds.motion("run").captured()
    assert world[..., 1].min() > -0.02  # on, not in, the floor
    assert 1.5 < float(np.ptp(world[0, :, 1])) < 2.0  # a running adult's height span
