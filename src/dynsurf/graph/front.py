"""Stages 1-3 of the graph build (docs/graph.md, Sec 4.3-4.4), each one function with typed
input and output: the similarity of every pair of frames (`measure_similarity` over
`motion_features_of`), the blend weight (`choose_alpha`), the candidate pairs
(`find_candidates`) and their DTW transitions (`evaluate_transitions`, `keep_transitions`).
`graph/build.py` runs them in order (in memory, or over tiles with graph/tiled.py)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynsurf.errors import InputError
from dynsurf.graph.candidates import candidate_pairs, exhaustive_pairs
from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import EdgeArrays, edge_cost
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.params import GraphParams
from dynsurf.graph.similarity import (
    DenseSimilarity,
    SimilarityRegions,
    as_regions,
    motion_features,
    select_vertices,
    similarity_matrix,
)
from dynsurf.graph.source import GraphInput

__all__ = [
    "Candidates", "Similarity", "Transitions", "candidates_of", "choose_alpha",
    "evaluate_transitions", "find_candidates", "keep_transitions", "measure_similarity",
    "motion_features_of",
]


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
    return candidates_of(cu, cv, params, b_min)


def candidates_of(u: np.ndarray, v: np.ndarray, params: GraphParams, b_min: int) -> Candidates:
    """The `Candidates` record of pairs `u`, `v` `(K,)` found by the rule of `params` (the
    tiled build finds them tile by tile)."""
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
