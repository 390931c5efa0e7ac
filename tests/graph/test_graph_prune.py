"""Pruning (Sec 4.5) as a property: on any graph it changes no all-pairs distance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from dynsurf.graph.motion_graph import STEP, TRANSITION, EdgeArrays
from dynsurf.graph.prune import adjacency, next_hop_tables, prune


def _edges(n: int, extra: list[tuple[int, int, float]]) -> EdgeArrays:
    pairs = {(i, i + 1): (STEP, 1.0) for i in range(n - 1)}
    for a, b, c in extra:
        if a != b and (a, b) not in pairs:
            pairs[(a, b)] = (TRANSITION, c)
    keys = sorted(pairs)
    E = len(keys)
    one = np.ones(E, np.int32)
    return EdgeArrays(
        np.array([k[0] for k in keys], np.int32), np.array([k[1] for k in keys], np.int32),
        np.array([pairs[k][0] for k in keys], np.int8),
        np.array([pairs[k][1] for k in keys], np.float64), np.zeros(E), one, one, one,
        np.arange(E + 1, dtype=np.int64), np.zeros(E, np.int32), np.zeros(E, np.int32),
    )


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(3, 25),
    extra=st.lists(st.tuples(st.integers(0, 24), st.integers(0, 24),
                             st.floats(0.01, 10.0)), max_size=80),
)
def test_pruning_keeps_every_shortest_path_distance(n, extra):
    E = _edges(n, [(a % n, b % n, c) for a, b, c in extra])
    pruned, kept = prune(E, n, chunk=7)
    before = dijkstra(adjacency(E, n), directed=True)
    after = dijkstra(adjacency(pruned, n), directed=True)
    np.testing.assert_allclose(after, before, rtol=1e-12)
    assert (pruned.kind == STEP).sum() == n - 1  # steps always stay
    # the next-hop tables agree with the distances (motions: halves of the node range)
    motion = (np.arange(n) >= n // 2).astype(int)
    nxt, dist = next_hop_tables(pruned, n, motion, 2)
    for node in range(n):
        for m in range(2):
            want = before[node, motion == m].min()
            assert np.isclose(dist[node, m], want) or (np.isinf(want) and np.isinf(dist[node, m]))
            if motion[node] != m and np.isfinite(want):
                e = nxt[node, m]
                assert pruned.src[e] == node
                rest = 0.0 if motion[pruned.dst[e]] == m else dist[pruned.dst[e], m]
                assert np.isclose(pruned.cost[e] + rest, want)
