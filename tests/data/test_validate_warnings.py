"""Warnings: degenerate faces, unreferenced vertices, frames moving far beyond the sequence."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.formats import write_sequence
from dynsurf.data.importer import import_motions
from dynsurf.data.validate import motion_outliers
from tests.conftest import load_capture
from tests.data.io_fixtures import mesh, real, write_obj_folder
from tests.synthetic import synthetic_capture

Clip = Callable[..., tuple[np.ndarray, np.ndarray]]


@pytest.fixture(params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def clip(request: pytest.FixtureRequest) -> Clip:
    """Slices of the real captures (skipped without them) or of their synthetic stand-ins."""
    return real if request.param == "real" else mesh


@pytest.mark.slow
@pytest.mark.parametrize("name", ["samba", "pdance", "chickenCrossing"])
def test_real_captures_raise_no_motion_warning(shared_data: Path, name: str) -> None:
    v, _ = load_capture(name)
    assert motion_outliers(v) == ([], [])


@pytest.mark.parametrize("name", ["samba", "pdance", "chickenCrossing"])
def test_synthetic_stand_ins_raise_no_motion_warning(name: str) -> None:
    v, _ = synthetic_capture(name)
    assert motion_outliers(v) == ([], [])


@pytest.mark.slow
def test_scrambled_frame_is_named(clip: Clip, tmp_path: Path) -> None:
    v, f = clip("pdance", 20, start=60)
    rng = np.random.default_rng(0)
    v[12] = v[12][rng.permutation(v.shape[1])]
    write_obj_folder(tmp_path / "dance", v, f)
    seen: list[str] = []
    res = import_motions([tmp_path / "dance"], tmp_path / "ds", warn=seen.append, workers=1)
    motion = [w for w in res.warnings if "scrambled vertex order" in w]
    assert len(motion) == 1 and "frame 12 (mesh_12.obj)" in motion[0]
    assert motion[0].startswith("dance: ") and motion[0] in seen
    stored = json.loads((tmp_path / "ds" / "dataset.json").read_text())["warnings"]
    assert stored == res.warnings
    assert Dataset.open(tmp_path / "ds").info()["warnings"] == res.warnings


def test_partly_scrambled_frame_is_caught(clip: Clip) -> None:
    v, _ = clip("chickenCrossing", 40, start=100)
    rng = np.random.default_rng(1)
    idx = rng.choice(v.shape[1], v.shape[1] // 20, replace=False)  # 5% of the vertices
    v[20, idx] = v[20, rng.permutation(idx)]
    assert motion_outliers(v)[0] == [20]


def test_dropped_frames_show_as_a_jump(clip: Clip, tmp_path: Path) -> None:
    v, f = clip("pdance", 80)
    cut = np.concatenate([v[:40], v[50:]])  # 10 frames missing after frame 39
    assert motion_outliers(cut) == ([], [40])
    (p,) = write_sequence(tmp_path / "cut.npz", cut, f, "npz")
    res = import_motions([p], tmp_path / "ds")
    assert any("frame 39 -> frame 40" in w and "dropped frames" in w for w in res.warnings)


def test_degenerate_faces_and_unreferenced_vertices(clip: Clip, tmp_path: Path) -> None:
    v, f = clip("pdance", 4)
    extra = np.repeat(v[:, :1] + 1.0, 2, axis=1)  # two vertices used by no face
    v2 = np.concatenate([v, extra], axis=1)
    g = f.copy()
    g[5] = [g[5, 0], g[5, 0], g[5, 1]]
    (p,) = write_sequence(tmp_path / "w.npz", v2, g, "npz")
    res = import_motions([p], tmp_path / "ds")
    assert "w: 1 degenerate face(s) (repeated corner or zero area in frame 0), e.g. face 5" \
        in res.warnings
    assert any(w.startswith("w: 2 unreferenced vertex(es)") and f"vertex {v.shape[1]}" in w
               for w in res.warnings)


def test_clean_import_has_no_warnings(clip: Clip, tmp_path: Path) -> None:
    v, f = clip("samba", 20)
    (p,) = write_sequence(tmp_path / "s.npz", v, f, "npz")
    assert import_motions([p], tmp_path / "ds").warnings == []
