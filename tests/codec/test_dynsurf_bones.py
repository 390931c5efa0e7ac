"""Bones placed by the worst vertex (SSDR-style insertion) and the independent-bones prior of
the latent: small synthetic frames, each test a few seconds at most."""

from __future__ import annotations

import numpy as np

from dynsurf.codec.skin.decompose import (
    Skin,
    bone_seeds,
    insert_bones,
    solve_bones,
    update_rest,
    update_weights,
    vertex_max_errors,
)
from dynsurf.codec.skin.linear import (
    bone_features,
    bone_prior,
    moments_of,
    pca_from_moments,
    pca_metric,
    pca_past_the_frames,
)


def _rot(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _arm(frames: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A bar of 200 vertices whose last 40 (a 'hand') turn about their own joint while the
    rest translates: `(rest (200, 3), frames (F, 200, 3))`."""
    rng = np.random.default_rng(0)
    rest = np.c_[np.linspace(0, 2, 200), rng.uniform(-0.1, 0.1, (200, 2))]
    hand = rest[:, 0] > 1.6
    out = []
    for t in range(frames):
        p = rest + [0.1 * t, 0.0, 0.0]
        joint = np.array([1.6, 0.0, 0.0])
        p[hand] = (rest[hand] - joint) @ _rot(0.25 * t).T + joint + [0.1 * t, 0.0, 0.0]
        out.append(p)
    return rest, np.asarray(out)


def test_a_bone_inserted_at_the_worst_vertices_explains_them():
    rest, frames = _arm()
    N = len(rest)
    skin = Skin(rest.copy(), np.c_[np.zeros(N, np.int64), np.ones(N, np.int64)],
                np.c_[np.ones(N), np.zeros(N)], 2)
    X = solve_bones(skin, frames)
    err = vertex_max_errors(skin.matrix(), frames, X)
    assert err.shape == (N,) and err.max() > 0.1
    clusters = bone_seeds(rest, err, 3, 0.5 * err.max(), 16)
    assert len(clusters) >= 1 and all(len(c) == 16 for c in clusters)
    assert np.all(rest[clusters[0], 0] > 1.5)  # the first seed is in the hand
    grown = insert_bones(skin, clusters)
    assert grown.num_bones == 2 + len(clusters)
    Xg = solve_bones(grown, frames)
    assert Xg.shape == (len(frames), 4 * grown.num_bones, 3)
    grown = update_weights(grown, frames, Xg, candidates=4)
    Xg = solve_bones(grown, frames)
    grown = Skin(update_rest(grown, frames, Xg), grown.index, grown.weight, grown.num_bones)
    Xg = solve_bones(grown, frames)
    after = vertex_max_errors(grown.matrix(), frames, Xg)
    assert after.max() < 0.15 * err.max()
    # the same sweep without the new bone does much worse (the spare bone has no vertices)
    plain = update_weights(skin, frames, X, candidates=2)
    Xp = solve_bones(plain, frames)
    assert after.max() < 0.3 * vertex_max_errors(plain.matrix(), frames, Xp).max()


def test_seeds_go_to_distinct_regions_and_stop_below_the_threshold():
    rest = np.c_[np.arange(100.0), np.zeros((100, 2))]
    err = np.zeros(100)
    err[[10, 11, 12, 80]] = [5.0, 4.0, 3.0, 2.0]
    seeds = bone_seeds(rest, err, 5, 1.0, 4)
    # 11 and 12 lie in the first seed's region: the second seed is the worst one elsewhere
    assert len(seeds) == 2
    assert 10 in seeds[0] and 80 in seeds[1]
    assert bone_seeds(rest, err, 5, 10.0, 4) == []


def _bone_frames(coupled: bool, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Bone parameters `(F, 4K, 3)` of K = 3 bones; coupled: all three follow one signal."""
    K = 3
    base = rng.normal(size=(4 * K, 3))
    s = rng.normal(size=(frames, K))
    if coupled:
        s[:] = s[:, :1]
    dirs = rng.normal(size=(K, 4, 3))
    X = np.repeat(base[None], frames, 0)
    for k in range(K):
        X[:, 4 * k : 4 * k + 4] += s[:, k, None, None] * dirs[k]
    return X


def test_the_prior_gives_directions_for_poses_no_frame_coupled():
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(60, 3))
    index = np.c_[np.arange(60) % 3, (np.arange(60) + 1) % 3]
    skin = Skin(rest, index, np.c_[np.full(60, 0.7), np.full(60, 0.3)], 3)
    M = skin.matrix()
    L = pca_metric(M)
    train = _bone_frames(True, 20, np.random.default_rng(5))  # the bones always move together
    moments = moments_of(bone_features(L, train))
    x0, basis, sv = pca_from_moments(L, moments, 36)
    x0r, basis_r, energy = pca_past_the_frames(L, moments, 36)
    assert basis_r.shape == (36, 12, 3) and energy.shape == (36,)
    # within the frames' span it is the plain PCA (one direction: the bones move together)
    assert np.all(sv[1:] < 1e-6 * sv[0])
    np.testing.assert_allclose(basis_r[:1], basis[:1], atol=1e-9 * np.abs(basis[0]).max())
    assert np.all(energy[1:] < 1e-6 * energy[0])
    # the training energy is the same in total (an orthonormal basis of the same space)
    assert np.isclose(np.sum(energy**2), np.sum(sv**2), rtol=1e-6)
    # a pose where the bones move apart: the plain PCA spans one direction, so it cannot
    # reach it; with the prior's two directions after it, the first three span each bone's
    # own motion
    pose = train[0].copy()
    pose[:4] += 0.5 * (train[1, :4] - train[0, :4])
    y = (M @ (pose - train[0])).reshape(-1)  # train[0] - x0 is in every basis's span

    def residual(b: np.ndarray, d: int) -> float:
        D = np.stack([(M @ b[j]).reshape(-1) for j in range(d)], 1)
        coef = np.linalg.lstsq(D, y, rcond=None)[0]
        return float(np.linalg.norm(D @ coef - y))

    assert residual(basis, 1) > 0.5 * np.linalg.norm(y)
    assert residual(basis_r, 3) < 1e-6 * np.linalg.norm(y)
    P = bone_prior(L, moments[2])
    assert P.shape == (36, 36) and np.allclose(P, P.T)
