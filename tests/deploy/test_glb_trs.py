"""Affine bones -> 2-node TRS chains: exact at every frame (reflections included) and
continuous from frame to frame, so engine interpolation between keyframes stays sane."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dynsurf.deploy.gltf_trs import compose, decompose_clip, quat_matrix


def _smooth_bones(T: int = 60, K: int = 5, seed: int = 0, reflect: bool = False) -> np.ndarray:
    """K bones turning steadily (3 degrees a frame about a fixed axis each) while their
    anisotropic stretch varies smoothly; translation drifts."""
    rng = np.random.default_rng(seed)
    axes = rng.standard_normal((K, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    Q = Rotation.random(K, random_state=seed).as_matrix()
    out = np.zeros((T, K, 3, 4))
    for t in range(T):
        R = Rotation.from_rotvec(axes * np.radians(3.0 * t)).as_matrix()
        s = np.stack([1.3 + 0.2 * np.sin(0.1 * t + np.arange(K)), 1.0 + 0.0 * np.arange(K),
                      0.8 - 0.1 * np.cos(0.07 * t + np.arange(K))], axis=1)
        if reflect:
            s[:, 1] *= -1.0
        P = Q @ (s[:, :, None] * np.swapaxes(Q, 1, 2))
        out[t, :, :, :3] = R @ P
        out[t, :, :, 3] = rng.standard_normal(3) * 0.01 + 0.02 * t
    return out


def test_chains_rebuild_every_bone_exactly() -> None:
    rng = np.random.default_rng(3)
    bones = rng.standard_normal((20, 7, 3, 4))  # arbitrary affine, half of them reflections
    bones[3, 2, :, :3] = np.eye(3)  # isotropic: the SVD's rotation is arbitrary
    bones[4, 2, :, :3] = np.diag([1.0, 1.0, -1.0])  # a pure reflection
    assert (np.linalg.det(bones[..., :3]) < 0).any()
    trs = decompose_clip(bones, bones[0])
    np.testing.assert_allclose(compose(trs), bones, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(trs.parent_q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(trs.child_q, axis=-1), 1.0, atol=1e-12)
    # the rotations are proper: a reflection is carried by a negative scale
    assert np.allclose(np.linalg.det(quat_matrix(trs.parent_q)), 1.0)
    neg = np.linalg.det(bones[..., :3]) < 0
    assert (np.prod(trs.parent_s, axis=-1)[neg] < 0).all()


def test_chains_are_continuous_across_frames() -> None:
    for reflect in (False, True):
        bones = _smooth_bones(reflect=reflect)
        trs = decompose_clip(bones, bones[0])
        np.testing.assert_allclose(compose(trs), bones, atol=1e-12)
        for q in (trs.parent_q, trs.child_q):
            dots = np.einsum("tkc,tkc->tk", q[1:], q[:-1])
            assert (dots > 0).all()  # same hemisphere: slerp takes the short way
            step = np.degrees(2 * np.arccos(np.clip(dots, -1, 1)))
            assert step.max() < 6.0, step.max()  # the bones turn 3 degrees a frame
        assert np.abs(np.diff(trs.parent_s, axis=0)).max() < 0.05  # no swapped or flipped axis
