"""The tiled graph build (issue 12): the same graph as the in-memory build, edge for edge and
bit for bit, with memory bounded by the tile instead of F^2, and no work files left behind."""

from __future__ import annotations

import multiprocessing
import tempfile
import tracemalloc
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from dynsurf.cluster import TaskProgress
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError, OutputError
from dynsurf.graph.build import BuildResult, GraphInput, GraphParams, build_graph, open_input
from dynsurf.graph.report import similarity_png
from dynsurf.graph.similarity import EAGER_TILE
from dynsurf.graph.tiled import auto_tile, task_memory
from tests.conftest import load_capture

pytestmark = pytest.mark.slow

T = TypeVar("T")
R = TypeVar("R")
FIELDS = ("src", "dst", "kind", "c_l", "b_u", "b_v", "warp_offsets", "warp_u", "warp_v")


def assert_same_graph(tiled: BuildResult, memory: BuildResult) -> None:
    """Identical edges (before and after pruning) and tables, costs to rtol 1e-6 (they are
    in fact bitwise equal), the same candidates and the same thumbnail of S."""
    assert tiled.stats["tiling"]["mode"] == "tiled" and memory.stats["tiling"]["mode"] == "memory"
    for a, b in ((tiled.graph.edges, memory.graph.edges), (tiled.unpruned, memory.unpruned)):
        assert len(a) == len(b)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-6, atol=0)
        np.testing.assert_allclose(a.c_d, b.c_d, rtol=1e-6, atol=0)
    np.testing.assert_array_equal(tiled.graph.next_edge_table, memory.graph.next_edge_table)
    np.testing.assert_array_equal(tiled.graph.default_next, memory.graph.default_next)
    np.testing.assert_allclose(tiled.graph.dist_to_motion, memory.graph.dist_to_motion,
                               rtol=1e-6)
    assert tiled.stats["candidates"] == memory.stats["candidates"]
    assert tiled.stats["clips"] == memory.stats["clips"]
    assert tiled.stats["alpha"] == memory.stats["alpha"]
    assert tiled.stats["similarity"]["raw_max"] == memory.stats["similarity"]["raw_max"]
    np.testing.assert_array_equal(tiled.similarity, memory.similarity)


CASES = {
    "default": {},
    "radius_and_stride": {"radius": 3, "row_stride": 5},
    "no_row_stride": {"row_stride": 0},
}


@pytest.mark.parametrize("case", list(CASES))
def test_tiled_sample_is_the_in_memory_graph(low_res_sample, case):
    """Tiles of 2 blocks (64 frames) on the 163-frame sample: 9 tiles (6 tasks: a tile and
    its mirror) whose halos cross the motion boundaries and the matrix border, and the
    row-stride rows fall in every tile."""
    src = open_input(low_res_sample)
    kw = {"vertices": 200, **CASES[case]}
    memory = build_graph(src, GraphParams(tile=0, **kw))
    tiled = build_graph(src, GraphParams(tile=2 * EAGER_TILE, **kw))
    tiling = tiled.stats["tiling"]
    assert tiling["tile"] == 2 * EAGER_TILE and tiling["tasks"] == {"maxima": 6, "tiles": 6}
    assert_same_graph(tiled, memory)
    # the task records: both passes, the keys the cost model reads, every pair covered once
    # (by a tile or its mirror)
    recs = tiled.tasks
    assert {r["pass"] for r in recs} == {"maxima", "tiles"}
    assert all(set(r) == {"pass", "rows", "cols", "pairs", "candidates", "seconds",
                          "rss_peak"} for r in recs)
    F = sum(src.frames)
    covered = np.zeros((F, F), int)
    for r in recs:
        if r["pass"] == "tiles":
            covered[slice(*r["rows"]), slice(*r["cols"])] += 1
            if r["rows"] != r["cols"]:
                covered[slice(*r["cols"]), slice(*r["rows"])] += 1
    assert (covered == 1).all()
    assert sum(r["candidates"] for r in recs) >= tiled.stats["candidates"]["evaluated"]


def test_tiled_real_capture_is_the_in_memory_graph(tmp_path, shared_data):
    """Samba's 175 frames in three motions (200 of its vertices), tiles of one block: 36
    tiles in 21 tasks."""
    v, f = load_capture("samba")
    path = tmp_path / "ds"
    with Dataset.build(path, f, v.shape[1], fps=30.0) as ds:
        for name, (a, b) in {"a": (0, 60), "b": (60, 120), "c": (120, 175)}.items():
            ds.append_motion(name, v[a:b] - v[a:b].mean(1, keepdims=True))
    src = open_input(path)
    params = {"vertices": 200, "blend_min": 0.2, "blend_max": 0.8}
    memory = build_graph(src, GraphParams(tile=0, **params))
    tiled = build_graph(src, GraphParams(tile=1, **params))  # rounded up to one block
    assert tiled.stats["tiling"]["tile"] == EAGER_TILE
    assert tiled.stats["tiling"]["tasks"]["tiles"] == 21
    assert_same_graph(tiled, memory)


class ProcessRunner:
    """A `TaskRunner` whose tasks run in spawned processes, finishing in any order: items
    and results are pickled both ways, as on a cluster."""

    def __init__(self, pool: ProcessPoolExecutor, workers: int) -> None:
        self.pool, self.workers = pool, workers

    def share(self, value: T) -> T:
        return value

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T], *, label: str,
                      progress: TaskProgress | None = None) -> Iterator[tuple[int, R]]:
        futures = {self.pool.submit(fn, item): i for i, item in enumerate(items)}
        for done, f in enumerate(as_completed(futures), 1):
            if progress is not None:
                progress(done, len(items))
            yield futures[f], f.result()


def test_tiled_tasks_in_other_processes_give_the_same_graph(low_res_sample, tmp_path):
    src = open_input(low_res_sample)
    params = {"vertices": 100}
    memory = build_graph(src, GraphParams(tile=0, **params))
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        tiled = build_graph(src, GraphParams(tile=32, **params),
                            runner=ProcessRunner(pool, 2), work_dir=tmp_path / "work")
    assert tiled.stats["tiling"]["tasks"] == {"maxima": 21, "tiles": 21}
    assert_same_graph(tiled, memory)
    assert list((tmp_path / "work").iterdir()) == []


def _synthetic(frames: int, clips: int, vertices: int = 6, fps: float = 10.0) -> GraphInput:
    """`clips` motions of `frames` frames each: a few vertices on smooth, clip-specific
    Lissajous paths (the graph input as `open_input` gives it, built in memory)."""
    rng = np.random.default_rng(1)
    motions = {}
    t = np.arange(frames, dtype=np.float64)[:, None]
    for c in range(clips):
        freq = rng.uniform(0.05, 0.3, (1, vertices, 3))
        phase = rng.uniform(0, 2 * np.pi, (1, vertices, 3))
        motions[f"m{c}"] = np.sin(freq * t[:, :, None] + phase).astype(np.float32)
    names = list(motions)
    return GraphInput("dataset", Path("synthetic"), "synthetic", names, [frames] * clips, fps,
                      vertices, "t" * 16, "c" * 16, motions.__getitem__)


def _peak_before_pruning(src: GraphInput, params: GraphParams) -> tuple[int, BuildResult]:
    """tracemalloc's peak (numpy's arrays included) over the build up to the start of its
    pruning stage, whose Dijkstra rows (256 x F) are no similarity array."""
    peak: list[int] = []

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "pruning" and not peak:
            peak.append(tracemalloc.get_traced_memory()[1])

    tracemalloc.start()
    try:
        r = build_graph(src, params, progress)
    finally:
        tracemalloc.stop()
    return peak[0], r


def test_a_tiled_build_holds_no_f_by_f_array(tmp_path):
    """3,072 frames: one F x F float32 array is 38 MB. The in-memory build's peak is several
    of them; the tiled build (tiles of 256 frames) holds, besides the 1536 x 1536 thumbnail
    of S that it returns, less than a quarter of one (a tile's region, the candidates' DTW
    results)."""
    src = _synthetic(512, 6)
    F = sum(src.frames)
    one = F * F * 4
    params = {"blend_min": 0.3, "blend_max": 0.6, "radius": 16}
    mem_peak, memory = _peak_before_pruning(src, GraphParams(tile=0, **params))
    tiled_peak, tiled = _peak_before_pruning(src, GraphParams(tile=256, **params))
    assert mem_peak > 2 * one  # the check below can fail: it does for the in-memory build
    assert tiled.similarity.shape == (1536, 1536) and tiled.similarity_stride == 2
    assert tiled_peak - tiled.similarity.nbytes < one / 4, (tiled_peak, one)
    assert tiled.stats["tiling"]["tasks"] == {"maxima": 78, "tiles": 78}
    assert_same_graph(tiled, memory)
    assert similarity_png(tiled, tmp_path / "s.png").stat().st_size > 0  # the thumbnail


def test_interrupted_tiled_build_leaves_no_temporary_directory(low_res_sample, tmp_path,
                                                                monkeypatch):
    """Ctrl-C in the tiles pass, or an error in the maxima pass: the build's temporary
    directory is gone."""
    src = open_input(low_res_sample)
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    seen: list[list[Path]] = []

    def interrupt(stage: str, done: int, total: int) -> None:
        seen.append(sorted(temp.glob("*/*")))
        if stage == "tiles" and done >= 2:
            raise KeyboardInterrupt

    params = GraphParams(tile=64, vertices=50)
    with pytest.raises(KeyboardInterrupt):
        build_graph(src, params, interrupt)
    assert any(p.name == "features.npy" for p in seen[-1])  # it was there
    assert list(temp.iterdir()) == []

    def fail(stage: str, done: int, total: int) -> None:
        if stage == "similarity" and done > 0:
            raise RuntimeError("a task failed")

    with pytest.raises(RuntimeError):
        build_graph(src, params, fail)
    assert list(temp.iterdir()) == []


def test_a_rerun_in_the_work_directory_resumes(low_res_sample, tmp_path):
    """Interrupted with a work directory, the build keeps its finished tasks there; a rerun
    reuses them, gives the same graph, then removes its files (and only its files)."""
    src = open_input(low_res_sample)
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("not the build's")
    params = GraphParams(tile=64, vertices=50)
    tiles_done: list[int] = []

    def interrupt(stage: str, done: int, total: int) -> None:
        if stage == "tiles" and done >= 3:
            tiles_done.append(done)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_graph(src, params, interrupt, work_dir=work)
    (area,) = work.glob("dynsurf-graph-*")
    kept = sorted(p.name for p in area.iterdir())
    assert "features.npy" in kept and "maxima-000005.npz" in kept
    n_tiles = sum(n.startswith("tiles-") for n in kept)
    assert n_tiles >= 2
    assert "tiles-000005.npz" not in kept and "tiles-000004.npz" not in kept
    (area / "tiles-000005.npz").write_bytes(b"not a zip")  # unreadable: computed again
    # readable but another task's result (as a stale or tampered file): computed again
    (area / "tiles-000004.npz").write_bytes((area / "tiles-000000.npz").read_bytes())
    resumed = build_graph(src, params, work_dir=work)
    assert resumed.stats["tiling"]["reused"] == 6 + n_tiles
    assert_same_graph(resumed, build_graph(src, GraphParams(tile=0, vertices=50)))
    assert sorted(p.name for p in work.iterdir()) == ["mine.txt"]
    assert len(resumed.tasks) == 12  # the reused tasks' records too


def test_tile_parameters(tmp_path):
    with pytest.raises(InputError, match="tile"):
        GraphParams(tile=-1).check()
    src = _synthetic(40, 2)
    with pytest.raises(InputError, match="exhaustive"):
        build_graph(src, GraphParams(tile=32, exhaustive=True, blend_min=0.3, blend_max=0.6))
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a directory")
    with pytest.raises(OutputError, match="blocker/work"):
        build_graph(src, GraphParams(tile=32, blend_min=0.3, blend_max=0.6),
                    work_dir=blocker / "work")
    # auto: the largest multiple of the block whose estimate stays under the budget
    t = auto_tile(54_000, 1000, 128, 5, 10, 60)
    assert t % 128 == 0 and task_memory(t, 1000, 128, 5, 10, 60) <= 1 << 30
    assert task_memory(t + 128, 1000, 128, 5, 10, 60) > 1 << 30
    assert auto_tile(300, 10, 32, 5, 10, 60) == 320  # the whole matrix in one tile
