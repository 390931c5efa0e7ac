"""The rotation-aware blend (codec/bone_blend.py, DynsurfCodec.decode_mix): exact at weights
0/1, rigid parts keep their length between distant poses, and the maths' building blocks."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.codec.base import Codec, FitConfig
from dynsurf.codec.bone_blend import (
    bone_pivots,
    closest_rotation,
    mix_bones,
    quaternion_to_rotation,
    rotation_stretch,
    rotation_to_quaternion,
)
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.errors import InputError

pytestmark = pytest.mark.slow


def _rotation(axis: np.ndarray | list[float], angle: float) -> np.ndarray:
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _arm(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An 'arm' of two thin boxes along x: the upper part [0, 1.2] still, the forearm
    [1.2, 2] turning about the elbow (1.2, 0, 0) around z by each angle. (T, N, 3) frames,
    faces."""
    xs = np.linspace(0.0, 2.0, 41)
    ring = np.array([[0.0, -0.04, -0.04], [0.0, 0.04, -0.04], [0.0, 0.04, 0.04],
                     [0.0, -0.04, 0.04]])
    rest = np.concatenate([ring + [x, 0.0, 0.0] for x in xs])
    faces = []
    for i in range(len(xs) - 1):
        for j in range(4):
            a, b = 4 * i + j, 4 * i + (j + 1) % 4
            faces += [[a, b, b + 4], [a, b + 4, a + 4]]
    frames = []
    elbow = np.array([1.2, 0.0, 0.0])
    fore = rest[:, 0] > 1.2 + 1e-9
    for th in angles:
        v = rest.copy()
        v[fore] = (v[fore] - elbow) @ _rotation([0, 0, 1], th).T + elbow
        frames.append(v)
    return np.asarray(frames, np.float32), np.asarray(faces, np.int64)


@pytest.fixture(scope="module")
def arm() -> tuple[DynsurfCodec, np.ndarray, np.ndarray]:
    frames, faces = _arm(np.radians(np.linspace(0.0, 150.0, 16)))
    codec = DynsurfCodec.fit(frames, None, faces, FitConfig(
        latent_dim=8, epochs=4, seed=0, options={"bones": 2, "weights": 2, "target": 0}))
    return codec, frames, np.asarray(codec.encode(frames), np.float32)


def test_rotation_stretch_recomposes_and_stays_a_rotation_through_reflections():
    rng = np.random.default_rng(0)
    L = rng.normal(size=(50, 3, 3))
    L[:5] *= -1.0  # some reflections
    shape = np.diag([1.0, 0.5, 0.01])  # a flat bone: its third direction barely matters
    R, S = rotation_stretch(L, shape)
    assert np.allclose(R @ S, L, atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)
    # a rotation is its own nearest rotation; a flat direction's sign does not flip it
    rot = np.stack([_rotation(a, 0.7) for a in rng.normal(size=(5, 3))])
    assert np.allclose(closest_rotation(rot), rot, atol=1e-12)
    flip = np.diag([1.0, 1.0, -1.0])
    assert np.allclose(rotation_stretch(rot @ flip, shape)[0], rot, atol=1e-3)


def test_quaternions_round_trip_every_branch():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(40, 3))
    angles = np.concatenate([rng.uniform(0, np.pi, 36), [np.pi, np.pi - 1e-9, 0.0, 1e-9]])
    R = np.stack([_rotation(a, t) for a, t in zip(axes, angles, strict=True)])
    q = rotation_to_quaternion(R)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(quaternion_to_rotation(q), R, atol=1e-12)


def test_mix_bones_at_weights_one_and_zero_gives_each_bone_back():
    rng = np.random.default_rng(2)
    rest = rng.normal(size=(30, 3))
    A = rng.normal(size=(1, 2, 3, 3, 4))
    piv = bone_pivots(rest, rng.integers(0, 3, size=(30, 2)), np.full((30, 2), 0.5), 3)
    for j in (0, 1):
        w = np.eye(2)[j][None]
        assert np.allclose(mix_bones(A, w, piv)[0], A[0, j], atol=1e-10)


def test_decode_mix_reproduces_captured_frames_at_weights_zero_and_one(arm):
    codec, _, z = arm
    pair = np.stack([z[[2, 13]], z[[13, 2]]])
    got = codec.decode_mix(pair, np.array([[1.0, 0.0], [0.0, 1.0]]))
    want = codec.decode(z[[2, 2]])
    assert np.abs(got - want).max() <= 1e-5 * 2.0  # float32 rounding of a 2-unit arm
    single = codec.decode_mix(z[[5, 9]], np.array([0.0, 1.0]))
    assert np.abs(single - codec.decode(z[9])).max() <= 1e-5 * 2.0


def test_rotating_forearm_blended_halfway_keeps_its_length_and_its_elbow(arm):
    codec, frames, z = arm
    pair = z[[0, 15]][None]  # 0 and 150 degrees
    half = np.array([[0.5, 0.5]])
    fore = frames[0][:, 0] > 1.2 + 1e-9
    tip = int(np.argmax(frames[0][:, 0]))
    elbow = np.array([1.2, 0.0, 0.0])

    def forearm_length(v: np.ndarray) -> float:
        return float(np.linalg.norm(v[tip] - elbow))

    bone = codec.decode_mix(pair, half)[0]
    lerp = Codec.decode_mix(codec, pair, half)[0]
    # half-way is the arm at 75 degrees: the tip on the circle about the elbow
    assert forearm_length(bone) == pytest.approx(0.8, abs=0.02)
    truth = _arm(np.radians([75.0]))[0][0]
    assert np.abs(bone[fore] - truth[fore]).max() < 0.05
    # the vertex lerp cuts the chord: the forearm shrinks to cos(75 deg) of its length
    assert forearm_length(lerp) < 0.3 * 0.8


def test_decode_mix_rejects_bad_shapes_and_weights(arm):
    codec, _, z = arm
    with pytest.raises(InputError, match="latents"):
        codec.decode_mix(z[:2], np.array([1.0]))
    with pytest.raises(InputError, match="sum to 1"):
        codec.decode_mix(z[:2], np.array([0.7, 0.7]))
