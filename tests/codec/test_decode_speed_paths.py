"""The dynsurf decoder's compiled paths (codec/skin/kernel.py, simd.py) against the float64
references: `SkinStructure.decode/skin` and the dense expansion the codec decoded with
before; one-frame and batched paths, on one thread and split, J = 1..5 weights, uint8 and
uint16 bone indices up to K = 65535, NaN bones, vertex ranges that never write outside
themselves, the kernels' disk cache."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from dynsurf.codec.arrays import load_arrays, save_arrays
from dynsurf.codec.skin import kernel as skin_kernel
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.codec.skin.linear import StoredSkin, dense_basis, quantise_weights
from dynsurf.errors import FormatError, InputError


def _codec(num_vertices: int, num_bones: int, weights: int, latent: int,
           seed: int = 0) -> DynsurfCodec:
    """A codec with a random (but valid, as stored) skin: distinct bones per vertex, weights
    in 1/255 steps summing to one, bones near the identity so frames look like a body."""
    rng = np.random.default_rng(seed)
    n, K, J = num_vertices, num_bones, weights
    index = np.stack([rng.choice(K, size=J, replace=False) for _ in range(n)])
    w = rng.random((n, J)) + 0.05
    wq = quantise_weights(w / w.sum(axis=1, keepdims=True))
    stored = StoredSkin(
        rest_q=rng.integers(0, 65536, size=(n, 3), dtype=np.uint16),
        rest_lo=np.array([-0.5, -1.0, -0.3], np.float32),
        rest_step=np.full(3, 2.0 / 65535, np.float32),
        index=index.astype(np.uint8 if K <= 256 else np.uint16),
        weight_q=wq[:, :-1].copy(),
    )
    eye = np.concatenate([np.eye(3), np.zeros((3, 1))], axis=1)  # A = [I | 0]
    x0 = (eye[None] + 0.1 * rng.normal(size=(K, 3, 4))).transpose(0, 2, 1).reshape(4 * K, 3)
    basis = 0.05 * rng.normal(size=(latent, 4 * K, 3))
    return DynsurfCodec(stored, K, x0.astype(np.float32), basis.astype(np.float16))


def _tol(ref: np.ndarray) -> float:
    """float32 rounding of a sum of a few dozen O(|ref|) terms."""
    return 1e-5 * max(1.0, float(np.abs(ref).max()))


def _assert_close(out: np.ndarray, ref: np.ndarray) -> None:
    assert out.dtype == np.float32 and out.shape == ref.shape
    np.testing.assert_allclose(out, ref, rtol=0, atol=_tol(ref))


@pytest.mark.parametrize("weights", [1, 2, 3, 4, 5])
def test_decode_equals_the_references_for_every_weight_count(weights: int) -> None:
    codec = _codec(500, 24, weights, latent=7, seed=weights)
    S = codec.decoder_structure()
    z = np.random.default_rng(1).normal(size=(70, 7)).astype(np.float32)
    ref = S.decode(z)
    # today's decode: the dense (d, 3N) expansion, in float64
    mean, dense = dense_basis(codec._stored.to_skin(24), codec._x0.astype(np.float64),
                              codec._basis_stored.astype(np.float64))
    dense_ref = (z.astype(np.float64) @ dense.astype(np.float64) + mean).reshape(70, -1, 3)
    np.testing.assert_allclose(dense_ref, ref, rtol=0, atol=_tol(ref))
    _assert_close(codec.decode(z), ref)  # 70 frames: a 64-frame chunk and a 6-frame one
    _assert_close(codec.decode(z[3]), ref[3])
    for T in (1, 2, 3, 15, 16, 17, 64, 65):
        _assert_close(codec.decode(z[:T]), ref[:T])
    assert codec.decode(z[:0]).shape == (0, 500, 3)


@pytest.mark.slow
def test_single_and_batched_paths_agree_frame_by_frame() -> None:
    codec = _codec(1000, 40, 4, latent=12, seed=3)
    z = np.random.default_rng(2).normal(size=(130, 12)).astype(np.float32)
    singles = np.stack([codec.decode(zt) for zt in z])
    for threads in (1, 2, 3):  # vertex ranges split over threads
        codec._decoder.threads = threads
        np.testing.assert_allclose(codec.decode(z), singles, rtol=0, atol=_tol(singles))
    # every batch size up to a few chunks (chunking, merged tails, frame-by-frame remainders)
    for T in range(131):
        np.testing.assert_allclose(codec.decode(z[:T]), singles[:T], rtol=0,
                                   atol=_tol(singles))
    # bones: the compiled one-frame GEMV and the batched BLAS one give the same bones
    np.testing.assert_allclose(codec.bones(z[5]), codec.bones(z)[5], rtol=0, atol=1e-5)


def test_a_batch_is_split_over_threads_by_frames_from_the_work_threshold(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Batches of at least PARALLEL_MIN_WORK vertex-frames run their frames split over the
    pool (decode, skin and bones alike): the same frames as on one thread and as the
    reference, whatever the cut."""
    codec = _codec(700, 30, 4, latent=5, seed=16)
    S = codec.decoder_structure()
    z = np.random.default_rng(17).normal(size=(9, 5)).astype(np.float32)
    ref = S.decode(z)
    bones = S.bones(z)
    codec._decoder.threads = 1
    serial = codec.decode(z)
    monkeypatch.setattr(skin_kernel, "PARALLEL_MIN_WORK", 700)  # two frames are enough
    assert codec._decoder._parts(1) == 1
    for threads in (2, 3, 9, 12):
        codec._decoder.threads = threads
        assert codec._decoder._parts(9) == min(threads, 9)
        _assert_close(codec.decode(z), ref)
        np.testing.assert_allclose(codec.decode(z), serial, rtol=0, atol=_tol(ref))
        np.testing.assert_allclose(codec.bones(z), bones, rtol=0, atol=1e-5)
        _assert_close(codec.skin(bones.astype(np.float32)), S.skin(bones))


def _split_codec() -> DynsurfCodec:
    return _codec(skin_kernel.SPLIT_MIN_VERTICES + 7, 30, 4, latent=5, seed=16)


def test_one_frame_is_split_with_the_spinning_helper_and_equals_the_reference() -> None:
    """On a mesh of SPLIT_MIN_VERTICES or more, a frame decoded while the helper spins is
    split with it (the first frame wakes it); every frame equals the reference, split or
    not, and the helper parks again once idle."""
    from dynsurf.codec.skin import simd

    codec = _split_codec()
    S = codec.decoder_structure()
    dec = codec._decoder
    z = np.random.default_rng(17).normal(size=(4, 5)).astype(np.float32)
    ref = S.decode(z)
    k, h = skin_kernel.kernels(), skin_kernel._helper()
    split = 0
    deadline = time.monotonic() + 20
    while split < 3 and time.monotonic() < deadline:
        t = split % 4
        _assert_close(codec.decode(z[t]), ref[t])
        with h.lock:
            out = np.empty(3 * dec.num_vertices, np.float32)
            split += bool(k.decode_split(h.ctl, z[t], dec.x0, dec.basis,
                                         np.empty_like(dec.x0), dec.rest, dec.index,
                                         dec.weight, out))
            h.wake()
        _assert_close(out.reshape(-1, 3), ref[t])
    assert split == 3, "the helper never took half of a frame"
    while h.ctl[0] != simd.PARKED and time.monotonic() < deadline + 20:
        time.sleep(0.01)  # it spins about a millisecond after its last job
    assert h.ctl[0] == simd.PARKED


def test_a_posted_half_no_helper_starts_is_taken_back() -> None:
    """A helper that is marked spinning but never runs (descheduled, say) cannot hold a
    frame up: the caller takes its half back and the frame is whole; a parked helper's
    frame runs on the caller alone."""
    from dynsurf.codec.skin import simd

    codec = _split_codec()
    dec = codec._decoder
    z = np.random.default_rng(18).normal(size=5).astype(np.float32)
    ref = codec.decoder_structure().decode(z[None])[0]
    k = skin_kernel.kernels()
    ctl = np.zeros(simd.CTL_SLOTS, np.int64)  # no thread serves this block
    for state, was_split in ((simd.SPIN, True), (simd.PARKED, False)):
        ctl[0] = state
        out = np.full(3 * dec.num_vertices, np.nan, np.float32)
        assert k.decode_split(ctl, z, dec.x0, dec.basis, np.empty_like(dec.x0), dec.rest,
                              dec.index, dec.weight, out) is was_split
        assert ctl[0] == state
        _assert_close(out.reshape(-1, 3), ref)


def test_threads_decoding_at_once_never_hang_on_the_helper() -> None:
    """Three Python threads decoding single frames of one mesh at once, more threads than
    cores: the helper may park while the caller that posted to it is descheduled, which
    once left that caller waiting for a state that never came (hung within ~6,000 frames)."""
    import threading

    codec = _split_codec()
    z = np.random.default_rng(19).normal(size=(8, 5)).astype(np.float32)
    ref = codec.decoder_structure().decode(z)
    bad: list[int] = []

    def work() -> None:
        for i in range(2500):
            if np.abs(codec.decode(z[i % 8]) - ref[i % 8]).max() > _tol(ref):
                bad.append(i)

    threads = [threading.Thread(target=work, daemon=True) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not any(t.is_alive() for t in threads), "a decode hung on the split helper"
    assert not bad


@pytest.mark.parametrize("num_bones", [256, 257, pytest.param(65535, marks=pytest.mark.slow)])
def test_bone_index_dtypes_up_to_65535_bones(num_bones: int) -> None:
    codec = _codec(300, num_bones, 4, latent=2, seed=num_bones)
    assert codec._stored.index.dtype == (np.uint8 if num_bones <= 256 else np.uint16)
    S = codec.decoder_structure()
    z = np.random.default_rng(3).normal(size=(9, 2)).astype(np.float32)
    _assert_close(codec.decode(z), S.decode(z))
    _assert_close(codec.decode(z[0]), S.decode(z[0])[0])


def test_skin_of_arbitrary_bones_equals_the_reference() -> None:
    codec = _codec(800, 30, 4, latent=5, seed=4)
    S = codec.decoder_structure()
    rng = np.random.default_rng(5)
    bones = rng.normal(size=(20, 30, 3, 4)).astype(np.float32)  # not of the form x0 + zB
    _assert_close(codec.skin(bones), S.skin(bones))
    _assert_close(codec.skin(bones[7]), S.skin(bones[7]))
    _assert_close(codec.skin(bones[:2]), S.skin(bones[:2]))
    # and skin(bones(z)) is decode(z)
    z = rng.normal(size=(6, 5)).astype(np.float32)
    np.testing.assert_allclose(codec.skin(codec.bones(z)), codec.decode(z), rtol=0, atol=1e-6)


@pytest.mark.parametrize("frames", [1, 2, 8])
def test_a_nan_bone_reaches_only_the_vertices_it_skins(frames: int) -> None:
    codec = _codec(400, 16, 3, latent=3, seed=6)  # J = 3: the batch kernel pads to four
    S = codec.decoder_structure()
    bones = np.random.default_rng(7).normal(size=(frames, 16, 3, 4)).astype(np.float32)
    bones[:, 5, 1, 2] = np.nan
    out = codec.skin(bones)
    uses = (S.index == 5).any(axis=1)
    assert uses.any() and not uses.all()
    assert np.isnan(out[:, uses]).any(axis=-1).all()
    assert np.isfinite(out[:, ~uses]).all()
    _assert_close(out[:, ~uses], S.skin(bones)[:, ~uses])


@pytest.mark.parametrize("weights", [3, 4, 5])
def test_a_vertex_range_writes_its_own_vertices_only(weights: int) -> None:
    """A vertex stores four lanes, its zero fourth on the next vertex's x: the range's last
    vertex must store three, so the halves of a split frame never touch. Run as the
    helper runs a job: posted to a control block, served on this thread (which then spins
    about a millisecond and parks)."""
    from dynsurf.codec.skin import simd

    codec = _codec(300, 12, weights, latent=4, seed=8)
    dec = codec._decoder
    z = np.random.default_rng(9).normal(size=4).astype(np.float32)
    ref = codec.decoder_structure().decode(z[None])[0].reshape(-1)
    A = dec.bones(z)
    A16 = np.ascontiguousarray(skin_kernel.bones16(A).reshape(-1))
    k = skin_kernel.kernels()
    for lo, hi in ((0, 1), (0, 300), (5, 6), (17, 250), (299, 300), (40, 40)):
        out = np.full(900, 7.0, np.float32)
        ctl = np.zeros(simd.CTL_SLOTS, np.int64)
        ctl[1:11] = (A16.ctypes.data, dec.rest.ctypes.data, dec.index.ctypes.data,
                     dec.weight.ctypes.data, out.ctypes.data, 300, dec.index.shape[1], lo, hi,
                     A16.shape[0])
        ctl[0] = simd.JOB
        k.serve(ctl)
        assert ctl[0] == simd.PARKED
        inside = np.zeros(900, bool)
        inside[3 * lo:3 * hi] = True
        assert (out[~inside] == 7.0).all(), (lo, hi)
        np.testing.assert_allclose(out[inside], ref[inside], rtol=0, atol=_tol(ref))


def test_the_kernel_layout_round_trips_and_pads_with_zeros() -> None:
    rng = np.random.default_rng(10)
    A = rng.normal(size=(2, 5, 3, 4)).astype(np.float32)
    A16 = skin_kernel.bones16(A)
    assert A16.shape == (2, 5, 16)
    assert (A16.reshape(2, 5, 4, 4)[..., 3] == 0).all()  # each column's fourth lane
    np.testing.assert_array_equal(A16.reshape(2, 5, 4, 4)[:, :, 1, :3], A[..., 1])  # column 1
    np.testing.assert_array_equal(skin_kernel.bones34(A16), A)


def test_decode_does_not_build_the_encoder_and_bad_shapes_are_refused() -> None:
    codec = _codec(200, 12, 4, latent=4, seed=10)
    nbytes = codec.nbytes()
    codec.decode(np.zeros((3, 4), np.float32))
    assert codec._encoder is None  # the dense (d, 3N) expansion is built for encode only
    frames = codec.decode(np.random.default_rng(11).normal(size=(6, 4)).astype(np.float32))
    z = codec.encode(frames)
    np.testing.assert_allclose(codec.decode(z), frames, rtol=0, atol=1e-4)
    assert codec.nbytes() == nbytes  # stored arrays only, not the lazily built ones
    for bad in (np.zeros(5), np.zeros((2, 3)), np.zeros((1, 2, 4))):
        with pytest.raises(InputError):
            codec.decode(bad)
    with pytest.raises(InputError):
        codec.skin(np.zeros((2, 11, 3, 4)))


@pytest.mark.parametrize("damage", ["index_out_of_range", "weights_short", "rest_short"])
def test_a_damaged_decoder_file_is_refused_before_the_unchecked_kernels(
        tmp_path: Path, damage: str) -> None:
    """The kernels read without bounds checks, so a decoder file whose indices or row counts
    disagree must be refused at load (one FormatError naming the file), never decoded."""
    codec = _codec(300, 24, 4, latent=3, seed=12)
    codec.save(tmp_path)
    a = load_arrays(tmp_path / "decoder.npz")
    if damage == "index_out_of_range":
        a["bone_index"][17, 2] = 200
    elif damage == "weights_short":
        a["bone_weight_q"] = a["bone_weight_q"][:-5]
    else:
        a["rest_q"] = a["rest_q"][:-1]
    save_arrays(tmp_path / "decoder.npz", a)
    with pytest.raises(FormatError, match="decoder.npz"):
        DynsurfCodec.load(tmp_path)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="POSIX fork only")
def test_a_forked_child_decodes_batches_with_its_own_threads(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The parent's batch threads and split helper do not exist in a forked child (a dataset
    worker, say): the child must start its own instead of waiting forever on the parent's."""
    codec = _codec(600, 16, 4, latent=3, seed=13)
    codec._decoder.threads = 2
    z = np.random.default_rng(14).normal(size=(40, 3)).astype(np.float32)
    monkeypatch.setattr(skin_kernel, "PARALLEL_MIN_WORK", 600)
    assert codec._decoder._parts(len(z)) == 2
    parent = codec.decode(z)  # the parent's pool now exists
    big = _split_codec()
    big._decoder.threads = 2
    zb = np.random.default_rng(15).normal(size=5).astype(np.float32)
    one = big.decode(zb)
    big.decode(zb)  # the parent's split helper now spins
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's result is its exit code
        same = np.array_equal(codec.decode(z), parent)
        same_one = all(np.allclose(big.decode(zb), one, rtol=0, atol=_tol(one))
                       for _ in range(50))
        os._exit(0 if same and same_one else 3)
    deadline = time.monotonic() + 60
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail("the forked child hung on the parent's decode threads")
        time.sleep(0.05)
    assert os.waitstatus_to_exitcode(status) == 0


def test_kernels_compile_into_the_disk_cache_and_load_from_it(tmp_path: Path) -> None:
    """A fresh interpreter with an empty kernel cache compiles the six kernels and writes
    them there; the next one loads every kernel from it, compiling none. Neither starts
    one of numba's threading layers (frames are split with our own helper thread, batches
    on a Python pool: the layers' hazards, a TBB finalizer spinning at exit and a second
    libgomp beside torch's, never arise)."""
    import subprocess
    import sys

    code = ("import numpy as np, numba\n"
            "from tests.codec.test_decode_speed_paths import _codec, _split_codec\n"
            "from dynsurf.codec.skin import kernel\n"
            "c = _codec(200, 6, 4, latent=5, seed=3)\n"
            "c.decode(np.zeros(5, np.float32)); c.decode(np.zeros((40, 5), np.float32))\n"
            "c.skin(c.bones(np.zeros((3, 5), np.float32)))\n"
            "big = _split_codec()\n"
            "big.decode(np.zeros(5, np.float32)); big.decode(np.zeros(5, np.float32))\n"
            "k = kernel.kernels()\n"
            "fns = (k.decode_frame, k.decode_frames, k.skin_frames, k.bones_rows,\n"
            "       k.decode_split, k.serve)\n"
            "print(k.cached, sum(len(f.stats.cache_hits) for f in fns),\n"
            "      sum(len(f.stats.cache_misses) for f in fns))\n"
            "try:\n"
            "    print(numba.threading_layer())\n"
            "except ValueError:\n"
            "    print('no-threading-layer')\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    root = Path(__file__).resolve().parents[2]

    def run() -> list[str]:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              check=True, cwd=root, env=env, timeout=300).stdout.split()

    first = run()
    assert first == ["True", "0", "6", "no-threading-layer"], first
    assert any((tmp_path / "numba-cache").rglob("*.nbc"))
    second = run()
    assert second == ["True", "6", "0", "no-threading-layer"], second
