"""The sparse corrective: compactly supported weights keyed by stored latents, the stored
form checked on load (an untrusted file)."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.codec.corrective import Corrective, build_corrective, corrective_bytes


def _latents(T: int = 30, d: int = 6, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((T, d)).astype(np.float32)


def _built() -> tuple[np.ndarray, Corrective, list[tuple[int, np.ndarray, np.ndarray]]]:
    z = _latents()
    rng = np.random.default_rng(1)
    entries = [(t, np.sort(rng.choice(50, size=3 + t % 4, replace=False)),
                rng.standard_normal((3 + t % 4, 3)) * 0.01) for t in (2, 7, 8, 20)]
    corr = build_corrective(z, entries)
    assert corr is not None
    return z, corr, entries


def test_each_stored_latent_gets_exactly_its_own_residuals():
    z, corr, entries = _built()
    frames = np.zeros((len(z), 50, 3), np.float32)
    corr.add_to(z, frames)
    want = np.zeros_like(frames)
    for t, v, r in entries:
        want[t, v] = r
    np.testing.assert_allclose(frames, want, atol=corr.step)  # int8 rounding only
    W = corr.weights(z)
    assert set(np.unique(W)) <= {0.0, 1.0}  # stored latents: full weight or none


def test_weights_fade_smoothly_along_a_latent_path():
    z, corr, _ = _built()
    t = np.linspace(0, 1, 201)[:, None]
    path = (1 - t) * z[2] + t * z[3]
    w = corr.weights(path)[:, 0]
    assert w[0] == 1.0 and w[-1] == 0.0
    assert np.all(np.diff(w) <= 1e-12)  # monotone away from the key
    assert np.max(np.abs(np.diff(w))) < 0.1  # no jump


def test_bytes_are_as_estimated_and_arrays_round_trip():
    z, corr, entries = _built()
    n_entries = sum(len(v) for _, v, _ in entries)
    assert corr.nbytes() == corrective_bytes(n_entries, 4, z.shape[1], 50)
    back = Corrective.from_arrays(corr.arrays())
    np.testing.assert_array_equal(back.weights(z), corr.weights(z))
    assert corr.arrays()["corr_keys"].dtype == np.float16  # these keys are far apart


def test_nothing_to_correct_is_none():
    assert build_corrective(_latents(), [(3, np.zeros(0, np.int64), np.zeros((0, 3)))]) is None


@pytest.mark.parametrize("bad", ["offsets", "radius", "shape", "keys", "delta_dtype"])
def test_malformed_arrays_are_rejected(bad):
    _, corr, _ = _built()
    a = dict(corr.arrays())
    if bad == "offsets":
        a["corr_offsets"] = a["corr_offsets"][::-1].copy()
    elif bad == "radius":
        a["corr_radius"] = -a["corr_radius"]
    elif bad == "shape":
        a["corr_delta_q"] = a["corr_delta_q"][:-1]
    elif bad == "keys":
        a["corr_keys"] = a["corr_keys"].astype(np.float64)
    else:  # int16 residuals would wrap around in a cast to int8
        a["corr_delta_q"] = a["corr_delta_q"].astype(np.int16) * 300
    with pytest.raises(ValueError):
        Corrective.from_arrays(a)


def test_out_of_range_vertices_are_rejected():
    _, corr, _ = _built()
    with pytest.raises(ValueError, match="vertex indices"):
        corr.check(num_vertices=10, latent_dim=6)
    with pytest.raises(ValueError, match="components"):
        corr.check(num_vertices=50, latent_dim=5)


def test_a_held_pose_keeps_full_weight_when_re_encoded():
    """Regression (chickenCrossing): two stored latents 7e-6 apart at |z| = 34 (a held
    pose) gave the key a radius of 3.6e-6, and the frame re-encoded in another batch (its
    latent 7e-6 off) lost its correction (weight 0.03, max 1.025 %). Latents that close are
    one pose: the radius comes from the next distinct pose."""
    z = _latents() * 14.0
    z[5] = z[4] + 7e-6 / np.sqrt(z.shape[1])
    corr = build_corrective(z, [(4, np.array([1, 2]), np.full((2, 3), 0.01)),
                                (5, np.array([1, 2]), np.full((2, 3), 0.01))])
    assert corr is not None and corr.frames == 1  # one key for the held pose
    moved = z[4:6] + 1e-5 / np.sqrt(z.shape[1])
    np.testing.assert_array_equal(corr.weights(moved)[:, 0], [1.0, 1.0])
    assert np.all(corr.weights(z[[0, 1, 2, 3, 6, 7]]) == 0.0)
