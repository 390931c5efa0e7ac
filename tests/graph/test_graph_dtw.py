"""The vectorised DTW against brute-force enumeration of every window and every warp."""

from __future__ import annotations

import functools

import numpy as np

from dynsurf.graph.dtw import best_transitions


@functools.lru_cache(None)
def _paths(i: int, j: int) -> tuple[tuple[tuple[int, int], ...], ...]:
    """Every monotone (1,0)/(0,1)/(1,1) path from (0, 0) to (i, j)."""
    if i == 0 and j == 0:
        return (((0, 0),),)
    out = []
    for di, dj in ((1, 0), (0, 1), (1, 1)):
        if i - di >= 0 and j - dj >= 0:
            out += [p + ((i, j),) for p in _paths(i - di, j - dj)]
    return tuple(out)


def _brute(S, u, v, seq_start, seq_end, alpha, bu, bv):
    best = (np.inf, None)
    for b1 in range(bu[0], bu[1] + 1):
        for b2 in range(bv[0], bv[1] + 1):
            if u + b1 - 1 > seq_end[u] or v - b2 + 1 < seq_start[v]:
                continue
            sub = S[u : u + b1, v - b2 + 1 : v + 1].astype(np.float64)
            for p in _paths(b1 - 1, b2 - 1):
                ce = sum(sub[i, j] for i, j in p) + alpha * len(p)
                if ce < best[0] - 1e-12:
                    best = (ce, (b1, b2, p))
    return best


def test_dtw_matches_brute_force_on_tiny_windows():
    rng = np.random.default_rng(0)
    F = 22
    S = rng.random((F, F)).astype(np.float32)
    seq_start = np.array([0] * 10 + [10] * 12)
    seq_end = np.array([9] * 10 + [21] * 12)
    u, v = (a.ravel() for a in np.meshgrid(np.arange(F), np.arange(F), indexing="ij"))
    alpha, bu, bv = 0.3, (2, 4), (2, 5)
    r = best_transitions(S, u, v, seq_start, seq_end, alpha, bu, bv, chunk=37)
    finite = 0
    for k in range(len(u)):
        ce, arg = _brute(S, u[k], v[k], seq_start, seq_end, alpha, bu, bv)
        if arg is None:
            assert not np.isfinite(r.cost[k]), (u[k], v[k])
            continue
        finite += 1
        assert abs(ce - r.cost[k]) < 1e-5, (u[k], v[k], ce, r.cost[k])
        wu, wv = r.warp(k)
        assert len(wu) == r.c_l[k] and bu[0] <= r.b_u[k] <= bu[1] and bv[0] <= r.b_v[k] <= bv[1]
        assert (wu[0], wv[0]) == (0, 0) and (wu[-1], wv[-1]) == (r.b_u[k] - 1, r.b_v[k] - 1)
        steps = np.stack([np.diff(wu), np.diff(wv)], 1)
        assert ((steps >= 0) & (steps <= 1)).all() and (steps.sum(1) > 0).all()
        cd = S[u[k] + wu, v[k] - r.b_v[k] + 1 + wv].astype(np.float64).sum()
        assert abs(cd - r.c_d[k]) < 1e-6
        assert abs(r.c_d[k] + alpha * r.c_l[k] - r.cost[k]) < 1e-9
    assert finite > 100  # the case exercises many feasible pairs, not only rejections


def test_dtw_prefers_the_zero_cost_diagonal():
    """A similarity matrix with an exact zero diagonal stretch: the warp follows it."""
    F = 40
    S = np.ones((F, F), np.float32)
    for k in range(8):
        S[5 + k, 25 + k] = 0.0  # source frames 5..12 equal target frames 25..32
    start, end = np.zeros(F, int), np.full(F, F - 1)
    r = best_transitions(S, np.array([5]), np.array([32]), start, end, 0.01, (3, 10), (3, 10))
    wu, wv = r.warp(0)
    assert r.b_u[0] == 8 and r.b_v[0] == 8 and r.c_d[0] == 0.0
    np.testing.assert_array_equal(wu, np.arange(8))
    np.testing.assert_array_equal(wv, np.arange(8))
