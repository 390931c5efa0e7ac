"""The graph build's pipeline: similarity -> candidates -> DTW transitions -> loops ->
pruning -> tables.

Each stage is one function below (`measure_similarity`, `find_candidates`,
`evaluate_transitions`, `clip_endings` + `collect_edges`, `prune`, `query_tables`), named as
in docs/graph.md; `build_graph` runs them in order. Its other jobs live beside it: the input
adapter (graph/source.py: a Model, measured on the decoder's output as in the paper, or a
Dataset, on the raw centred vertices), the parameters (graph/params.py), the work directory
of a tiled build (graph/workdir.py), the figures (graph/stats.py), and the stage from
directory to directory, `make_graph` (graph/make.py)."""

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
from dynsurf.graph.candidates import candidate_pairs, exhaustive_pairs
from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import LOOP, STEP, TRANSITION, EdgeArrays, edge_cost
from dynsurf.graph.families import Family
from dynsurf.graph.family_detect import FamilySource, check_family_names, detect_families
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.loops import ClipEnding, choose_loop, hold_edges, loop_region
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.params import GraphParams
from dynsurf.graph.prune import find_edges, next_hop_tables, prune, strongly_connected
from dynsurf.graph.similarity import (
    BlockSimilarity,
    DenseSimilarity,
    Kernel,
    SimilarityRegions,
    as_regions,
    motion_features,
    scale,
    select_vertices,
    similarity_matrix,
)
from dynsurf.graph.source import GraphInput, open_input
from dynsurf.graph.stats import EdgeCounts, GraphStats, cyclic_motions, reachability_report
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

__all__ = [
    "BuildResult", "Candidates", "Endings", "FamilySource", "FrameIndex", "FrontStages",
    "GraphInput", "GraphParams", "Progress", "QueryTables", "Similarity", "Transitions",
    "build_graph", "choose_alpha", "clip_endings", "collect_edges", "evaluate_transitions",
    "find_candidates", "keep_transitions", "measure_similarity", "motion_families",
    "motion_features_of", "open_input", "query_tables", "reachability_report",
]

#: progress callback: (stage, done, total)
Progress = Callable[[str, int, int], None]


# ---------------------------------------------------------------------------------------------
# The pipeline: one function per stage of docs/graph.md, each with typed inputs and outputs;
# `build_graph` below runs them in order with progress and timings.


#: the default build holds S in memory up to this many frames, and is tiled above
IN_MEMORY_FRAMES = 8192


@dataclass
class Similarity:
    """Stage 1 (Sec 4.3): the normalised similarity of every pair of frames, as regions
    (`graph/similarity.py`): the whole matrix in memory, or computed on demand (tiled)."""

    regions: SimilarityRegions
    raw_min: float
    raw_max: float
    vertices: int  # how many vertices it was measured on

    @property
    def matrix(self) -> np.ndarray:
        """The whole `(F, F)` float32 matrix in [0, 1] (in-memory builds only)."""
        if not isinstance(self.regions, DenseSimilarity):
            raise InputError("a tiled build holds no whole similarity matrix")
        return self.regions.matrix


def motion_features_of(
    source: GraphInput, params: GraphParams,
    out: Callable[[tuple[int, int, int]], np.ndarray] | None = None,
) -> tuple[np.ndarray, int]:
    """Stage 1a: positions and velocities `(6, F, K)` float32 of the K measured vertices
    (`params.vertices`, drawn with `params.seed`), and K; `out(shape)` makes the array to
    fill (default: in memory)."""
    vidx = select_vertices(source.num_vertices, params.vertices, params.seed)
    feats = motion_features(source.motion_vertices(), None if params.vertices is None else vidx,
                            out=out)
    return feats, int(len(vidx))


def measure_similarity(features: np.ndarray, vertices: int,
                       progress: Callable[[int, int], None] | None = None) -> Similarity:
    """Stage 1b: the similarity matrix of `(6, F, K)` features."""
    S, raw_min, raw_max = similarity_matrix(features, progress)
    return Similarity(DenseSimilarity(S), raw_min, raw_max, vertices)


def choose_alpha(S: np.ndarray | SimilarityRegions, index: FrameIndex,
                 params: GraphParams) -> float:
    """The cost per frame of blend (Sec 4.4): `params.alpha`, or by default the median
    similarity of consecutive frames over all motions (`S` `(F, F)` or regions)."""
    steps = index.steps()
    alpha = (float(params.alpha) if params.alpha is not None
             else float(np.median(as_regions(S).consecutive()[steps])))
    if not alpha > 0:
        raise InputError("consecutive frames are identical: give alpha explicitly")
    return alpha


@dataclass
class Candidates:
    """Stage 2 (Sec 4.4): the (u, v) pairs that get a full DTW evaluation."""

    u: np.ndarray  # (K,) int64 source frames
    v: np.ndarray  # (K,) int64 target frames
    rule: str
    radius: int
    row_stride: int


def find_candidates(S: np.ndarray, index: FrameIndex, params: GraphParams,
                    b_min: int) -> Candidates:
    """Candidate pairs over the `(F, F)` similarity `S` (graph/candidates.py), or every pair
    with `params.exhaustive`."""
    radius, row_stride = params.candidate_rule(b_min)
    if params.exhaustive:
        cu, cv = exhaustive_pairs(index.seq_id, index.seq_start, index.seq_end, b_min)
        return Candidates(cu, cv, "exhaustive", radius, row_stride)
    cu, cv = candidate_pairs(S, index.seq_id, index.seq_start, index.seq_end, b_min,
                             radius, row_stride)
    return _candidates(cu, cv, params, b_min)


def _candidates(u: np.ndarray, v: np.ndarray, params: GraphParams, b_min: int) -> Candidates:
    radius, row_stride = params.candidate_rule(b_min)
    rule = ("local minima of diagonal window cost"
            + ("" if params.row_stride == 0 else " + best target per clip per frame row"))
    return Candidates(u, v, rule, radius, row_stride)


@dataclass
class Transitions:
    """Stage 3 (Sec 4.4): the candidates' best blends, and those worth an edge."""

    edges: EdgeArrays  # the kept transitions (kind TRANSITION), in candidate order
    evaluated: int  # candidate pairs evaluated
    finite: int  # of which some window fits


def evaluate_transitions(
    S: np.ndarray, index: FrameIndex, candidates: Candidates, alpha: float,
    windows: tuple[int, int], max_cost: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Transitions:
    """DTW of every candidate (graph/dtw.py) over the `(F, F)` similarity `S`, with blend
    windows of `windows` = (b_min, b_max) frames; keeps the finite ones that beat playing
    forward inside their clip and (with `max_cost`) whose C_d / C_l is at most `max_cost`."""
    res = best_transitions(S, candidates.u, candidates.v, index.seq_start, index.seq_end,
                           alpha, windows, windows, progress=progress)
    return keep_transitions(res, index, candidates, alpha, max_cost)


def keep_transitions(res: EdgeArrays, index: FrameIndex, candidates: Candidates,
                     alpha: float, max_cost: float | None = None) -> Transitions:
    """The transitions worth an edge among the candidates' DTW results `res` (one per
    candidate, in candidate order), as `evaluate_transitions` keeps them."""
    cu, cv = candidates.u, candidates.v
    ok = np.isfinite(res.cost)
    finite = int(ok.sum())
    same = index.seq_id[cu] == index.seq_id[cv]
    # within a clip, going forward from u to v by playback costs alpha (v - u): a transition
    # is only worth an edge when it is cheaper (the paper's C~_e = min(alpha (v-u), C_e))
    ok &= ~(same & (cv > cu) & (res.cost >= edge_cost(0.0, cv - cu, alpha)))
    if max_cost is not None:
        ok &= res.c_d / np.maximum(res.c_l, 1) <= max_cost
    return Transitions(res.select(np.nonzero(ok)[0]), int(len(cu)), finite)


@dataclass
class Endings:
    """Stage 4 (Sec 4.2): what each clip does when left alone."""

    clips: list[ClipEnding]  # per motion
    edges: EdgeArrays  # the loops and exits (in clip order), then the holds: all protected
    defaults: dict[int, int]  # node -> target of its non-step default continuation


def clip_endings(
    S: np.ndarray | SimilarityRegions, index: FrameIndex, transitions: EdgeArrays,
    alpha: float, windows: tuple[int, int], cyclic_factor: float,
    progress: Callable[[int, int], None] | None = None,
) -> Endings:
    """Per clip its loop (cyclic) or exit (not cyclic), then the hold edges of the clips' last
    frames (graph/loops.py); `S` `(F, F)` or regions (read in pieces: each clip's loop
    block a block of pairs at a time, its tail rows and last row), `transitions` the kept
    ones of stage 3 (those inside a clip's loop region bound its loop search).
    `progress(done, total)` counts loop pairs."""
    S = as_regions(S)
    parts: list[EdgeArrays] = []
    clips: list[ClipEnding] = []
    defaults: dict[int, int] = {}
    regions = [loop_region(*index.clip(s), windows[0]) for s in range(len(index.frames))]
    total = sum(len(us) * len(vs) for us, vs in regions)
    done = 0
    if progress is not None:
        progress(0, total)
    for s in range(len(index.frames)):
        start, end = index.clip(s)
        us, vs = regions[s]
        ending = choose_loop(S, start, end, index.seq_start, index.seq_end, alpha, windows,
                             cyclic_factor, _loop_bound(transitions, us, vs),
                             _offset(progress, done, total))
        done += len(us) * len(vs)
        loop = ending.loop
        if ending.cyclic:
            assert loop is not None
            parts.append(loop.with_kind(LOOP))
            defaults[int(loop.src[0])] = int(loop.dst[0])
        else:
            if loop is not None and int(loop.src[0]) == end:  # a rejected wrap cut is no exit
                loop = None
            ex = _best_exit(S, s, start, end, index, transitions, alpha, windows, loop)
            if ex is not None:
                parts.append(ex.with_kind(TRANSITION))
                ending.exit_node = int(ex.src[0])
                defaults[int(ex.src[0])] = int(ex.dst[0])
        clips.append(ending)
    holds = _holds(S, clips, index, alpha, windows[0])
    for h in holds:
        defaults[int(h.src[0])] = int(h.dst[0])
    return Endings(clips, EdgeArrays.concat(parts + holds), defaults)


def _offset(progress: Callable[[int, int], None] | None, at: int,
            total: int) -> Callable[[int, int], None] | None:
    """`progress` of one clip's share of a stage: its (done, of) as (at + done, total)."""
    if progress is None:
        return None
    report = progress
    return lambda done, of: report(at + done, total)


def _loop_bound(transitions: EdgeArrays, us: np.ndarray, vs: np.ndarray) -> float:
    """The cheapest of `transitions` from a frame of `us` to one of `vs` (`(n,)` runs of
    frames, a clip's loop region): the cost of a pair the loop search evaluates, so a bound
    on its result (inf: none there)."""
    if len(us) == 0 or len(vs) == 0:
        return float("inf")
    src, dst = transitions.src, transitions.dst
    inside = ((src >= us[0]) & (src <= us[-1]) & (dst >= vs[0]) & (dst <= vs[-1])
              & (dst < src))
    return float(transitions.cost[inside].min()) if inside.any() else float("inf")


def collect_edges(
    index: FrameIndex, alpha: float, transitions: EdgeArrays, endings: Endings,
) -> tuple[EdgeArrays, np.ndarray]:
    """Every edge before pruning -- the steps, the kept transitions, the loops, exits and
    holds -- one per (src, dst): protected ones (steps, loops, exits, holds) first, then the
    cheapest. Returns the edges sorted by (src, dst) and their `(E,)` bool `protect` flags."""
    steps = _step_edges(index.steps(), alpha)
    edges = EdgeArrays.concat([steps, transitions, endings.edges])
    protect = np.concatenate([np.ones(len(steps), bool), np.zeros(len(transitions), bool),
                              np.ones(len(endings.edges), bool)])
    src, dst = edges.src.astype(np.int64), edges.dst.astype(np.int64)
    order = np.lexsort((edges.cost, ~protect, dst, src))
    key = src[order] * (int(dst.max()) + 1) + dst[order]
    first = np.ones(len(order), bool)
    first[1:] = key[1:] != key[:-1]
    keep = order[first]
    keep = keep[np.lexsort((dst[keep], src[keep]))]
    return edges.select(keep), protect[keep]


@dataclass
class QueryTables:
    """Stage 5 (Sec 4.5), after pruning: what the queries answer from (N nodes, M motions)."""

    next_edge: np.ndarray  # (N, M) int64 first edge of the cheapest route (-1: none)
    dist_to_motion: np.ndarray  # (N, M) float64 its cost (inf: unreachable)
    default_next: np.ndarray  # (N,) int64 edge of each node's default continuation
    components: int  # strongly connected components of the node graph


def query_tables(edges: EdgeArrays, index: FrameIndex, defaults: dict[int, int]) -> QueryTables:
    """The next-hop tables `(N, M)`, default continuations `(N,)` and components of the
    pruned `edges` (`defaults`: node -> target of its non-step default, as in `Endings`)."""
    F = index.num_frames
    nxt, dist = next_hop_tables(edges, F, index.seq_id, len(index.frames))
    default_next = _default_table(edges, F, index.steps(), defaults)
    n_scc, _ = strongly_connected(edges, F)
    return QueryTables(nxt, dist, default_next, n_scc)


@dataclass
class BuildResult:
    """What `build_graph` gives: the graph, its figures (`figures`, typed) and what reports
    and checks read besides (the similarity thumbnail, clip endings, unpruned edges)."""

    graph: MotionGraph
    similarity: np.ndarray  # thumbnail of S for reports: S[::k, ::k], at most 2048 a side
    endings: list[ClipEnding]
    stats: dict[str, Any]  # graph.json's build record (the file's fields, as written)
    unpruned: EdgeArrays  # every edge before pruning (for checks and measurements)
    similarity_stride: int = 1  # k above (1: `similarity` is the whole (F, F) matrix)
    tasks: list[dict[str, Any]] = field(default_factory=list)  # the tiled build's tasks
    figures: GraphStats | None = None  # the build's figures (what `dynsurf graph` prints)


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
    return BuildResult(g, front.thumbnail, ends.clips, g.meta, all_edges, front.stride, tasks,
                       figures)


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
    cand = _candidates(tl.u, tl.v, params, windows[0])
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


def _step_edges(src: np.ndarray, alpha: float) -> EdgeArrays:
    """Steps u -> u + 1 for the `(n,)` frames `src`: C_d = 0, C_l = b_u = b_v = 1, warp [0]."""
    n = len(src)
    one = np.ones(n, np.int32)
    z = np.zeros(n, np.int32)
    return EdgeArrays(
        src.astype(np.int32), (src + 1).astype(np.int32), np.full(n, STEP, np.int8),
        np.full(n, edge_cost(0.0, 1, alpha)), np.zeros(n), one, one, one,
        np.arange(n + 1, dtype=np.int64), z, z.copy(),
    )


def _best_exit(
    sim: SimilarityRegions, s: int, start: int, end: int, index: FrameIndex,
    transitions: EdgeArrays, alpha: float, windows: tuple[int, int], loop: EdgeArrays | None,
) -> EdgeArrays | None:
    """Cheapest transition leaving the tail of a non-cyclic clip, among the
    evaluated candidates, the (rejected) loop, and the best diagonal match of each tail frame
    in every other clip; one edge, or None."""
    b_min, b_max = windows
    # the tail: the last third, or the last b_max frames if shorter, and at least the last
    # frame able to start a window -- a short clip still plays most of itself before it exits
    lo = min(max(start + (2 * (end - start + 1)) // 3, end - b_max + 1), end - b_min + 1)
    lo = max(lo, start)
    tu = transitions.src
    from_tail = np.nonzero((tu >= lo) & (tu <= end))[0]
    best: tuple[float, EdgeArrays] | None = None
    if len(from_tail):
        k = from_tail[int(np.argmin(transitions.cost[from_tail]))]
        best = (float(transitions.cost[k]), transitions.select([k]))
    if loop is not None and int(loop.src[0]) >= lo and (best is None or loop.cost[0] < best[0]):
        best = (float(loop.cost[0]), loop)
    # extra candidates: for each tail frame able to start a window, its best diagonal match
    us = np.arange(lo, end - b_min + 2)
    if len(us):
        F = sim.num_frames
        S = sim.region(lo, end + 1, 0, F)  # the tail rows: every window of every u here
        v_all = np.arange(F)
        valid_v = (v_all - b_min + 1 >= index.seq_start) & (index.seq_id != s)
        if valid_v.any():
            cand_v = []
            for u in us:
                d = np.zeros(F)
                for k in range(b_min):
                    cols = v_all - b_min + 1 + k
                    d += np.where(valid_v, S[u + k - lo, np.clip(cols, 0, F - 1)], np.inf)
                cand_v.append(int(np.argmin(d)))
            r = best_transitions(S, us, np.array(cand_v), index.seq_start, index.seq_end,
                                 alpha, windows, windows, origin=(lo, 0))
            k = int(np.argmin(r.cost))
            if np.isfinite(r.cost[k]) and (best is None or r.cost[k] < best[0]):
                best = (float(r.cost[k]), r.select([k]))
    return None if best is None else best[1]


def _holds(
    S: SimilarityRegions, endings: list[ClipEnding], index: FrameIndex, alpha: float, b_min: int,
) -> list[EdgeArrays]:
    """A hold edge from each clip's last frame (see loops.py) into the *body* of a clip --
    frames before that clip's loop or exit point -- so that default playback never cycles
    among clip tails. One single-edge record per clip that needs one."""
    frames = index.frames
    body: list[np.ndarray] = []
    for s, e in enumerate(endings):
        start = int(index.starts[s])
        last = e.exit_node - 1 if e.exit_node is not None else start + frames[s] - 2
        body.append(np.arange(start + b_min - 1, max(last, start + b_min - 1) + 1))
    out: list[EdgeArrays] = []
    for s, e in enumerate(endings):
        start, end = index.clip(s)
        if e.exit_node == end:  # the clip wraps: its last frame already has its loop
            continue
        if e.cyclic:  # back into its own loop region
            targets = body[s][body[s] <= start + frames[s] // 3]
        else:
            targets = np.concatenate([b for t, b in enumerate(body) if t != s] or [body[s]])
        if len(targets) == 0:
            targets = body[s]
        hv, hce, hcd = hold_edges(S, end, targets, alpha, b_min)
        out.append(EdgeArrays(
            np.array([end], np.int32), np.array([hv], np.int32),
            np.array([LOOP if e.cyclic else TRANSITION], np.int8), np.array([hce]),
            np.array([hcd]), np.array([b_min], np.int32), np.ones(1, np.int32),
            np.array([b_min], np.int32), np.array([0, b_min], np.int64),
            np.zeros(b_min, np.int32), np.arange(b_min, dtype=np.int32),
        ))
    return out


def _default_table(
    edges: EdgeArrays, F: int, steps: np.ndarray, defaults: dict[int, int]
) -> np.ndarray:
    """`(F,)` int64: per node the edge of its default continuation -- its step, or the loop,
    exit or hold in `defaults` (node -> target)."""
    out = np.full(F, -1, np.int64)
    out[steps] = find_edges(edges, F, steps, steps + 1)
    if defaults:
        nodes = np.array(sorted(defaults))
        dsts = np.array([defaults[n] for n in nodes])
        out[nodes] = find_edges(edges, F, nodes, dsts)
    assert (out >= 0).all(), "every node has a default continuation"
    return out
