"""The exportable decoder structure reproduces each codec's own decode (what deploy relies on)."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.codec.pca import PCACodec
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.codec.structure import (
    LinearStructure,
    NotExportableError,
    SkinStructure,
    decoder_structure,
)


def _frames(seed: int = 0, T: int = 24, N: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic bending strip: two rigid halves rotating against each other, plus noise."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-1, 1, N)
    base = np.stack([x, 0.1 * rng.standard_normal(N), 0.1 * rng.standard_normal(N)], axis=1)
    frames = []
    for t in range(T):
        a = 0.8 * np.sin(2 * np.pi * t / T)
        c, s = np.cos(a * (x > 0)), np.sin(a * (x > 0))
        p = base.copy()
        p[:, 0], p[:, 1] = c * base[:, 0] - s * base[:, 1], s * base[:, 0] + c * base[:, 1]
        frames.append(p)
    faces = np.array([[i, i + 1, i + 2] for i in range(N - 2)], np.int32)
    return np.asarray(frames, np.float32), faces


def _diag(v: np.ndarray) -> float:
    return float(np.linalg.norm(v.reshape(-1, 3).max(0) - v.reshape(-1, 3).min(0)))


def test_skin_structure_matches_decode() -> None:
    frames, faces = _frames()
    cfg = FitConfig(latent_dim=6, epochs=2, seed=0, options={"bones": 4, "target": 0})
    codec = DynsurfCodec.fit(frames, None, faces, cfg)
    s = decoder_structure(codec)
    assert isinstance(s, SkinStructure)
    assert s.x0.shape == (4, 3, 4) and s.basis.shape == (6, 4, 3, 4)
    np.testing.assert_allclose(s.weight.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(s.weight * 255, np.rint(s.weight * 255), atol=1e-4)
    z = codec.encode(frames)
    err = np.abs(s.decode(z) - codec.decode(z)).max()
    assert err < 1e-5 * _diag(frames)
    # bones of one latent equal the batched form
    np.testing.assert_allclose(s.bones(z[3]), s.bones(z)[3])


def test_linear_structure_matches_decode() -> None:
    frames, faces = _frames(1)
    codec = PCACodec.fit(frames, None, faces, FitConfig(latent_dim=5))
    s = decoder_structure(codec)
    assert isinstance(s, LinearStructure) and s.latent_dim == 5
    z = codec.encode(frames)
    assert np.abs(s.decode(z) - codec.decode(z)).max() < 1e-5 * _diag(frames)


def test_dense_codec_is_refused_naming_exportable_ones() -> None:
    class Net:
        name = "ae"

    with pytest.raises(NotExportableError, match="exportable codecs: dynsurf, pca"):
        decoder_structure(Net())
