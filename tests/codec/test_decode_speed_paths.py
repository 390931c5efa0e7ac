"""The dynsurf decoder's compiled paths (codec/skin/kernel.py) against the float64 references:
`SkinStructure.decode/skin` and the dense expansion the codec decoded with before; one-frame
and batched paths (every batch-size branch), J = 1..5 weights, uint8 and uint16 bone indices
up to K = 65535, NaN bones, and the kernel bodies run as plain Python."""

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
    # batch-size branches: frame by frame below BATCH_MIN_FRAMES, the batch kernel above
    m = skin_kernel.BATCH_MIN_FRAMES
    for T in (1, 2, m - 1, m, m + 1, 64, 65):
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


def test_the_parallel_single_frame_matches_and_yields_when_busy() -> None:
    """On a mesh large enough for the parallel one-frame path: the same frame as the
    calling-thread kernel and the reference; with the parallel lock held elsewhere (another
    thread decoding) a call runs on its own thread, it does not wait or fail."""
    codec = _codec(skin_kernel.PARALLEL_MIN_VERTICES + 7, 30, 4, latent=5, seed=16)
    S = codec.decoder_structure()
    z = np.random.default_rng(17).normal(size=(3, 5)).astype(np.float32)
    codec._decoder.threads = 2
    par = codec.decode(z[1])
    _assert_close(par, S.decode(z[1])[0])
    with skin_kernel._parallel_lock:
        busy = codec.decode(z[1])
    codec._decoder.threads = 1
    np.testing.assert_allclose(busy, par, rtol=0, atol=_tol(par))
    np.testing.assert_allclose(codec.decode(z[1]), par, rtol=0, atol=_tol(par))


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


def test_kernel_bodies_as_plain_python_match_the_reference() -> None:
    """The same source numba compiles, run by the interpreter (tiny sizes)."""
    codec = _codec(40, 8, 5, latent=3, seed=8)
    S = codec.decoder_structure()
    dec = codec._decoder
    z = np.random.default_rng(9).normal(size=(5, 3)).astype(np.float32)
    A = np.empty(dec.x0.shape, np.float32)
    skin_kernel._bones_py(z[0], dec.x0, dec.basis, A)
    np.testing.assert_allclose(A.reshape(8, 3, 4), S.bones(z[0]), rtol=0, atol=1e-5)
    out1 = np.empty((40, 3), np.float32)
    skin_kernel._skin_frame_py(A.reshape(8, 12), dec.rest, dec.index, dec.weight, out1)
    _assert_close(out1, S.decode(z[0])[0])
    for parts in (1, 3):  # the fused one-frame kernel, its vertex ranges in any number
        fused = np.empty((40, 3), np.float32)
        skin_kernel._decode_frame_py(z[0], dec.x0, dec.basis, np.empty_like(A), dec.rest,
                                     dec.index, dec.weight, fused, parts)
        _assert_close(fused, S.decode(z[0])[0])
    XT = np.empty((96, 5), np.float32)
    skin_kernel._bones_batch_py(np.ascontiguousarray(z.T), dec.x0, dec.basis, XT)
    np.testing.assert_allclose(XT.T.reshape(5, 8, 3, 4), S.bones(z), rtol=0, atol=1e-5)
    X = XT.reshape(8, 12, 5)
    out = np.empty((5, 40, 3), np.float32)
    skin_kernel._skin_batch_py(X, dec.rest, dec.index4, dec.weight4, out,
                               np.empty((3, 16, 5), np.float32))
    _assert_close(out, S.decode(z))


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
def test_a_forked_child_decodes_batches_with_its_own_threads() -> None:
    """The parent's batch threads do not exist in a forked child (a dataset worker, say): the
    child must start its own instead of waiting forever on the parent's pool."""
    codec = _codec(600, 16, 4, latent=3, seed=13)
    codec._decoder.threads = 2
    z = np.random.default_rng(14).normal(size=(40, 3)).astype(np.float32)
    parent = codec.decode(z)  # the parent's pool now exists
    big = _codec(skin_kernel.PARALLEL_MIN_VERTICES, 16, 4, latent=3, seed=15)
    big._decoder.threads = 2
    one = big.decode(z[0])  # the parent's parallel region has run
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's result is its exit code
        same = np.array_equal(codec.decode(z), parent)
        same_one = np.allclose(big.decode(z[0]), one, rtol=0, atol=_tol(one))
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


def test_the_parallel_path_takes_a_threading_layer_other_than_tbb(tmp_path: Path) -> None:
    """With a system libtbb present (Debian's Blender brings one), numba's default order
    picks TBB, whose finalizer at exit spins until its workers end: on a loaded machine the
    demo's process hung for minutes after its work. The kernels ask for the workqueue
    first; in a fresh interpreter with an empty kernel cache, after a small mesh's
    serial one-frame decode, the parallel path really runs in parallel (its own cache entry)
    on one of them (an explicit NUMBA_THREADING_LAYER* setting is left to the user)."""
    import subprocess
    import sys

    code = ("import numpy as np, numba\n"
            "from tests.codec.test_decode_speed_paths import _codec\n"
            "from dynsurf.codec.skin import kernel\n"
            "_codec(40, 6, 4, latent=5, seed=3).decode(np.zeros(5, np.float32))\n"
            "c = _codec(kernel.PARALLEL_MIN_VERTICES + 7, 30, 4, latent=5, seed=16)\n"
            "c._decoder.threads = 2\n"
            "c.decode(np.zeros(5, np.float32))\n"
            "print(numba.config.THREADING_LAYER_PRIORITY, numba.threading_layer())\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env=env, timeout=300).stdout.split()
    assert out[-1] == "workqueue" and "tbb" in out[-2], out
