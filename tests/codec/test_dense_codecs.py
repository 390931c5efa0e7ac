"""paper (VAE) and ae codecs: they learn, their sizes are honest, the paper's shape."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dynsurf.codec.arrays import OVERHEAD_PER_ARRAY
from dynsurf.codec.base import FitConfig
from dynsurf.codec.dense.ae import AECodec
from dynsurf.codec.dense.network import DenseAutoencoder
from dynsurf.codec.dense.paper import PaperVAECodec
from dynsurf.errors import InputError
from tests.conftest import load_capture
from tests.synthetic import synthetic_capture

SMALL = {"optimizer": "adam", "hidden": "64,32", "batch_size": 8}


@pytest.fixture(scope="module", params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def frames(request):
    """48 frames of chickenCrossing: the real capture (skipped without it) or its stand-in."""
    load = load_capture if request.param == "real" else synthetic_capture
    v, f = load("chickenCrossing", slice(0, 48))
    c = v - v.mean(axis=1, keepdims=True)
    return c[::2], c[1::2], f  # train, validation (interleaved), faces


def mean_shape_error(train, frames):
    return np.linalg.norm(frames - train.mean(axis=0), axis=-1).mean()


@pytest.mark.slow
@pytest.mark.parametrize("cls", [AECodec, PaperVAECodec])
def test_training_beats_the_mean_shape(frames, cls, request):
    torch.set_num_threads(1)
    tr, va, f = frames
    # the synthetic stand-in is a smaller mesh: the VAE needs more (cheap) epochs there
    epochs = 30 if request.node.callspec.params["frames"] == "real" else 60
    codec = cls.fit(tr, va, f, FitConfig(latent_dim=8, epochs=epochs, seed=0, device="cpu",
                                         options=SMALL))
    err = np.linalg.norm(codec.decode(codec.encode(va)) - va, axis=-1).mean()
    # measured: ~0.19 (ae), ~0.25 (paper) on the capture; 0.09, 0.21 on the stand-in
    assert err < 0.6 * mean_shape_error(tr, va)
    assert codec.fit_info["best_epoch"] >= 1
    assert codec.encode(va).shape == (len(va), 8)


def test_paper_decoder_size_matches_table_2():
    """Widths (300, 128) reproduce the paper's decoder sizes (Table 2, MB = 1e6 bytes)."""
    for verts, mb in ((3431, 12.6), (2475, 9.2), (5002, 18.3)):
        net = DenseAutoencoder(3 * verts, 128, (300, 128), variational=True)
        codec = PaperVAECodec(net, np.zeros(3 * verts, np.float32), 1.0, {"dtype": "float32"})
        params_bytes = sum(p.numel() * 4 for p in net.decoder.parameters())
        assert abs(params_bytes / 1e6 - mb) < 0.1
        # nbytes adds only the stored mean shape and scale
        assert codec.nbytes() == params_bytes + 3 * verts * 4 + 4


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test_nbytes_matches_files_and_reload_is_exact(frames, tmp_path, dtype):
    tr, va, f = frames
    codec = AECodec.fit(tr, None, f, FitConfig(latent_dim=4, epochs=2, device="cpu",
                                               options={**SMALL, "dtype": dtype}))
    codec.save(tmp_path)
    on_disk = (tmp_path / "decoder.npz").stat().st_size
    n_arrays = 6 + 2  # three (weight, bias) layers, mean, scale
    assert codec.nbytes() <= on_disk <= codec.nbytes() + n_arrays * OVERHEAD_PER_ARRAY
    back = AECodec.load(tmp_path)
    z = codec.encode(va[:4])
    np.testing.assert_array_equal(back.encode(va[:4]), z)
    np.testing.assert_array_equal(back.decode(z), codec.decode(z))


def test_unknown_option_is_a_clear_error(frames):
    tr, va, f = frames
    with pytest.raises(InputError, match="unknown option"):
        AECodec.fit(tr, va, f, FitConfig(latent_dim=4, epochs=1, options={"lrr": 1}))
