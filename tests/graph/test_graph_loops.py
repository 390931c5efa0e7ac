"""The loop search (issue 16): the DTW's optimum over every (u, v) of a clip's loop region,
found by branch and bound -- the exhaustive search's result, from a few DTWs and blocks of
bounded memory, with progress -- instead of (T / 3)^2 DTWs at once, which stalled a single
long clip."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.ndimage import minimum_filter1d

import dynsurf.graph.loops as loops
from dynsurf.graph.build import GraphParams, build_graph, open_input
from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import EdgeArrays
from dynsurf.graph.frame_index import FrameIndex
from dynsurf.graph.loops import best_loop, loop_bounds, loop_region
from dynsurf.graph.similarity import DenseSimilarity, motion_features, similarity_matrix


def exhaustive_loop(S: np.ndarray, start: int, end: int, index: FrameIndex, alpha: float,
                    b: tuple[int, int]) -> tuple[int, int, float] | None:
    """The loop search as it was: the DTW of every pair, the first lowest cost."""
    us, vs = loop_region(start, end, b[0])
    U, V = (x.ravel() for x in np.meshgrid(us, vs, indexing="ij"))
    keep = V < U
    U, V = U[keep], V[keep]
    if len(U) == 0:
        return None
    r = best_transitions(S, U, V, index.seq_start, index.seq_end, alpha, b, b)
    k = int(np.argmin(r.cost))
    return (int(U[k]), int(V[k]), float(r.cost[k])) if np.isfinite(r.cost[k]) else None


def _random_similarity(rng: np.random.Generator, F: int, ties: bool) -> np.ndarray:
    A = rng.random((F, F))
    if ties:  # few distinct values: many pairs of equal cost
        A = np.round(A * 4) / 4
    A = A.astype(np.float32)
    S = np.minimum(A, A.T)
    np.fill_diagonal(S, 0.0)
    return S


@pytest.mark.slow
@pytest.mark.parametrize("blocks", ["one", "many"])
def test_the_loop_search_is_the_exhaustive_one(monkeypatch, blocks):
    """Random similarities (some with many equal costs), clips of 5-70 frames, random
    windows and alpha, blocks of 3 x 3 pairs and chunks of 4 or the defaults, and a bound
    that is loose, exact (a pair's own cost) or below every pair: the same pair, cost and
    tie-break (first in u-major order) as evaluating every pair."""
    if blocks == "many":
        monkeypatch.setattr(loops, "LOOP_BAND_MIN", 3)
        monkeypatch.setattr(loops, "LOOP_BAND_BYTES", 0)
        monkeypatch.setattr(loops, "LOOP_CHUNK", 4)
    rng = np.random.default_rng(5)
    checked = 0
    for trial in range(40):
        frames = [int(x) for x in rng.integers(5, 70, rng.integers(1, 4))]
        S = _random_similarity(rng, sum(frames), ties=trial % 3 == 0)
        index = FrameIndex.of(frames)
        b_min = int(rng.integers(2, 6))
        b = (b_min, int(rng.integers(b_min, 15)))
        alpha = float(rng.uniform(0.01, 1.0))
        for s in range(len(frames)):
            start, end = index.clip(s)
            want = exhaustive_loop(S, start, end, index, alpha, b)
            for bound in (np.inf, np.inf if want is None else want[2], 0.0):
                edge, pair = best_loop(DenseSimilarity(S), start, end, index.seq_start,
                                       index.seq_end, alpha, b, bound)
                got = None if edge is None or pair is None else (*pair, float(edge.cost[0]))
                assert got == want, (trial, s, b, bound)
                checked += want is not None
    assert checked > 100


def test_loop_bounds_are_below_every_pairs_cost():
    """The bound of each pair is at most its DTW cost, and it is the bound as defined
    (row and column minima over the windows, computed by brute force)."""
    rng = np.random.default_rng(2)
    S = _random_similarity(rng, 90, ties=False)
    index = FrameIndex.of([90])
    b, alpha = (3, 8), 0.2
    us, vs = loop_region(0, 89, b[0])
    R = S[us[0]:, : vs[-1] + 1]
    lb = loop_bounds(R, len(us), vs, alpha, b)
    U, V = (x.ravel() for x in np.meshgrid(us, vs, indexing="ij"))
    cost = best_transitions(S, U, V, index.seq_start, index.seq_end, alpha, b, b).cost
    assert (lb.ravel() <= cost + 1e-12).all()
    for u, v in ((us[0], vs[0]), (us[5], vs[-1]), (us[-1], vs[3])):
        rows = sum(float(S[u + i, max(v - b[1] + 1, 0) : v + 1].min()) for i in range(b[0]))
        cols = sum(float(S[u : u + b[1], v - j].min()) for j in range(b[0]))
        want = alpha * b[0] + max(rows, cols)
        assert lb[u - us[0], v - vs[0]] == pytest.approx(want, rel=1e-12)
    # the filters' windows are the ones meant: trailing columns, leading rows
    m = minimum_filter1d(R, b[1], axis=1, mode="constant", cval=np.inf,
                         origin=(b[1] - 1) // 2)
    assert m[0, 10] == R[0, 10 - b[1] + 1 : 11].min()


def _long_clip(frames: int, vertices: int = 8) -> tuple[np.ndarray, FrameIndex, float]:
    """One clip of smooth, almost periodic motion with noise: its `(F, F)` similarity, index
    and alpha (the median step similarity)."""
    rng = np.random.default_rng(0)
    t = np.arange(frames)[:, None, None] / 10.0
    freq = rng.integers(1, 3, (1, vertices, 3)) * 0.4
    phase = rng.uniform(0, 2 * np.pi, (1, vertices, 3))
    x = np.sin(2 * np.pi * freq * t + phase) + rng.normal(0, 0.02, (frames, vertices, 3))
    S, _, _ = similarity_matrix(motion_features(iter([x.astype(np.float32)]), None))
    return S, FrameIndex.of([frames]), float(np.median(np.diag(S, 1)))


@pytest.mark.slow
def test_a_long_clip_takes_few_dtws_and_bounded_memory(monkeypatch):
    """A 900-frame clip (a loop region of 300 x 298 pairs): the exhaustive search's loop,
    from a small share of the region's DTWs, with the stage's memory a small multiple of one
    block of S (not the region's results at once), and progress up to every pair."""
    S, index, alpha = _long_clip(900)
    b = (3, 20)
    want = exhaustive_loop(S, 0, 899, index, alpha, b)
    pairs: list[int] = []

    def counted(S: np.ndarray, u: np.ndarray, *args: object, **kw: object) -> EdgeArrays:
        pairs.append(len(u))
        return best_transitions(S, u, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(loops, "best_transitions", counted)
    seen: list[tuple[int, int]] = []
    tracemalloc.start()
    try:
        edge, pair = best_loop(DenseSimilarity(S), 0, 899, index.seq_start, index.seq_end,
                               alpha, b, progress=lambda d, n: seen.append((d, n)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert edge is not None and pair is not None and want is not None
    assert (*pair, float(edge.cost[0])) == want
    us, vs = loop_region(0, 899, b[0])
    assert sum(pairs) < 0.05 * len(us) * len(vs)
    assert peak < 8 << 20, peak
    assert seen[-1] == (len(us) * len(vs),) * 2
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_the_build_reports_the_loop_search(low_res_sample):
    """`build_graph` shows the loop search as the "loops" stage: from 0 to every pair of
    every clip's loop region."""
    src = open_input(low_res_sample)
    params = GraphParams(vertices=50)
    seen: list[tuple[int, int]] = []
    build_graph(src, params, lambda s, d, n: seen.append((d, n)) if s == "loops" else None)
    index = FrameIndex.of(src.frames)
    b_min = params.window_frames(src.fps)[0]
    total = sum(len(us) * len(vs) for us, vs in (
        loop_region(*index.clip(s), b_min) for s in range(len(src.frames))))
    assert total > 0 and seen[0] == (0, total) and seen[-1] == (total, total)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)
