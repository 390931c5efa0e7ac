"""Compiled linear blend skinning: the dynsurf decoder at memory speed.

The dynsurf decoder is `bones(z) = x0 + z B` (a `d x 12K` GEMV) followed by linear blend
skinning of the rest pose with J sparse weights per vertex. Decoding through that structure
costs `12Kd + 15JN` multiply-adds a frame instead of the `3Nd` of the expanded dense basis
(at the sample's d = 69, K = 64, J = 4: 0.9 M instead of 2.8 M), and reads ~0.4 MB of
per-vertex data instead of an 11 MB basis.

The kernels (`simd.py`: the vertex body and the bones' GEMV as LLVM vector IR, compiled by
numba) never enter BLAS, so no BLAS thread setting matters to them:

- one frame: the bones GEMV then every vertex (a vertex is two 8-lane blends of its bones'
  columns and a 4-lane transform). On a mesh of `SPLIT_MIN_VERTICES` or more, half of the
  vertices go to one helper thread when it is spinning (`_Helper`): it spins in compiled
  code for about a millisecond after each job, then parks, so frames decoded back to back
  are split and an idle process burns nothing. A Python pool costs more to wake than a
  frame takes, and numba's threading layers each brought a problem (the workqueue's wake-up
  cost more than the split saved, OpenMP a second libgomp beside torch's, TBB a finalizer
  that spins at exit), so neither is used;
- a batch (and `skin`, `bones` of several frames): its frames split over `DEFAULT_THREADS`
  threads of a Python pool from `PARALLEL_MIN_WORK` vertex-frames (the kernels release the
  GIL), each frame decoded whole (its bones stay in L1 while the vertices stream by).

Compilation: each kernel compiles at its first call (about a second for the first frame
and batch; numba is imported then, not when dynsurf is). With `cache=True` numba keeps
the machine code next to `simd.py` in `__pycache__`, or, where the package directory is
read-only (a system site-packages), in its user-wide cache (`NUMBA_CACHE_DIR`, default
`~/.cache/numba`), and a later process loads it instead of compiling. Where no cache
directory is writable the kernels are compiled without a cache (every process pays the
compile once)."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

#: floats per bone in the kernels' layout: four columns of four lanes (`simd.py`)
BONE_FLOATS = 16
#: batch threads: both cores of the 2-core machine measured faster than one, even shared
DEFAULT_THREADS = min(2, os.cpu_count() or 1)
#: vertex-frames from which a batch's frames are split over `threads` threads of the pool
#: (below, waking the pool costs more than the split saves)
PARALLEL_MIN_WORK = 65536
#: one frame of a mesh this large is split with the helper thread when it is spinning (a
#: few microseconds to hand over; below, the frame is too short for that to pay)
SPLIT_MIN_VERTICES = 4096

KernelFn = Callable[..., None]


@dataclass(frozen=True)
class Kernels:
    """The compiled kernels (numba dispatchers, `simd.py`) and whether they are disk-cached."""

    decode_frame: KernelFn  # z, x0, basis, A, rest, index, weight, out
    decode_frames: KernelFn  # Z (T, d), x0, basis, A (T, 16K), rest, ..., out (T, 3N), lo, hi
    skin_frames: KernelFn  # A (T, 16K), rest, index, weight, out (T, 3N), lo, hi
    bones_rows: KernelFn  # Z (T, d), x0, basis, A (T, 16K), lo, hi
    decode_split: KernelFn  # ctl, then decode_frame's arguments -> whether it was split
    serve: KernelFn  # ctl: the helper thread's loop
    cached: bool


_lock = threading.Lock()
_kernels: Kernels | None = None


def kernels() -> Kernels:
    """Compile (first call) or return the kernels; thread-safe."""
    global _kernels
    if _kernels is None:
        with _lock:
            if _kernels is None:
                _kernels = _compile()
    return _kernels


def _compile() -> Kernels:
    from dynsurf.codec.skin import simd  # imports numba

    try:
        fns, cached = simd.compile_kernels(cache=True), True
    except (RuntimeError, OSError):  # numba: "cannot cache function ...: no locator"
        fns, cached = simd.compile_kernels(cache=False), False
    return Kernels(*fns, cached=cached)


def bones16(A: np.ndarray) -> np.ndarray:
    """Bones `(..., K, 3, 4)` (rows `[L | t]`) -> the kernels' layout `(..., K, 16)` float32:
    columns of four lanes, the fourth 0."""
    A = np.asarray(A, np.float32)
    out = np.zeros((*A.shape[:-2], 4, 4), np.float32)
    out[..., :3] = np.swapaxes(A, -1, -2)
    return out.reshape(*A.shape[:-2], BONE_FLOATS)


def bones34(A16: np.ndarray) -> np.ndarray:
    """The kernels' layout `(..., K, 16)` -> bones `(..., K, 3, 4)` float32 (a copy)."""
    A = np.asarray(A16).reshape(*A16.shape[:-1], 4, 4)[..., :3]
    return np.ascontiguousarray(np.swapaxes(A, -1, -2))


# ---------------------------------------------------------------------------- the decoder


class SkinDecoder:
    """Linear blend skinning with bones linear in a latent, on the compiled kernels.

    rest `(N, 3)`, index `(N, J)` int (any bone count up to 65535), weight `(N, J)`;
    x0 `(K, 3, 4)` and basis `(d, K, 3, 4)` the bones at z = 0 and their latent basis
    (`A_k(z) = x0_k + sum_j z_j basis_jk`). Kept in the kernels' layouts (`simd.py`):
    rest `(N, 4)`, index/weight `(N, J4)` int32/float32 with J padded to a multiple of
    four, x0 `(16K,)`, basis `(d, 16K)` float32. ValueError when the shapes disagree, an
    index is out of range, or the rest pose or a weight is not finite (the kernels do not
    check bounds, and a decoder file is untrusted)."""

    def __init__(self, rest: np.ndarray, index: np.ndarray, weight: np.ndarray,
                 x0: np.ndarray, basis: np.ndarray):
        self.num_bones = int(x0.shape[0])
        rest = np.asarray(rest, np.float32)
        index = np.asarray(index)
        weight = np.asarray(weight, np.float32)
        n = rest.shape[0] if rest.ndim == 2 else -1
        K, d = self.num_bones, int(basis.shape[0])
        if (rest.shape != (n, 3) or index.ndim != 2 or index.shape[0] != n
                or weight.shape != index.shape or index.shape[1] < 1
                or tuple(x0.shape) != (K, 3, 4) or tuple(basis.shape) != (d, K, 3, 4)):
            raise ValueError(f"inconsistent skin: rest {rest.shape}, index {index.shape}, "
                             f"weight {weight.shape}, bones {tuple(x0.shape)}, basis "
                             f"{tuple(basis.shape)}")
        if index.size and (int(np.min(index)) < 0 or int(np.max(index)) >= K):
            raise ValueError(f"bone indices must be in [0, {K}), got "
                             f"{int(np.min(index))}..{int(np.max(index))}")
        if not (np.isfinite(rest).all() and np.isfinite(weight).all()):
            raise ValueError("the rest pose and the weights must be finite")
        pad = -index.shape[1] % 4
        # padding influences: weight 0 on the vertex's own first bone (a NaN bone elsewhere
        # must not reach this vertex)
        self.index = np.ascontiguousarray(np.concatenate(
            [index, np.repeat(index[:, :1], pad, axis=1)], axis=1), np.int32)
        self.weight = np.ascontiguousarray(np.concatenate(
            [weight, np.zeros((n, pad), np.float32)], axis=1))
        self.rest = np.ascontiguousarray(
            np.concatenate([rest, np.ones((n, 1), np.float32)], axis=1))
        self.x0 = np.ascontiguousarray(bones16(x0).reshape(-1))
        self.basis = np.ascontiguousarray(bones16(basis).reshape(d, -1))
        #: threads for calls of at least PARALLEL_MIN_WORK vertex-frames
        self.threads = DEFAULT_THREADS

    @property
    def num_vertices(self) -> int:
        return int(self.rest.shape[0])

    def _parts(self, frames: int) -> int:
        """Threads for a batch of `frames` frames: 1 below PARALLEL_MIN_WORK vertex-frames."""
        if frames * self.num_vertices < PARALLEL_MIN_WORK:
            return 1
        return max(1, min(self.threads, frames))

    def _by_frames(self, frames: int, run: Callable[[int, int], None]) -> None:
        """`run(lo, hi)` over the frame ranges of a batch, on the pool when it is large."""
        parts = self._parts(frames)
        if parts == 1:
            run(0, frames)
            return
        list(_pool(parts).map(lambda p: run(frames * p // parts, frames * (p + 1) // parts),
                              range(parts)))

    def bones(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` / `(d,)` -> bones `(T, K, 3, 4)` / `(K, 3, 4)` float32 (the
        compiled GEMV, no BLAS)."""
        z = np.ascontiguousarray(latents, np.float32)
        Z = z.reshape(-1, z.shape[-1])
        k = kernels()
        A = np.empty((len(Z), self.x0.shape[0]), np.float32)
        self._by_frames(len(Z), lambda lo, hi: k.bones_rows(Z, self.x0, self.basis, A, lo, hi))
        out = bones34(A.reshape(len(A), self.num_bones, BONE_FLOATS))
        return out[0] if z.ndim == 1 else out

    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` / `(d,)` -> frames `(T, N, 3)` / `(N, 3)` float32: one frame on
        this thread, split with the helper when it spins; a batch's frames over the pool."""
        z = np.ascontiguousarray(latents, np.float32)
        n = self.rest.shape[0]
        k = _kernels or kernels()
        if z.ndim == 1:  # the common case: kept short
            out = np.empty(3 * n, np.float32)
            A = np.empty(self.x0.shape, np.float32)
            if n >= SPLIT_MIN_VERTICES and self.threads > 1:
                h = _helper()
                if h.lock.acquire(blocking=False):  # one split frame at a time
                    try:
                        k.decode_split(h.ctl, z, self.x0, self.basis, A, self.rest,
                                       self.index, self.weight, out)
                        h.wake()  # it spins for the next frame
                    finally:
                        h.lock.release()
                    return out.reshape(n, 3)
            k.decode_frame(z, self.x0, self.basis, A, self.rest, self.index, self.weight,
                           out)
            return out.reshape(n, 3)
        T = len(z)
        out = np.empty((T, n, 3), np.float32)
        flat = out.reshape(T, 3 * n)
        A = np.empty((T, self.x0.shape[0]), np.float32)
        self._by_frames(T, lambda lo, hi: k.decode_frames(
            z, self.x0, self.basis, A, self.rest, self.index, self.weight, flat, lo, hi))
        return out

    def skin(self, bones: np.ndarray) -> np.ndarray:
        """Bones `(T, K, 3, 4)` / `(K, 3, 4)` -> frames `(T, N, 3)` / `(N, 3)` float32."""
        A = np.asarray(bones, np.float32)
        A16 = np.ascontiguousarray(bones16(A.reshape(-1, self.num_bones, 3, 4)).reshape(
            -1, self.num_bones * BONE_FLOATS))
        k = kernels()
        T, n = len(A16), self.num_vertices
        out = np.empty((T, n, 3), np.float32)
        flat = out.reshape(T, 3 * n)
        self._by_frames(T, lambda lo, hi: k.skin_frames(A16, self.rest, self.index,
                                                        self.weight, flat, lo, hi))
        return out[0] if A.ndim == 3 else out


class _Helper:
    """The one helper thread that takes half of a frame (`simd._decode_split`): it spins in
    compiled code for about a millisecond after each job (`simd.SPIN_TICKS`), then parks on
    an Event until the next caller wakes it; a caller that finds it parked decodes the
    frame alone, so an idle process burns nothing and a first frame waits for no thread.
    A daemon thread: at exit it is at most a millisecond from parking."""

    def __init__(self) -> None:
        from dynsurf.codec.skin import simd

        self._simd = simd
        # compiled (or loaded) here, not in the helper thread, whose compile would hold the
        # GIL while frames wait and might not reach the disk cache before a short process ends
        kernels().serve.compile(simd.SERVE_SIGNATURE)  # type: ignore[attr-defined]
        self.ctl = np.zeros(simd.CTL_SLOTS, np.int64)
        self.ctl[0] = simd.PARKED
        self.lock = threading.Lock()  # held by the one caller splitting a frame
        self._event = threading.Event()
        self._thread: threading.Thread | None = None

    def wake(self) -> None:
        """Make a parked helper spin again (the caller holds `lock`)."""
        if self.ctl[0] != self._simd.PARKED:
            return
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="dynsurf-skin-helper",
                                            daemon=True)
            self._thread.start()
        self.ctl[0] = self._simd.SPIN  # parked: the helper is not reading it
        self._event.set()

    def _run(self) -> None:
        serve = kernels().serve
        while True:
            self._event.wait()
            self._event.clear()
            serve(self.ctl)


_helpers: list[_Helper] = []


def _helper() -> _Helper:
    kernels()  # before the lock: `_Helper` reads them, and `_lock` is not re-entrant
    with _lock:
        if not _helpers:
            _helpers.append(_Helper())
        return _helpers[0]


_pools: dict[int, ThreadPoolExecutor] = {}


def _forget_pools() -> None:  # a forked child has none of the parent's threads
    _pools.clear()
    _helpers.clear()


if hasattr(os, "register_at_fork"):  # POSIX only (Windows has no fork)
    os.register_at_fork(after_in_child=_forget_pools)


def _pool(threads: int) -> ThreadPoolExecutor:
    with _lock:
        if threads not in _pools:
            _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="dynsurf-skin")
        return _pools[threads]
