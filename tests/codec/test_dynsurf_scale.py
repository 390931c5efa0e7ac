"""The default codec at scale (issue 12): its passes over all frames as map-reduce over frame
chunks on a task runner give today's fit, whatever the chunking and the completion order;
encoding through a runner equals serial; training reads the frames memory-mapped, so its
peak memory stays far below the dataset's size."""

from __future__ import annotations

import pickle
import tracemalloc
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from dynsurf.cluster import SerialRunner, TaskProgress, TaskRunner
from dynsurf.codec.base import FitConfig
from dynsurf.codec.frames import FrameView
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.errors import FormatError, InputError
from dynsurf.model.store import load_model
from dynsurf.model.train import encode_motions, frame_views, gather_frames, make_split, train_model
from tests.codec._datasets import build_dataset
from tests.conftest import load_capture
from tests.synthetic import synthetic_capture

pytestmark = pytest.mark.slow

T = TypeVar("T")
R = TypeVar("R")

#: pickled bytes an item may have besides its shared handles: frame ranges and small arrays
_ITEM_LIMIT = 16_384


class _Handle:
    """What `ReversedRunner.share` hands out (like a Dask future): resolved only when it is
    an element of a task's item tuple, as Dask resolves futures inside arguments."""

    def __init__(self, key: int):
        self.key = key


class ReversedRunner:
    """A runner that behaves like a remote one: shared values are pickled once and stand
    behind handles, every item is pickled (and must be small), every task function must
    pickle by reference, and results come back in reverse order of the items."""

    workers = 3

    def __init__(self) -> None:
        self._store: dict[int, object] = {}
        self.tasks = 0

    def share(self, value: T) -> T:
        key = len(self._store)
        self._store[key] = pickle.loads(pickle.dumps(value))
        return _Handle(key)  # type: ignore[return-value]  # a stand-in for the value, as Dask's

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T], *, label: str,
                      progress: TaskProgress | None = None) -> Iterator[tuple[int, R]]:
        assert pickle.loads(pickle.dumps(fn)) is fn  # module-level: pickled by reference
        results = []
        for i, item in enumerate(items):
            assert isinstance(item, tuple)
            plain = tuple(None if isinstance(x, _Handle) else x for x in item)
            assert len(pickle.dumps(plain)) < _ITEM_LIMIT, f"{label}: item {i} is large"
            sent = pickle.loads(pickle.dumps(item))
            resolved = tuple(self._store[x.key] if isinstance(x, _Handle) else x for x in sent)
            results.append((i, fn(resolved)))
        self.tasks += len(results)
        yield from reversed(results)


@pytest.fixture(scope="module", params=["real", "synthetic"])
def frames(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """60 frames of pdance (real, skipped without it, or synthetic), centred: (train, val,
    faces), every 5th frame validation."""
    load = load_capture if request.param == "real" else synthetic_capture
    v, f = load("pdance", slice(0, 60))
    v = v - v.mean(axis=1, keepdims=True)
    held = np.arange(60) % 5 == 2
    return v[~held], v[held], f


#: a fit that exercises every pass: fit-frame sampling, validation each sweep, the RMS
#: target and the max-error scan (tight, so the latent grows over several sizes)
_OPTS = {"bones": 16, "fit_frames": 20, "max_error": 0.002, "min_ratio": 0}


def _fit(frames: tuple[np.ndarray, np.ndarray, np.ndarray], runner: TaskRunner | None,
         chunk: int | None = None, views: bool = False) -> DynsurfCodec:
    train, val, faces = frames
    opts = dict(_OPTS, **({} if chunk is None else {"chunk": chunk}))
    cfg = FitConfig(latent_dim=20, epochs=2, seed=1, options=opts, runner=runner)
    if views:
        return DynsurfCodec.fit_view(FrameView.of(train), FrameView.of(val), faces, cfg)
    return DynsurfCodec.fit(train, val, faces, cfg)


@pytest.fixture(scope="module")
def serial(frames) -> DynsurfCodec:
    """Today's fit: arrays, no runner."""
    return _fit(frames, None)


def _assert_same_codec(a: DynsurfCodec, b: DynsurfCodec, frames, exact: bool) -> None:
    train, val, _ = frames
    allv = np.concatenate([train, val])
    assert a.latent_dim == b.latent_dim and a.num_bones == b.num_bones
    for key in ("latent_dim_rms", "latent_dim_budget", "max_error_met", "sweeps", "stopped"):
        assert a.fit_info[key] == b.fit_info[key], key
    fa, fb = a.fit_info["history"][-1], b.fit_info["history"][-1]
    skin_a = [h.get("skin_val_error") for h in a.fit_info["history"]]
    skin_b = [h.get("skin_val_error") for h in b.fit_info["history"]]
    za, zb = a.encode(allv), b.encode(allv)
    if exact:
        np.testing.assert_array_equal(a._basis_stored, b._basis_stored)
        np.testing.assert_array_equal(a._x0, b._x0)
        np.testing.assert_array_equal(za, zb)
        assert (fa["train_error"], fa["val_error"]) == (fb["train_error"], fb["val_error"])
        assert skin_a == skin_b
        assert a.fit_info["max_error_fit"] == b.fit_info["max_error_fit"]
        return
    # the basis is stored float16: equal within its rounding; the rest within float tolerance
    np.testing.assert_allclose(a._basis_stored.astype(np.float32),
                               b._basis_stored.astype(np.float32), rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(a._x0, b._x0, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(za, zb, rtol=1e-5, atol=1e-5 * float(np.abs(za).max()))
    # a corrective stores the vertex-frames above 95 % of the target: which borderline ones
    # depends on the float32 rounding of each encoding, so the final errors agree less closely
    corr = a.corrective is not None or b.corrective is not None
    np.testing.assert_allclose([fa["train_error"], fa["val_error"]],
                               [fb["train_error"], fb["val_error"]], rtol=1e-4 if corr else 1e-5)
    np.testing.assert_allclose(np.array(skin_a[:-1], float), np.array(skin_b[:-1], float),
                               rtol=1e-5)
    # with a corrective, max_error_fit is measured on the float32 decode of each encoding
    np.testing.assert_allclose(a.fit_info["max_error_fit"], b.fit_info["max_error_fit"],
                               rtol=1e-4)


def test_the_fit_grows_the_latent_over_several_sizes(serial):
    # the configuration is one in which the max-error scan has work to do
    assert serial.fit_info["latent_dim_budget"] > serial.fit_info["latent_dim_rms"]
    assert serial.latent_dim > 2


def test_a_runner_over_chunks_gives_todays_fit(frames, serial):
    _assert_same_codec(serial, _fit(frames, SerialRunner(), chunk=7), frames, exact=False)


def test_frame_views_without_a_runner_give_todays_fit(frames, serial):
    _assert_same_codec(serial, _fit(frames, None, chunk=9, views=True), frames, exact=False)


def test_the_reduce_is_in_chunk_order_not_completion_order(frames):
    runner = ReversedRunner()
    reversed_fit = _fit(frames, runner, chunk=7)
    assert runner.tasks > 10  # several chunks per pass, over several passes
    _assert_same_codec(_fit(frames, SerialRunner(), chunk=7), reversed_fit, frames, exact=True)


def test_the_chunk_size_does_not_change_the_fit(frames):
    _assert_same_codec(_fit(frames, SerialRunner(), chunk=5),
                       _fit(frames, ReversedRunner(), chunk=16), frames, exact=False)


def test_a_bad_frame_is_named_by_the_chunked_scan(frames):
    train, val, faces = frames
    bad = train.copy()
    bad[23, 5, 1] = np.nan
    cfg = FitConfig(latent_dim=4, epochs=1, options={"bones": 8, "chunk": 4},
                    runner=SerialRunner())
    with pytest.raises(InputError, match="frame 23: training frames contain NaN"):
        DynsurfCodec.fit(bad, val, faces, cfg)


# ---------------------------------------------------------------------- FrameView
@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory):
    """Two synthetic motions (30 and 25 frames) on disk."""
    return build_dataset("synthetic", tmp_path_factory.mktemp("scale") / "ds",
                         capture="samba", pieces=(slice(0, 30), slice(40, 65)),
                         names=("walk", "run"))


def test_frame_views_read_what_gather_concatenates(dataset):
    split = make_split(dataset, 0.2, seed=4)
    tv, vv = frame_views(dataset, split)
    expect_t = np.concatenate([np.asarray(s.vertices)[split.train_indices(s.name, len(s))]
                               for s in dataset])
    expect_v = np.concatenate([np.asarray(s.vertices)[split.validation[s.name]]
                               for s in dataset])
    assert tv.shape == expect_t.shape and vv.shape == expect_v.shape
    gt, gv = gather_frames(dataset, split)
    np.testing.assert_array_equal(gt, expect_t)
    np.testing.assert_array_equal(gv, expect_v)
    np.testing.assert_array_equal(tv[5], expect_t[5])
    np.testing.assert_array_equal(tv[-1], expect_t[-1])
    np.testing.assert_array_equal(tv[3:37:2], expect_t[3:37:2])
    idx = np.array([40, 0, 22, 23, 24, 1])  # across both motions, out of order
    np.testing.assert_array_equal(tv[idx], expect_t[idx])
    mask = np.arange(len(tv)) % 3 == 0
    np.testing.assert_array_equal(tv[mask], expect_t[mask])
    got = np.concatenate([b for _, b in tv.chunks(8)])
    np.testing.assert_array_equal(got, expect_t)
    with pytest.raises(IndexError):
        tv[len(tv)]
    with pytest.raises(IndexError):
        tv[np.array([0, len(tv)])]
    # a held-out motion contributes nothing
    held = make_split(dataset, 0.2, holdout=("run",), seed=4)
    ht, hv = frame_views(dataset, held)
    walk = np.asarray(dataset.motion("walk").vertices)
    np.testing.assert_array_equal(ht[:], walk[held.train_indices("walk", len(walk))])
    np.testing.assert_array_equal(hv[:], walk[held.validation["walk"]])


def test_a_frame_view_pickles_as_paths_and_maps_again(dataset):
    tv, _ = frame_views(dataset, make_split(dataset, 0.2, seed=4))
    first = tv[:4]
    blob = pickle.dumps(tv)
    assert len(blob) < 4_000  # paths and index arrays, no frames
    back = pickle.loads(blob)
    np.testing.assert_array_equal(back[:4], first)


def test_a_frame_file_that_changed_is_a_format_error(tmp_path):
    path = tmp_path / "vertices.npy"
    np.save(path, np.zeros((4, 5, 3), np.float32))
    view = FrameView([(path, None)], 5)
    np.save(path, np.zeros((4, 6, 3), np.float32))  # rewritten under the view
    with pytest.raises(FormatError, match="vertices.npy"):
        pickle.loads(pickle.dumps(view))[0]
    with pytest.raises(InputError, match="frame indices outside"):
        FrameView([(np.zeros((4, 5, 3), np.float32), np.array([4]))], 5)


# ---------------------------------------------------------------------- train and encode
def test_training_through_a_runner_equals_serial(dataset, tmp_path):
    cfg = {"latent_dim": 8, "epochs": 2, "seed": 2,
           "options": {"bones": 12, "fit_frames": 16, "chunk": 6}}
    plain = train_model(dataset, tmp_path / "plain", codec_name="dynsurf",
                        config=FitConfig(**cfg))
    runner = ReversedRunner()
    spread = train_model(dataset, tmp_path / "spread", codec_name="dynsurf",
                         config=FitConfig(**cfg, runner=runner))
    assert runner.tasks > 0
    a, b = load_model(plain), load_model(spread)
    assert a.codec.latent_dim == b.codec.latent_dim
    for name in dataset.motion_names:
        za, zb = a.latents[name], b.latents[name]
        np.testing.assert_allclose(zb, za, rtol=1e-5, atol=1e-5 * float(np.abs(za).max()))


def test_encoding_through_a_runner_equals_serial(dataset, frames):
    train, val, faces = frames
    # a codec of the dataset's topology (the synthetic samba mesh)
    v, f = synthetic_capture("samba", slice(0, 40))
    codec = DynsurfCodec.fit(v - v.mean(axis=1, keepdims=True), None, f, FitConfig(
        latent_dim=6, epochs=1, options={"bones": 8, "target": 0}))
    serial = encode_motions(codec, dataset)
    runner = ReversedRunner()
    spread = encode_motions(codec, dataset, runner)
    assert runner.tasks >= len(dataset)
    assert set(spread) == set(serial) == set(dataset.motion_names)
    for name, z in serial.items():
        np.testing.assert_array_equal(spread[name], z)


def test_training_peak_memory_stays_far_below_the_dataset(tmp_path):
    # 6 motions of a capture-sized mesh (10,000 vertices): 144 MB of frames on disk; the fit
    # keeps 8 fit frames and reads 16-frame chunks. Gathering the training and validation
    # frames (as train did before) alone allocates the whole dataset, and the fit's bone
    # solve of all training frames 1.6 times that again.
    ds = build_dataset("synthetic", tmp_path / "big", capture="dense",
                       pieces=(slice(0, 200),) * 6, names=tuple(f"m{i}" for i in range(6)))
    data_bytes = sum(s.vertices.nbytes for s in ds)
    # numba's import and its compile of the kernels are not the fit's memory: a tiny fit first
    v, f = synthetic_capture("samba", slice(0, 12))
    warm = DynsurfCodec.fit(v - v.mean(axis=1, keepdims=True), None, f,
                            FitConfig(latent_dim=4, epochs=1, options={"bones": 8}))
    warm.decode(warm.encode(v))
    cfg = FitConfig(latent_dim=8, epochs=1, seed=0,
                    options={"bones": 16, "fit_frames": 8, "chunk": 16})
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        train_model(ds, tmp_path / "model", codec_name="dynsurf", config=cfg)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 0.5 * data_bytes, f"peak {peak / 1e6:.0f} MB of {data_bytes / 1e6:.0f} MB"


def test_codecs_that_need_arrays_get_the_frames_gathered(dataset, tmp_path):
    out = train_model(dataset, tmp_path / "pca", codec_name="pca",
                      config=FitConfig(latent_dim=4, seed=1))
    model = load_model(Path(out))
    assert model.codec.latent_dim == 4
    assert set(model.latents) == set(dataset.motion_names)
