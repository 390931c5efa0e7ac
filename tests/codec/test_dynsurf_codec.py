"""The dynsurf codec on a small real slice (pdance): quality, I/O, determinism, interruption."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.cluster import SerialRunner
from dynsurf.codec.arrays import OVERHEAD_PER_ARRAY
from dynsurf.codec.base import FitConfig
from dynsurf.codec.frames import FrameView
from dynsurf.codec.skin.codec import DynsurfCodec, auto_bones
from dynsurf.codec.skin.decompose import solve_bones, vertex_max_errors
from dynsurf.codec.skin.linear import quantise_weights
from dynsurf.codec.skin.passes import LocalFrames, MappedFrames
from dynsurf.errors import InputError
from tests.conftest import load_capture
from tests.synthetic import synthetic_capture


def _centred(v: np.ndarray) -> np.ndarray:
    return v - v.mean(axis=1, keepdims=True)


@pytest.fixture(scope="module", params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def pdance(request: pytest.FixtureRequest
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """40 frames of pdance (the real capture, skipped without it, or its synthetic stand-in):
    every 5th frame held out (train, val, all, faces)."""
    load = load_capture if request.param == "real" else synthetic_capture
    v, f = load("pdance", slice(0, 40))
    v = _centred(v)
    held = np.arange(40) % 5 == 2
    return v[~held], v[held], v, f


@pytest.fixture(scope="module")
def codec(pdance) -> DynsurfCodec:
    train, val, _, faces = pdance
    cfg = FitConfig(latent_dim=16, epochs=3, seed=1, options={"bones": 16, "target": 0})
    return DynsurfCodec.fit(train, val, faces, cfg)


def _mean_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).mean())


def test_fit_beats_mean_shape_on_train_and_held_out(pdance, codec):
    train, val, _, _ = pdance
    mean_shape = train.mean(axis=0)
    for frames in (train, val):
        baseline = _mean_err(frames, mean_shape[None])
        rec = codec.decode(codec.encode(frames))
        assert _mean_err(rec, frames) < 0.1 * baseline


def test_shapes_dtypes_and_single_frame_path(pdance, codec):
    _, _, allv, _ = pdance
    z = codec.encode(allv[:5])
    assert z.shape == (5, codec.latent_dim) and z.dtype == np.float32
    out = codec.decode(z)
    assert out.shape == (5, codec.num_vertices, 3) and out.dtype == np.float32
    single = codec.decode(z[2])
    assert single.shape == (codec.num_vertices, 3) and single.dtype == np.float32
    np.testing.assert_allclose(single, out[2], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(codec.encode(allv[2]), z[2], rtol=1e-4, atol=1e-4)
    assert codec.latent_dim == 16 and codec.num_vertices == allv.shape[1]


def test_save_load_round_trip_and_honest_nbytes(pdance, codec, tmp_path):
    _, _, allv, _ = pdance
    codec.save(tmp_path)
    back = DynsurfCodec.load(tmp_path)
    z = codec.encode(allv)
    np.testing.assert_array_equal(back.decode(z), codec.decode(z))
    assert back.nbytes() == codec.nbytes()
    on_disk = (tmp_path / "decoder.npz").stat().st_size
    n_arrays = 7
    assert codec.nbytes() <= on_disk <= codec.nbytes() + n_arrays * OVERHEAD_PER_ARRAY
    # per-vertex data is a few bytes: far below a PCA basis of the same latent size
    assert codec.nbytes() < 0.25 * (codec.latent_dim * codec.num_vertices * 3 * 2)


@pytest.mark.slow
def test_deterministic_for_a_seed(pdance):
    train, _, _, faces = pdance
    cfg = FitConfig(latent_dim=8, epochs=1, seed=3, options={"bones": 12, "target": 0})
    a = DynsurfCodec.fit(train[:16], None, faces, cfg)
    b = DynsurfCodec.fit(train[:16], None, faces, cfg)
    for key, arr in a._arrays().items():
        np.testing.assert_array_equal(arr, b._arrays()[key], err_msg=key)


@pytest.mark.slow
def test_keyboard_interrupt_returns_usable_codec(pdance):
    train, val, _, faces = pdance
    seen: list[int] = []

    def progress(rec):
        seen.append(rec["epoch"])
        if rec.get("stage") == "skin" and rec["epoch"] == 1:
            raise KeyboardInterrupt

    cfg = FitConfig(latent_dim=8, epochs=5, seed=0, options={"bones": 12, "target": 0})
    c = DynsurfCodec.fit(train, val, faces, cfg, progress=progress)
    assert c.fit_info["stopped"] == "interrupted" and c.fit_info["sweeps"] == 1
    baseline = _mean_err(val, train.mean(axis=0)[None])
    assert _mean_err(c.decode(c.encode(val)), val) < 0.2 * baseline


@pytest.mark.slow
def test_checkpoint_resume_continues_the_count(pdance, tmp_path):
    train, _, _, faces = pdance
    ck = tmp_path / "ck.npz"
    opts = {"bones": 12, "target": 0}
    first = DynsurfCodec.fit(
        train[:16], None, faces, FitConfig(latent_dim=8, epochs=1, checkpoint=ck, options=opts)
    )
    assert ck.is_file() and first.fit_info["sweeps"] == 1
    resumed = DynsurfCodec.fit(
        train[:16], None, faces,
        FitConfig(latent_dim=8, epochs=2, checkpoint=ck, resume=True, options=opts),
    )
    straight = DynsurfCodec.fit(
        train[:16], None, faces, FitConfig(latent_dim=8, epochs=2, options=opts)
    )
    assert resumed.fit_info["sweeps"] == 2 and len(resumed.fit_info["history"]) == 3
    assert resumed.fit_info["history"][-1]["stage"] == "final"
    z = straight.encode(train[:16])
    np.testing.assert_allclose(resumed.decode(z), straight.decode(z), atol=1e-5)
    with pytest.raises(InputError):  # a checkpoint of another run is refused, not reused
        DynsurfCodec.fit(
            train[:12], None, faces,
            FitConfig(latent_dim=8, epochs=2, checkpoint=ck, resume=True, options=opts),
        )


def test_midpoint_of_latents_is_closer_than_the_nearer_endpoint(pdance, codec):
    _, _, allv, _ = pdance
    z = codec.encode(allv)
    mid = codec.decode((z[:-2] + z[2:]) / 2)
    mid_err = np.linalg.norm(mid - allv[1:-1], axis=-1).mean(axis=1)
    ends = codec.decode(z)
    end_err = np.minimum(
        np.linalg.norm(ends[:-2] - allv[1:-1], axis=-1).mean(axis=1),
        np.linalg.norm(ends[2:] - allv[1:-1], axis=-1).mean(axis=1),
    )
    assert np.mean(mid_err < end_err) > 0.9


@pytest.mark.slow
def test_automatic_latent_size_stays_within_request(pdance):
    train, _, _, faces = pdance
    cfg = FitConfig(latent_dim=20, epochs=1, options={"bones": 12, "target": 0.01, "slack": 1})
    c = DynsurfCodec.fit(train[:16], None, faces, cfg)
    assert 1 <= c.latent_dim < 15  # a loose 1% target needs far fewer than the 15 possible


def test_bad_input_names_the_frame_and_options(pdance):
    train, _, _, faces = pdance
    bad = train[:6].copy()
    bad[4, 10, 1] = np.nan
    with pytest.raises(InputError, match="frame 4"):
        DynsurfCodec.fit(bad, None, faces, FitConfig(latent_dim=4, epochs=1))
    with pytest.raises(InputError, match="unknown option"):
        DynsurfCodec.fit(train[:6], None, faces, FitConfig(options={"colour": 1}))


def test_weight_quantisation_sums_to_one_exactly():
    rng = np.random.default_rng(0)
    w = rng.random((500, 4)) ** 3
    q = quantise_weights(w)
    assert q.dtype == np.uint8 and (q.astype(int).sum(axis=1) == 255).all()
    assert np.abs(q / 255.0 - w / w.sum(1, keepdims=True)).max() <= 1.0 / 255 + 1e-12


def test_auto_bones_grows_with_size_within_bounds():
    sizes = [100, 3030, 9971, 13718, 200_000]
    ks = [auto_bones(n, 140) for n in sizes]
    assert ks == sorted(ks) and ks[0] <= 100 // 8 and ks[1] >= 16 and ks[-1] == 64
    assert auto_bones(3030, 140) < auto_bones(3030, 800) <= 64  # long captures get more


def test_tiny_capture_fits_and_round_trips(pdance, tmp_path):
    """Few frames and few vertices (real ones): automatic bones and latent stay valid."""
    train, _, _, faces = pdance
    small = np.ascontiguousarray(train[:3, :60])
    c = DynsurfCodec.fit(small, None, faces, FitConfig(latent_dim=128, epochs=2))
    assert c.num_vertices == 60 and 1 <= c.latent_dim <= 2 and c.num_bones <= 60 // 8
    rec = c.decode(c.encode(small))
    assert _mean_err(rec, small) < 0.5 * _mean_err(small, small.mean(0)[None])
    c.save(tmp_path)
    np.testing.assert_array_equal(DynsurfCodec.load(tmp_path).decode(c.encode(small)), rec)



def test_bones_then_skin_is_decode(codec: DynsurfCodec, pdance) -> None:
    """The bone-space API the blends and exporters build on reproduces decode, per frame and
    batched, and agrees with the exported structure's reference maths."""
    _, _, v, _ = pdance
    z = codec.encode(v[:6])
    A = codec.bones(z)
    assert A.shape == (6, codec.num_bones, 3, 4) and A.dtype == np.float32
    scale = float(np.abs(v).max())
    np.testing.assert_allclose(codec.skin(A), codec.decode(z), atol=1e-4 * scale)
    np.testing.assert_allclose(codec.skin(codec.bones(z[2])), codec.decode(z[2]), atol=1e-4 * scale)
    ref = codec.decoder_structure().bones(z)
    np.testing.assert_allclose(A, ref, atol=1e-5 * scale)
    with pytest.raises(InputError, match="bones must be"):
        codec.skin(A[:, :-1])


def _with_thin_part(v: np.ndarray) -> np.ndarray:
    """The capture plus a thin part: the top 1 % of the vertices flap on their own (two
    frequencies, 2.5 % of the diagonal), little energy but a large worst-case error."""
    out = v.copy()
    diag = float(np.linalg.norm(v.reshape(-1, 3).max(0) - v.reshape(-1, 3).min(0)))
    tip = np.argsort(-v[0, :, 1])[: max(8, v.shape[1] // 100)]
    t = 2 * np.pi * np.arange(len(v), dtype=np.float64) / 40
    flap = np.stack([np.sin(1.3 * t), np.cos(0.7 * t), np.sin(2.1 * t + 1)], axis=1)
    out[:, tip] += (0.025 * diag * flap)[:, None, :].astype(np.float32)
    return out


def _worst_pct(codec: DynsurfCodec, frames: np.ndarray) -> float:
    diag = float(np.linalg.norm(frames.reshape(-1, 3).max(0) - frames.reshape(-1, 3).min(0)))
    err = np.linalg.norm(codec.decode(codec.encode(frames)) - frames, axis=-1)
    return float(err.max()) / diag


@pytest.mark.slow
def test_max_error_option_bounds_the_worst_vertex(pdance):
    """A loose RMS target alone leaves the thin part's error large; `max_error` grows the
    latent until the worst vertex of the checked frames is within it; validation frames,
    when given, are part of the check."""
    train, val, _, faces = pdance
    train, val = _with_thin_part(train[:, ::3]), _with_thin_part(val[:, ::3])  # fast: 1/3
    base = {"bones": 16, "target": 0.005, "min_ratio": 0, "corrective": 1}
    cfg = FitConfig(latent_dim=31, epochs=1, seed=0, options={**base, "max_error": 0})
    loose = DynsurfCodec.fit(train, None, faces, cfg)
    assert _worst_pct(loose, train) > 0.02  # the case is hard without the option
    cfg = FitConfig(latent_dim=31, epochs=1, seed=0, options={**base, "max_error": 0.02})
    tight = DynsurfCodec.fit(train, None, faces, cfg)
    assert tight.fit_info["max_error_met"] is True
    assert _worst_pct(tight, train) <= 0.02 * 1.001
    assert tight.fit_info["max_error_fit"] == pytest.approx(_worst_pct(tight, train), rel=0.01)
    assert loose.latent_dim == tight.fit_info["latent_dim_rms"] < tight.latent_dim < 31
    assert tight.config()["max_error"] == 0.02
    with_val = DynsurfCodec.fit(train, val, faces, cfg)
    both = np.concatenate([train, val])
    assert with_val.fit_info["max_error_fit"] == pytest.approx(_worst_pct(with_val, both),
                                                               rel=0.01)
    assert with_val.fit_info["max_error_met"] is True
    assert _worst_pct(with_val, both) <= 0.02 * 1.001  # validation frames held to it too


@pytest.mark.slow
def test_an_unreachable_ratio_floor_does_not_switch_off_max_error(pdance, capsys):
    """Regression (issue 20): with a ratio floor no latent size can reach (a short capture
    and 100:1, here 1e6:1) the max-error target used to be dropped (d stayed at the RMS
    choice). Now the floor yields: the latent grows until the target holds, the fit says
    once which target it kept, and reports the ratio it paid."""
    train, _, _, faces = pdance
    train = _with_thin_part(train[:, ::3])  # fast: 1/3
    T, N = train.shape[:2]
    opts = {"bones": 16, "target": 0.005, "max_error": 0.02, "min_ratio": 1e6,
            "corrective": 0}
    cfg = FitConfig(latent_dim=31, epochs=1, seed=0, options=opts)
    c = DynsurfCodec.fit(train, None, faces, cfg)
    info = c.fit_info
    assert info["max_error_met"] is True and info["kept"] == "max_error"
    assert c.latent_dim > info["latent_dim_rms"] == info["latent_dim_budget"]
    assert _worst_pct(c, train) <= 0.02 * 1.001
    assert info["ratio_fit"] == pytest.approx(T * N * 12 / (c.nbytes() + T * c.latent_dim * 4))
    assert info["ratio_floor_met"] is False and c.corrective is None
    err = capsys.readouterr().err
    assert err.count("warning: dynsurf: kept max_error") == 1 and "min_ratio 1e+06" in err


@pytest.mark.slow
def test_within_the_budget_the_latent_alone_meets_max_error(pdance):
    """Where a latent size inside the ratio floor meets the target, that is the choice (no
    corrective): the smallest such size, the ratio floor kept too."""
    train, _, _, faces = pdance
    train = _with_thin_part(train[:, ::3])
    T, N = train.shape[:2]
    opts = {"bones": 16, "target": 0.005, "max_error": 0.02, "min_ratio": 2.0}
    c = DynsurfCodec.fit(train, None, faces, FitConfig(latent_dim=31, epochs=1, seed=0,
                                                       options=opts))
    info = c.fit_info
    assert info["kept"] == "both" and c.corrective is None
    assert _worst_pct(c, train) <= 0.02 * 1.001
    assert T * N * 12 / (c.nbytes() + T * c.latent_dim * 4) >= 2.0


@pytest.mark.slow
def test_the_corrective_closes_the_max_error_gap(pdance, tmp_path):
    """A target the latent cannot reach inside the ratio floor: the residuals of the few
    vertex-frames above it are stored, every training and validation frame decodes within
    the target, the bytes are counted, and a save/load keeps it exactly."""
    train, val, _, faces = pdance
    train, val = _with_thin_part(train[:, ::3]), _with_thin_part(val[:, ::3])
    both = np.concatenate([train, val])
    # grow=0: no bones added at the thin part, so that the latent alone cannot reach it
    opts = {"bones": 16, "target": 0.005, "max_error": 0.004, "min_ratio": 8.0, "corrective": 1,
            "grow": 0}
    c = DynsurfCodec.fit(train, val, faces, FitConfig(latent_dim=31, epochs=1, seed=0,
                                                      options=opts))
    info = c.fit_info
    corr = c.corrective
    assert corr is not None and info["corrective_frames"] == corr.frames > 0
    assert 0 < corr.entries < 0.2 * len(both) * both.shape[1]  # sparse
    assert info["max_error_met"] is True
    assert _worst_pct(c, both) <= 0.004
    # the same skin without the corrective misses the target
    bare = DynsurfCodec(c._stored, c.num_bones, c._x0, c._basis_stored)
    assert _worst_pct(bare, both) > 0.004
    assert c.nbytes() == bare.nbytes() + corr.nbytes() == bare.nbytes() + info[
        "corrective_bytes"]
    z = c.encode(both)
    np.testing.assert_array_equal(z, bare.encode(both))  # encoding: the skin's projection
    # far from every stored frame's latent the decode is the skin's
    far = z[:1] + 10.0 * np.abs(z).max()
    np.testing.assert_array_equal(c.decode(far), bare.decode(far))
    c.save(tmp_path)
    back = DynsurfCodec.load(tmp_path)
    np.testing.assert_array_equal(back.decode(z), c.decode(z))
    assert back.nbytes() == c.nbytes()
    # single frames, a bone-space blend of one frame and the float64 reference agree
    np.testing.assert_allclose(c.decode(z[3]), c.decode(z[3:4])[0], atol=1e-6)
    w = np.zeros((2, 2), np.float32)
    w[:, 0] = 1.0
    np.testing.assert_allclose(c.decode_mix(np.stack([z[:2], z[2:4]], 1), w), c.decode(z[:2]),
                               atol=1e-5)
    ref = c.decoder_structure().decode(z[:4])
    scale = float(np.abs(both).max())
    np.testing.assert_allclose(c.decode(z[:4]), ref, atol=1e-5 * scale)


def test_bones_are_added_where_the_worst_vertices_are(pdance, request):
    """Issue 20: where the skin itself (free per-frame bones) leaves the worst vertex above
    the max-error target, the fit adds bones there (on the real capture: the thin part; the
    243-vertex synthetic stand-in is worst elsewhere and gains less), and the worst vertex of
    the codec comes down with them; `grow=0` keeps the bone count."""
    train, _, _, faces = pdance
    train = _with_thin_part(train[:, ::3])
    tip = np.argsort(-train[0, :, 1])[: max(8, train.shape[1] // 100)]
    opts = {"bones": 16, "target": 0.005, "max_error": 0.004, "min_ratio": 0}

    def fit(**more: int) -> DynsurfCodec:
        return DynsurfCodec.fit(train, None, faces, FitConfig(latent_dim=31, epochs=1, seed=0,
                                                              options={**opts, **more}))

    plain, grown = fit(grow=0), fit()
    assert plain.num_bones == 16 and plain.fit_info["bones_added"] == 0
    added = grown.fit_info["bones_added"]
    assert added > 0 and grown.num_bones == 16 + added == grown.config()["bones"]
    assert plain.fit_info["skin_max_error"] > 0.8 * 0.004  # the case needs it
    assert _worst_pct(grown, train) < _worst_pct(plain, train)
    if request.node.callspec.params["pdance"] == "synthetic":
        assert grown.fit_info["skin_max_error"] < 0.9 * plain.fit_info["skin_max_error"]
        return
    assert grown.fit_info["skin_max_error"] < 0.5 * plain.fit_info["skin_max_error"]
    # the new bones skin the thin part
    stored = grown._stored.to_skin(grown.num_bones)
    on_new = np.unique(np.nonzero((stored.index >= 16) & (stored.weight > 0.1))[0])
    assert np.isin(tip, on_new).mean() > 0.5


def test_the_latent_spans_the_validation_frames_too(pdance):
    """Issue 20: the model stores a latent for every frame given to the fit, so the bone PCA
    is of the training and the validation frames' bones: with 8 training frames the latent
    has T - 1 = 15 directions, not F - 1 = 7, and the validation frames decode at the skin's
    own floor (their free per-frame bones), float16 basis rounding aside."""
    train, val, _, faces = pdance
    train = train[:8]
    cfg = FitConfig(latent_dim=96, epochs=1, seed=0,
                    options={"bones": 16, "grow": 0, "max_error": 0, "target": 0})
    codec = DynsurfCodec.fit(train, val, faces, cfg)
    assert codec.latent_dim == len(train) + len(val) - 1
    skin = codec._stored.to_skin(codec.num_bones)
    diag = float(np.linalg.norm(val.reshape(-1, 3).max(0) - val.reshape(-1, 3).min(0)))
    floor = float(vertex_max_errors(skin.matrix(), val, solve_bones(skin, val)).max()) / diag
    assert _worst_pct(codec, val) <= 1.05 * floor + 1e-4


@pytest.mark.parametrize("mapped", [False, True])
def test_the_fit_frames_are_drawn_from_the_validation_frames_too(pdance, mapped):
    """Issue 20: the skin is fitted on the frames it must reproduce, the validation frames
    included (index F + j is validation frame j), arrays or frames from disk alike: with
    every training frame the same pose, farthest-point sampling takes one of them and then
    only validation frames; with room for all, all of them; `fit_info` says so."""
    train, val, _, faces = pdance
    still = np.repeat(train[:1], len(train), axis=0)
    local = LocalFrames(still, val)
    data = MappedFrames(FrameView.of(still), FrameView.of(val), SerialRunner()) if mapped \
        else local
    idx = data.select(len(val) + 1, 0, 5)
    np.testing.assert_array_equal(idx, local.select(len(val) + 1, 0, 5))
    assert idx[0] < len(train) and np.all(idx[1:] >= len(train))
    every = np.concatenate([still, val])
    np.testing.assert_array_equal(data.take(idx), every[idx])
    np.testing.assert_array_equal(data.select(10_000, 0, 5), np.arange(len(every)))
    cfg = FitConfig(latent_dim=8, epochs=1, seed=0,
                    options={"bones": 8, "target": 0, "max_error": 0})
    fitted = DynsurfCodec.fit(train, val, faces, cfg)
    assert fitted.fit_info["fit_frames"] == len(every)
    assert fitted.fit_info["fit_includes_validation"] is True
    assert fitted.config()["fit_includes_validation"] is True
    alone = DynsurfCodec.fit(train, None, faces, cfg)
    assert alone.fit_info["fit_includes_validation"] is False


def test_validation_frames_with_nan_are_named(pdance):
    """The validation frames enter the skin fit, so a NaN there is an input error naming
    the frame (as in the training frames), arrays or frames from disk."""
    train, val, _, faces = pdance
    bad = val.copy()
    bad[3, 5, 1] = np.nan
    cfg = FitConfig(latent_dim=4, epochs=1, options={"bones": 8})
    with pytest.raises(InputError, match="validation frames contain NaN") as e:
        DynsurfCodec.fit(train, bad, faces, cfg)
    assert "3" in str(e.value)
    with pytest.raises(InputError, match="validation frames contain NaN"):
        DynsurfCodec.fit_view(FrameView.of(train), FrameView.of(bad), faces, cfg)


@pytest.mark.parametrize("opt", [{"max_error": -0.01}, {"max_error": 1.5},
                                 {"max_error": "nan"}, {"max_error": "one"},
                                 {"min_ratio": -1}, {"min_ratio": "inf"}])
def test_bad_max_error_options_are_rejected(pdance, opt):
    train, _, _, faces = pdance
    with pytest.raises(InputError, match="dynsurf: option (max_error|min_ratio) must be"):
        DynsurfCodec.fit(train[:6], None, faces, FitConfig(latent_dim=4, epochs=1, options=opt))


def test_decode_mix_of_single_captured_frames_is_their_decode(codec: DynsurfCodec, pdance) -> None:
    """A Player play frame mixes one captured frame with weight one: that is `decode` itself
    (no bone blend on the hot path); any real mix still goes through the bone blend."""
    _, _, v, _ = pdance
    z = codec.encode(v[:4])
    one_hot = np.stack([np.stack([z[0], z[1]]), np.stack([z[2], z[3]])])  # (2, 2, d)
    w = np.array([[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(codec.decode_mix(one_hot, w), codec.decode(z[[0, 3]]))
    half = codec.decode_mix(one_hot, np.array([[0.5, 0.5], [0.5, 0.5]]))
    assert not np.allclose(half[0], codec.decode(0.5 * (z[0] + z[1])), atol=0.0)
    # a row summing to one with a negative weight is a real mix, not "frame 0"
    skew = codec.decode_mix(one_hot[:1], np.array([[1.0, 0.0]]) + np.array([[0.5, -0.5]]))
    assert not np.array_equal(skew[0], codec.decode(z[0]))
