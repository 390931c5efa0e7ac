"""The graph build's pipeline: similarity -> candidates -> DTW transitions -> loops ->
pruning -> tables, and nothing else.

Each stage is one function with typed input and output, named as in docs/graph.md, in the
module of its part: graph/front.py (stages 1-3: `measure_similarity`, `choose_alpha`,
`find_candidates`, `evaluate_transitions`), graph/endings.py (stage 4: `clip_endings`,
`collect_edges`), graph/prune.py (`prune`) and graph/tables.py (stage 5: `query_tables`).
`build_graph` runs them in order, in memory or over tiles (graph/tiled.py), with progress
and timings, and writes the build's record. The build's other jobs live beside it: the
input adapter (graph/source.py: a Model, measured on the decoder's output as in the paper,
or a Dataset, on the raw centred vertices), the parameters (graph/params.py), the work
directory of a tiled build (graph/workdir.py), the figures (graph/stats.py), and the stage
from directory to directory, `make_graph` (graph/make.py)."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.atomic import atomic_path
from dynsurf.cluster import SerialRunner, TaskRunner
from dynsurf.errors import InputError, OutputError
from dynsurf.graph.edges import EdgeArrays
from dynsurf.graph.endings import Endings, clip_endings, collect_edges
from dynsurf.graph.families import Family
from dynsurf.graph.family_detect import FamilySource, check_family_names, detect_families
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.front import (
    Candidates,
    Similarity,
    Transitions,
    candidates_of,
    choose_alpha,
    evaluate_transitions,
    find_candidates,
    keep_transitions,
    measure_similarity,
    motion_features_of,
)
from dynsurf.graph.loops import ClipEnding
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.params import GraphParams
from dynsurf.graph.prune import prune
from dynsurf.graph.similarity import BlockSimilarity, Kernel, scale, select_vertices
from dynsurf.graph.source import GraphInput, open_input
from dynsurf.graph.stats import EdgeCounts, GraphStats, cyclic_motions, reachability_report
from dynsurf.graph.tables import QueryTables, query_tables
from dynsurf.graph.tiled import (
    FEATURES,
    THUMBNAIL,
    Plan,
    TaskStore,
    auto_tile,
    features_hash,
    maxima_pass,
    own_file,
    tiles_pass,
)
from dynsurf.graph.workdir import fingerprint, work_area

# the stages' names are re-exported: callers import the pipeline's parts from here
__all__ = [
    "BuildResult", "Candidates", "Endings", "FamilySource", "FrameIndex", "FrontStages",
    "GraphInput", "GraphParams", "Progress", "QueryTables", "Similarity", "Transitions",
    "build_graph", "choose_alpha", "clip_endings", "collect_edges", "evaluate_transitions",
    "find_candidates", "keep_transitions", "measure_similarity", "motion_families",
    "motion_features_of", "open_input", "query_tables", "reachability_report",
]

#: progress callback: (stage, done, total)
Progress = Callable[[str, int, int], None]


#: the default build holds S in memory up to this many frames, and is tiled above
IN_MEMORY_FRAMES = 8192


@dataclass
class BuildResult:
    """What `build_graph` gives: the graph, its figures (`figures`, typed) and what reports
    and checks read besides (the similarity thumbnail, clip endings, unpruned edges)."""

    graph: MotionGraph
    similarity: np.ndarray  # thumbnail of S for reports: S[::k, ::k], at most 2048 a side
    endings: list[ClipEnding]
    stats: dict[str, Any]  # graph.json's build record (the file's fields, as written)
    unpruned: EdgeArrays  # every edge before pruning (for checks and measurements)
    figures: GraphStats  # the build's figures, typed (what `dynsurf graph` prints)
    similarity_stride: int = 1  # k above (1: `similarity` is the whole (F, F) matrix)
    tasks: list[dict[str, Any]] = field(default_factory=list)  # the tiled build's tasks


@dataclass(frozen=True)
class FrontStages:
    """Stages 1-3 of either build (in memory or tiled): what the loop search and pruning
    go on from, and what graph.json records of them."""

    similarity: Similarity
    alpha: float
    candidates: Candidates
    transitions: Transitions
    thumbnail: np.ndarray  # (F/k, F/k) float32 S at every k-th frame, for reports
    stride: int  # k
    tiling: dict[str, Any]  # graph.json `tiling`


def motion_families(source: GraphInput, g: MotionGraph,
                    declared: dict[str, list[str]] | None) -> list[Family]:
    """The last stage: the graph's motion families (graph/families.py), declared or found;
    none when the input has no root trajectories (declared ones are then an error)."""
    if source.roots is None:
        if declared:
            raise InputError("--family needs the motions' root trajectories, which this "
                             "input does not have", path=source.path)
        return []
    roots = source.roots
    fs = FamilySource(source.motions, source.frames, source.fps, source.up_axis, source.read,
                      {m: roots(m) for m in source.motions}, source.num_vertices)
    return detect_families(fs, g.edges, g.meta, declared)


def _noop(stage: str, done: int, total: int) -> None:
    pass


class _Stopwatch:
    """Wall time of each stage, in seconds (graph.json `timings`)."""

    def __init__(self) -> None:
        self.t0 = self.t = time.perf_counter()
        self.timings: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = now - self.t
        self.t = now

    def restart(self) -> None:
        """Start the next lap now (what ran since the last one is in no stage's time)."""
        self.t = time.perf_counter()

    def total(self) -> dict[str, float]:
        self.timings["total_s"] = time.perf_counter() - self.t0
        return self.timings


def build_graph(
    source: GraphInput, params: GraphParams | None = None, progress: Progress | None = None,
    runner: TaskRunner | None = None, work_dir: str | Path | None = None,
) -> BuildResult:
    """Build the motion graph of `source` (see docs/graph.md for every rule used): similarity,
    candidates, transitions, loops, pruning, query tables.

    `params.tile` picks the in-memory build (S whole, F x F) or the tiled one (S computed in
    tiles, memory bounded by the tile; the same graph). A tiled build runs its tasks on
    `runner` (None: in this process) and keeps the memory-mapped features in a fresh
    directory inside `work_dir` (None: the system's temporary directory), removed afterwards
    -- also when the build fails or is interrupted."""
    params = params or GraphParams()
    params.check()
    report = progress or _noop
    windows = params.window_frames(source.fps)
    _check_lengths(source, params, windows[0])
    if params.families:
        check_family_names(params.families, source.motions)
    index = FrameIndex.of(source.frames)
    vertices = int(len(select_vertices(source.num_vertices, params.vertices, params.seed)))
    kernel, tile = _tiling(params, index.num_frames, vertices, windows,
                           1 if runner is None else runner.workers)
    clock = _Stopwatch()
    tasks: list[dict[str, Any]] = []
    with work_area(work_dir, tile > 0, fingerprint(source, params, kernel, tile)) as area:
        if area is None:
            front = _in_memory_stages(source, params, index, windows, report, clock)
        else:
            assert kernel is not None
            front = _tiled_stages(source, params, index, windows, kernel, tile, area[0],
                                  area[1], runner or SerialRunner(), report, clock, tasks)
        alpha, tr = front.alpha, front.transitions
        ends = clip_endings(front.similarity.regions, index, tr.edges, alpha, windows,
                            params.cyclic_factor, lambda d, n: report("loops", d, n))
    all_edges, protect = collect_edges(index, alpha, tr.edges, ends)
    clock.lap("loops_s")
    F = index.num_frames
    before = EdgeCounts.of(all_edges, F)
    report("pruning", 0, F)
    pruned, _ = prune(all_edges, F, protect=protect,
                      progress=lambda d, n: report("pruning", d, n), runner=runner)
    clock.lap("prune_s")
    tables = query_tables(pruned, index, ends.defaults)
    clock.lap("tables_s")

    after = EdgeCounts.of(pruned, F)
    timings = clock.total()
    meta = _graph_meta(source, params, windows, front, ends, before, after, tables.components,
                       timings)
    g = MotionGraph(source.motions, source.frames, source.fps, pruned, tables.default_next,
                    tables.next_edge, tables.dist_to_motion, meta)
    reach = reachability_report(g)
    g.meta["reachability"] = reach
    g.families = motion_families(source, g, params.families)
    figures = GraphStats(
        alpha=alpha, b_min=windows[0], b_max=windows[1], evaluated=tr.evaluated,
        edges_before=before, edges_after=after,
        cyclic=cyclic_motions(source.motions, [e.cyclic for e in ends.clips]),
        total_s=timings["total_s"], problems=tuple(reach["problems"]),
    )
    return BuildResult(g, front.thumbnail, ends.clips, g.meta, all_edges, figures,
                       similarity_stride=front.stride, tasks=tasks)


def _in_memory_stages(
    source: GraphInput, params: GraphParams, index: FrameIndex, windows: tuple[int, int],
    report: Progress, clock: _Stopwatch,
) -> FrontStages:
    """Stages 1-3 with the whole (F, F) similarity in memory."""
    feats, vertices = motion_features_of(source, params)
    clock.lap("features_s")
    sim = measure_similarity(feats, vertices, lambda d, n: report("similarity", d, n))
    del feats
    clock.lap("similarity_s")
    S = sim.matrix
    alpha = choose_alpha(S, index, params)
    clock.restart()  # alpha is no stage of its own
    cand = find_candidates(S, index, params, windows[0])
    clock.lap("candidates_s")
    tr = evaluate_transitions(S, index, cand, alpha, windows, params.max_cost,
                              lambda d, n: report("transitions", d, n))
    clock.lap("dtw_s")
    k = _thumb_stride(index.num_frames)
    thumb = S if k == 1 else np.ascontiguousarray(S[::k, ::k])
    return FrontStages(sim, alpha, cand, tr, thumb, k, {"mode": "memory", "tile": 0,
                                                        "tasks": {}, "seconds": {},
                                                        "reused": 0})


def _tiled_stages(
    source: GraphInput, params: GraphParams, index: FrameIndex, windows: tuple[int, int],
    kernel: Kernel, tile: int, area: Path, store: TaskStore, runner: TaskRunner,
    report: Progress, clock: _Stopwatch, tasks: list[dict[str, Any]],
) -> FrontStages:
    """Stages 1-3 over tiles (graph/tiled.py): the features memory-mapped in `area`, then
    the maxima pass and the tiles pass on `runner`, reusing what `store` has; appends the
    task records to `tasks`."""
    path = area / FEATURES
    vertices = kernel.K
    # computed from the input every time (a stored one could be another input's: the work
    # area is untrusted), then hashed: the stored tasks must have been computed from these
    if os.path.lexists(path) and not own_file(path):
        raise OutputError("is not a file of this build's (a symbolic link, a folder, a file "
                          "with other names or another user's): nothing was read or removed; "
                          "remove it or choose another --work-dir", path=path)
    with atomic_path(path) as tmp:
        feats, _ = motion_features_of(
            source, params,
            out=lambda shape: np.lib.format.open_memmap(tmp, "w+", np.float32, shape))
        if isinstance(feats, np.memmap):
            feats.flush()
        del feats
        input_hash = features_hash(tmp)
    store.own.add(path.name)
    clock.lap("features_s")
    radius, row_stride = params.candidate_rule(windows[0])
    plan = Plan(str(path), input_hash, kernel.compiled, kernel.block, vertices, index.frames,
                windows[0], windows, radius, row_stride, tile, _thumb_stride(index.num_frames))
    t0 = time.perf_counter()
    mx = maxima_pass(runner, plan, report, store)
    t_maxima = time.perf_counter() - t0
    if not mx.raw_max > 0.0:
        raise InputError("all frames are identical: the similarity matrix is constant",
                         path=source.path)
    consecutive = scale(mx.consecutive, 0.0, mx.raw_max)
    regions = BlockSimilarity(np.load(path, mmap_mode="r"), kernel, 0.0, mx.raw_max,
                              consecutive)
    sim = Similarity(regions, 0.0, mx.raw_max, vertices)
    clock.lap("similarity_s")
    alpha = choose_alpha(regions, index, params)
    clock.restart()
    t0 = time.perf_counter()
    tl = tiles_pass(runner, dataclasses.replace(plan, raw_max=mx.raw_max, alpha=alpha), report,
                    store)
    t_tiles = time.perf_counter() - t0
    clock.lap("candidates_s")  # the tiles pass: S on each tile, its candidates and DTW
    cand = candidates_of(tl.u, tl.v, params, windows[0])
    tr = keep_transitions(tl.dtw, index, cand, alpha, params.max_cost)
    clock.lap("dtw_s")  # the merge of the tiles' results
    tasks.extend(mx.records + tl.records)
    tiling = {"mode": "tiled", "tile": tile, "block": kernel.block,
              "tasks": {"maxima": len(mx.records), "tiles": len(tl.records)},
              "seconds": {"maxima": t_maxima, "tiles": t_tiles}, "reused": store.reused}
    return FrontStages(sim, alpha, cand, tr, tl.thumbnail, plan.thumb_stride, tiling)


def _thumb_stride(F: int) -> int:
    return max(1, -(-F // THUMBNAIL))


def _tiling(params: GraphParams, F: int, K: int, windows: tuple[int, int],
            workers: int = 1) -> tuple[Kernel | None, int]:
    """(kernel, tile) of the build: tile 0 (no kernel chosen here) is the in-memory build;
    otherwise the tile is a multiple of the kernel's block. By default (`params.tile` None)
    a short input is built in memory -- unless it runs on several `workers`, which then get
    tiles small enough for about four tasks each."""
    spread = workers > 1
    if params.tile == 0 or (params.tile is None and (params.exhaustive
                                                     or (F <= IN_MEMORY_FRAMES and not spread))):
        return None, 0
    if params.exhaustive:
        raise InputError("exhaustive candidate evaluation needs the in-memory build "
                         "(tile 0), not a tiled one")
    kernel = Kernel.choose(F, K)
    B = kernel.block
    if params.tile is not None:
        return kernel, -(-params.tile // B) * B
    radius, _ = params.candidate_rule(windows[0])
    tile = auto_tile(F, K, B, radius, windows[0], windows[1])
    if spread:  # n tile rows give n (n + 1) / 2 tasks a pass: at least 4 per worker
        rows = math.ceil((math.sqrt(1 + 32 * workers) - 1) / 2)
        tile = min(tile, max(B, F // (rows * B) * B))
    return kernel, tile


def _check_lengths(source: GraphInput, params: GraphParams, b_min: int) -> None:
    for m, n_frames in zip(source.motions, source.frames, strict=True):
        if n_frames < b_min:
            raise InputError(
                f"motion {m!r} has {n_frames} frames, fewer than the shortest blend window "
                f"({b_min} frames = minimum blend {params.blend_min} s at {source.fps:g} fps)",
                path=source.path,
            )


def _graph_meta(
    source: GraphInput, params: GraphParams, windows: tuple[int, int], front: FrontStages,
    ends: Endings, before: EdgeCounts, after: EdgeCounts, components: int,
    timings: dict[str, float],
) -> dict[str, Any]:
    """The build's record in graph.json (docs/formats.md)."""
    alpha, sim, cand, tr = front.alpha, front.similarity, front.candidates, front.transitions
    return {
        "alpha": alpha,
        "alpha_auto": params.alpha is None,
        "blend_min_s": params.blend_min,
        "blend_max_s": params.blend_max,
        "b_min": windows[0],
        "b_max": windows[1],
        "params": asdict(params),
        "similarity": {
            "on": "decoded" if source.kind == "model" else "raw",
            "vertices": sim.vertices,
            "raw_min": sim.raw_min,
            "raw_max": sim.raw_max,
            "velocity": "backward difference; first frame copies the second's",
        },
        "candidates": {
            "rule": cand.rule,
            "radius": cand.radius,
            "row_stride": cand.row_stride,
            "evaluated": tr.evaluated,
            "finite": tr.finite,
            "kept": len(tr.edges),
        },
        "source": {
            "kind": source.kind, "path": str(source.path.resolve()), "name": source.name,
            "topology_hash": source.topology_hash, "content_hash": source.content_hash,
            **source.extra,
        },
        "clips": [
            {"motion": m, "cyclic": e.cyclic,
             "exit_node": e.exit_node,
             "loop": None if e.loop_pair is None else list(e.loop_pair),
             "loop_ratio": None if not np.isfinite(e.loop_ratio) else e.loop_ratio,
             "step_similarity": e.step_similarity}
            for m, e in zip(source.motions, ends.clips, strict=True)
        ],
        "edges_before": before.as_json(),
        "edges_after": after.as_json(),
        "strongly_connected": components,
        "timings": timings,
        "tiling": front.tiling,
    }

