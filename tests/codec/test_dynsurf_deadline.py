"""The dynsurf codec keeps a wall-clock deadline (`FitConfig.deadline`) inside its long work:
between the solves of a sweep (a cut sweep is dropped, the best finished one kept) and in
the max-error latent growth (cut: the sizes checked so far, said in fit_info and once on
stderr). Regression (issue 16): the demo's model stage took 193 s of a 45 s budget on a
loaded machine, because a sweep and the max-error scan could not be cut short. Without a
deadline, or with one that is never reached, the fit is exactly as before."""

from __future__ import annotations

import time

import numpy as np
import pytest

import dynsurf.codec.skin.codec as dynsurf_mod
import dynsurf.codec.skin.max_error as max_error_mod
from dynsurf.codec.base import FitConfig
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.codec.skin.max_error import cut_dim as _cut_dim
from dynsurf.codec.skin.reserve import FinishReserve
from tests.synthetic import synthetic_capture

OPTS = {"bones": 16, "target": 0.005, "max_error": 0.02, "min_ratio": 0, "corrective": 0}


@pytest.fixture(scope="module")
def capture() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """40 synthetic frames (1/3 of the vertices) with a thin flapping part, so the max-error
    target needs a larger latent than the RMS target: (train, val, faces)."""
    v, f = synthetic_capture("pdance", slice(0, 40))
    v = v[:, ::3] - v[:, ::3].mean(axis=1, keepdims=True)
    diag = float(np.linalg.norm(v.reshape(-1, 3).max(0) - v.reshape(-1, 3).min(0)))
    tip = np.argsort(-v[0, :, 1])[: max(8, v.shape[1] // 100)]
    t = 2 * np.pi * np.arange(len(v), dtype=np.float64) / 40
    flap = np.stack([np.sin(1.3 * t), np.cos(0.7 * t), np.sin(2.1 * t + 1)], axis=1)
    v = v.copy()
    v[:, tip] += (0.025 * diag * flap)[:, None, :].astype(np.float32)
    held = np.arange(40) % 5 == 2
    return v[~held], v[held], f


def _fit(capture, **kw) -> DynsurfCodec:
    train, val, faces = capture
    cfg = FitConfig(latent_dim=31, seed=0, options=dict(OPTS), **kw)
    return DynsurfCodec.fit(train, val, faces, cfg)


def test_a_past_deadline_ends_with_a_valid_model_that_says_the_budget_cut_it(capture, capsys):
    train, val, _ = capture
    c = _fit(capture, epochs=3, deadline=time.monotonic() - 1.0)
    info = c.fit_info
    assert info["stopped"] == "minutes" and info["sweeps"] == 0
    assert info["max_error_cut"] is True and "max_error_met" not in info
    assert info["refit_cut"] is True  # no time to refit the rest to the quantised weights
    assert c.latent_dim == info["latent_dim_rms"]  # the RMS choice, not grown
    z = c.encode(val)
    out = c.decode(z)
    assert out.shape == val.shape and np.isfinite(out).all()
    mean_err = np.linalg.norm(val - train.mean(0), axis=-1).mean()
    assert np.linalg.norm(out - val, axis=-1).mean() < mean_err
    err = capsys.readouterr().err
    assert err.count("the time budget cut the max-error") == 1


@pytest.mark.slow
def test_a_deadline_never_reached_changes_nothing(capture):
    """The scan runs in steps under a deadline; the sizes' errors do not depend on them."""
    plain = _fit(capture, epochs=1)
    late = _fit(capture, epochs=1, deadline=time.monotonic() + 3600.0)
    assert plain.latent_dim > plain.fit_info["latent_dim_rms"]  # the max-error growth ran
    assert "max_error_cut" not in late.fit_info
    a, b = plain._arrays(), late._arrays()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    drop = ("elapsed_s", "history")
    fa = {k: v for k, v in plain.fit_info.items() if k not in drop}
    fb = {k: v for k, v in late.fit_info.items() if k not in drop}
    assert fa.keys() == fb.keys()
    # a deadline also runs BLAS on one thread (`reserve.deadline_threads`), so the errors'
    # float reductions may differ in the last bits (max_error_fit did, by one ulp)
    for k in fa:
        assert fa[k] == (pytest.approx(fb[k], rel=1e-12) if isinstance(fb[k], float)
                         else fb[k]), k


@pytest.mark.slow
def test_a_deadline_inside_a_sweep_drops_that_sweep(capture, monkeypatch):
    """The deadline passes after the first solve of the second sweep: the model is the
    first sweep's skin, exactly (a one-sweep fit with the same latent choice)."""
    reads = {"n": 0}

    def past(deadline: float | None, ahead: float = 0.0) -> bool:  # read in order: 6th inside
        reads["n"] += 1  # sweep 2 (1-4: sweep 1's start and its three checks)
        return deadline is not None and reads["n"] >= 6

    monkeypatch.setattr(dynsurf_mod, "past", past)  # the finalising's check
    monkeypatch.setattr(max_error_mod, "past", past)  # the max-error scan's
    # the sweeps ask the reserve whether a step and the finishing work still fit
    # (the finishing work's own check, no kinds, is left true: the rest refit runs)
    monkeypatch.setattr(FinishReserve, "may_start",
                        lambda self, *kinds: not kinds or not past(self.deadline))
    cut = _fit(capture, epochs=3, deadline=0.0)
    monkeypatch.undo()
    assert cut.fit_info["sweeps"] == 1 and cut.fit_info["stopped"] == "minutes"
    assert cut.fit_info["max_error_cut"] is True
    one = DynsurfCodec.fit(capture[0], capture[1], capture[2], FitConfig(
        latent_dim=31, seed=0, epochs=1, options={**OPTS, "max_error": 0}))
    a, b = cut._arrays(), one._arrays()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_a_cut_scan_keeps_what_it_checked() -> None:
    checked = np.array([4, 8, 12])
    stats = np.array([[0.5, 0.2, 0.1], [9, 3, 1], [5, 2, 1]], dtype=np.float64)

    def bytes_at(d: int) -> int:
        return 100 + 10 * d

    d, corr, info = _cut_dim(checked, stats, 2, 10, 0.3, 10.0, 1000, bytes_at)
    assert (d, corr) == (8, False)  # the smallest checked size within the limit
    assert info["max_error_met"] and info["max_error_fit"] == pytest.approx(0.02)
    assert info["max_error_cut"] and info["ratio_fit"] == pytest.approx(1000 / 180)
    d, _, info = _cut_dim(checked, stats, 2, 10, 0.05, 10.0, 1000, bytes_at)
    assert d == 12 and not info["max_error_met"]  # none within it: the largest checked
    d, _, info = _cut_dim(checked[:0], stats[:, :0], 2, 10, 0.05, 10.0, 1000, bytes_at)
    assert d == 2 and "max_error_fit" not in info  # none checked: the RMS choice
