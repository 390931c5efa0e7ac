"""The tiled build's work directory is untrusted shared scratch space (issue 16): a stored
task is reused only when it proves it was computed from this input's content with these
parameters, and the build never reads, follows or removes what is not its own."""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dynsurf.errors import OutputError
from dynsurf.graph.build import GraphInput, GraphParams, build_graph, open_input
from tests.graph.test_tiled_build import assert_same_graph

PARAMS = GraphParams(tile=64, vertices=50)  # the sample: 6 maxima + 6 tiles tasks


def _stop(stage: str, last: bool) -> Callable[[str, int, int], None]:
    """A progress callback that interrupts the build at `stage`'s first report, or (`last`)
    once its last task is done -- every task is then stored and the work area kept."""

    def progress(s: str, done: int, total: int) -> None:
        if s == stage and (done == total if last else True):
            raise KeyboardInterrupt

    return progress


def _interrupted(src: GraphInput, work: Path, stage: str = "tiles",
                 last: bool = True) -> Path:
    """Run a build of `src` in `work` until `_stop` and return its (new) work area."""
    before = set(work.glob("dynsurf-graph-*"))
    with pytest.raises(KeyboardInterrupt):
        build_graph(src, PARAMS, _stop(stage, last), work_dir=work)
    (area,) = set(work.glob("dynsurf-graph-*")) - before
    return area


def _backwards(src: GraphInput) -> GraphInput:
    """Another input of the same frame counts, vertices and fps: every motion backwards."""
    return dataclasses.replace(src, content_hash="0" * 16,
                               read=lambda m: np.ascontiguousarray(src.read(m)[::-1]))


@pytest.mark.slow
def test_another_inputs_tasks_and_features_are_never_reused(low_res_sample, tmp_path):
    """Every task file and the features of a build of another input with the same frame
    count and tiling, found under this input's work area (a shared scratch folder, a copied
    or stale area): none is reused -- their keys name other features -- and the graph is
    this input's (it used to reuse all 12 and give other costs and tables)."""
    src = open_input(low_res_sample)
    work = tmp_path / "work"
    work.mkdir()
    other = _interrupted(_backwards(src), work)
    assert len(list(other.glob("*.npz"))) == 12
    area = _interrupted(src, work, "similarity", last=False)  # this input's area, features
    for f in other.iterdir():
        shutil.copyfile(f, area / f.name)
    result = build_graph(src, PARAMS, work_dir=work)
    assert result.stats["tiling"]["reused"] == 0
    assert_same_graph(result, build_graph(src, GraphParams(tile=0, vertices=50)))
    # its own files gone, the other input's area untouched
    assert not area.exists() and len(list(other.glob("*.npz"))) == 12
    # and a rerun of the other input still resumes from its own tasks
    resumed = build_graph(_backwards(src), PARAMS, work_dir=work)
    assert resumed.stats["tiling"]["reused"] == 12
    assert list(work.iterdir()) == []


@pytest.mark.slow
def test_links_foreign_and_pickled_files_are_never_read_nor_removed(low_res_sample, tmp_path):
    """In this input's own work area: valid task files of this very build reached through a
    symbolic link or a hard link (the other name may be anyone's), a task file holding a
    pickled array, a features file of another shape and dtype, a file of someone else's
    name. The links are not read (those tasks are computed again) nor removed, nothing
    they point to changes, the foreign file stays; the rest resumes and is cleaned up."""
    src = open_input(low_res_sample)
    work = tmp_path / "work"
    work.mkdir()
    area = _interrupted(src, work)
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("tiles-000000.npz", "maxima-000000.npz"):
        shutil.move(area / name, outside / name)
        (area / name).symlink_to(outside / name)
    shutil.copyfile(area / "maxima-000001.npz", outside / "hard.npz")
    (area / "maxima-000001.npz").unlink()
    os.link(outside / "hard.npz", area / "maxima-000001.npz")
    with (area / "tiles-000001.npz").open("wb") as fh:
        np.savez(fh, key=np.zeros(3, np.uint8), record=np.zeros(1, np.uint8),
                 x=np.array([{"a": 1}], dtype=object))
    (area / "features.npy").unlink()
    np.save(area / "features.npy", np.zeros((3, 4), np.float64))
    (area / "notes.txt").write_text("someone else's")
    kept = {p.name: p.read_bytes() for p in outside.iterdir()}

    result = build_graph(src, PARAMS, work_dir=work)
    assert result.stats["tiling"]["reused"] == 12 - 4
    assert_same_graph(result, build_graph(src, GraphParams(tile=0, vertices=50)))
    assert {p.name: p.read_bytes() for p in outside.iterdir()} == kept
    assert sorted(p.name for p in area.iterdir()) == [
        "maxima-000000.npz", "maxima-000001.npz", "notes.txt", "tiles-000000.npz"]
    assert (area / "tiles-000000.npz").is_symlink() and (area / "maxima-000000.npz").is_symlink()
    assert (area / "maxima-000001.npz").stat().st_nlink == 2


def test_a_linked_work_area_or_features_file_is_refused(low_res_sample, tmp_path):
    """The work area is never followed elsewhere: a symbolic link in its place, or in place
    of its features file, is one OutputError naming it, and nothing where it points is read,
    written or removed."""
    src = open_input(low_res_sample)
    work = tmp_path / "work"
    work.mkdir()
    area = _interrupted(src, work, "similarity", last=False)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "features.npy").write_bytes(b"precious")
    shutil.rmtree(area)
    area.symlink_to(elsewhere)
    with pytest.raises(OutputError, match="not a work folder"):
        build_graph(src, PARAMS, work_dir=work)
    assert [p.name for p in elsewhere.iterdir()] == ["features.npy"]
    area.unlink()
    area.mkdir()
    (area / "features.npy").symlink_to(elsewhere / "features.npy")
    with pytest.raises(OutputError, match="features.npy"):
        build_graph(src, PARAMS, work_dir=work)
    assert (elsewhere / "features.npy").read_bytes() == b"precious"
    assert (area / "features.npy").is_symlink()
