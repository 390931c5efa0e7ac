"""Similarity (Sec 4.3) against a brute-force per-vertex computation on real frames."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.graph.similarity import (
    motion_features,
    raw_similarity,
    select_vertices,
    similarity_matrix,
)
from tests.synthetic import Loader, real_and_synthetic


def _brute(seqs):
    xs, vs = [], []
    for x in seqs:
        x = x.astype(np.float64)
        v = np.empty_like(x)
        v[1:] = x[1:] - x[:-1]
        v[0] = v[1]
        xs.append(x)
        vs.append(v)
    X, V = np.concatenate(xs), np.concatenate(vs)
    F, N = X.shape[:2]
    out = np.zeros((F, F))
    for a in range(F):
        for b in range(F):
            out[a, b] = (np.linalg.norm(X[a] - X[b], axis=1)
                         + np.linalg.norm(V[a] - V[b], axis=1)).sum() / N
    return out


@pytest.mark.parametrize("load", real_and_synthetic())
def test_similarity_equals_brute_force_per_vertex(load: Loader):
    compiled = False  # the eager kernel; the fused one is checked against it in test_graph_kernel
    v, _ = load("pdance", slice(0, 12))
    seqs = [v[:5, :400], v[5:12, :400]]  # two sequences: velocities restart at the boundary
    raw = raw_similarity(motion_features(seqs), compiled=compiled)
    ref = _brute(seqs)
    np.testing.assert_allclose(raw, ref, rtol=1e-5, atol=1e-7)
    # not the norm of the whole mesh vector (what cdist would give)
    whole = np.linalg.norm(np.concatenate(seqs).reshape(12, -1)[0]
                           - np.concatenate(seqs).reshape(12, -1)[3])
    assert abs(raw[0, 3] - whole / 400) > 1e-3 * raw[0, 3]
    S, lo, hi = similarity_matrix(motion_features(seqs), compiled=compiled)
    assert S.min() == 0.0 and S.max() == pytest.approx(1.0)
    np.testing.assert_allclose(S * (hi - lo) + lo, ref, rtol=1e-5, atol=1e-6)


def test_vertex_subset_is_seeded_and_sorted():
    a, b = select_vertices(1000, 50, seed=3), select_vertices(1000, 50, seed=3)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 50 and (np.diff(a) > 0).all()
    assert not np.array_equal(a, select_vertices(1000, 50, seed=4))
    np.testing.assert_array_equal(select_vertices(10, None), np.arange(10))
