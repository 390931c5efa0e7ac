"""The shared training loop: determinism, resume = uninterrupted, Ctrl-C keeps the best."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dynsurf.codec.base import FitConfig
from dynsurf.codec.dense.paper import PaperVAECodec
from dynsurf.errors import InputError
from tests.conftest import load_capture
from tests.synthetic import synthetic_capture

OPTS = {"optimizer": "adam", "hidden": "32,16", "batch_size": 8}


@pytest.fixture(scope="module", params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def frames(request):
    """36 frames of chickenCrossing: the real capture (skipped without it) or its stand-in."""
    torch.set_num_threads(1)
    load = load_capture if request.param == "real" else synthetic_capture
    v, f = load("chickenCrossing", slice(0, 36))
    c = v - v.mean(axis=1, keepdims=True)
    return c[::3], c[1::3], f


def weights(codec) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for p in codec.net.parameters()])


def fit(frames, **kw):
    tr, va, f = frames
    cfg = FitConfig(latent_dim=4, seed=kw.pop("seed", 0), device="cpu",
                    options={**OPTS, **kw.pop("options", {})}, **kw)
    return PaperVAECodec.fit(tr, va, f, cfg, kw.get("progress"))


def test_same_seed_same_weights_other_seed_other_weights(frames):
    a, b, c = fit(frames, epochs=3), fit(frames, epochs=3), fit(frames, epochs=3, seed=1)
    np.testing.assert_array_equal(weights(a), weights(b))
    assert not np.array_equal(weights(a), weights(c))


def test_resume_gives_the_same_model_as_training_straight_through(frames, tmp_path):
    ck = tmp_path / "run.ckpt"
    straight = fit(frames, epochs=6, options={"patience": 0})
    first = fit(frames, epochs=3, checkpoint=ck, options={"patience": 0})
    assert ck.is_file() and first.fit_info["resumed_from_epoch"] is None
    resumed = fit(frames, epochs=6, checkpoint=ck, resume=True, options={"patience": 0})
    assert resumed.fit_info["resumed_from_epoch"] == 3
    assert resumed.fit_info["best_epoch"] == straight.fit_info["best_epoch"]
    np.testing.assert_array_equal(weights(resumed), weights(straight))


def test_resume_refuses_a_checkpoint_of_another_run(frames, tmp_path):
    ck = tmp_path / "run.ckpt"
    fit(frames, epochs=1, checkpoint=ck)
    with pytest.raises(InputError, match="different run"):
        fit(frames, epochs=2, checkpoint=ck, resume=True, seed=5)


def test_ctrl_c_returns_the_best_model_so_far(frames, tmp_path):
    tr, va, f = frames
    seen = []

    def progress(rec):
        seen.append(rec)
        if rec["epoch"] == 4:
            raise KeyboardInterrupt

    ck = tmp_path / "run.ckpt"
    cfg = FitConfig(latent_dim=4, epochs=50, device="cpu", checkpoint=ck, options=OPTS)
    codec = PaperVAECodec.fit(tr, va, f, cfg, progress)
    assert codec.fit_info["interrupted"] and codec.fit_info["stopped"] == "interrupted"
    best = min(seen, key=lambda r: r["val_error"])
    assert codec.fit_info["best_epoch"] == best["epoch"]
    err = np.linalg.norm(codec.decode(codec.encode(va)) - va, axis=-1).mean()
    assert err == pytest.approx(best["val_error"], rel=1e-4)
    assert ck.is_file()  # the interrupted run can be resumed


@pytest.mark.slow
def test_minutes_budget_stops_training(frames):
    codec = fit(frames, minutes=0.02, epochs=100_000)
    assert codec.fit_info["stopped"] == "minutes"
    assert 1.0 <= codec.fit_info["elapsed_s"] < 10.0
