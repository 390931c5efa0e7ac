"""Compiled linear blend skinning: the dynsurf decoder at memory speed.

The dynsurf decoder is `bones(z) = x0 + z B` (a `d x 12K` GEMV) followed by linear blend
skinning of the rest pose with J sparse weights per vertex. Decoding through that structure
costs `12Kd + 15JN` multiply-adds a frame instead of the `3Nd` of the expanded dense basis
(at the sample's d = 93, K = 64, J = 4: 0.9 M instead of 3.8 M), and reads ~0.6 MB of
per-vertex data instead of a 15 MB basis.

numba kernels (compiled on first use, see `kernels`); none of them enters BLAS, so no BLAS
thread setting matters to them:

- one frame: one fused call, the bones GEMV then a loop over vertices blending the 3 x 4
  bones; on meshes of at least `PARALLEL_MIN_VERTICES` vertices the vertex loop is split
  over `DEFAULT_THREADS` threads by numba's own threading layer (a parallel region costs a
  few microseconds, a Python thread pool tens), one such call at a time process-wide (a
  lock: numba's workqueue layer is not thread-safe), never in a forked child (GNU OpenMP
  cannot); a call that finds the lock taken, or any of those cases, runs on its own thread;
- a batch: the bones of all frames laid out `(K, 12, T)` so the per-vertex sum over
  influences is SIMD over *frames* with contiguous loads (no gathers); vertices in blocks
  of `_BLOCK` through a small tile so the `(T, N, 3)` output is written row by row; the
  vertex range is split over `DEFAULT_THREADS` threads (the kernels release the GIL).

Floating point: float32 throughout, with reassociation and FMA contraction allowed but no
`nnan`/`ninf` assumptions, so NaN or infinite bones propagate to exactly the vertices that
use them (as in the float64 reference `SkinStructure.skin`).

Compilation: the first call of each kernel compiles it (numba is imported then, not when
dynsurf is; first-call latency in docs/codec-dynsurf.md "Decode"). With `cache=True` numba
keeps the machine code next to this file in `__pycache__`, or, where the package directory
is read-only (a system site-packages), in its user-wide cache (`NUMBA_CACHE_DIR`, default
`~/.cache/numba`), and a later process loads it instead of compiling. Where no cache
directory is writable the kernels are compiled without a cache
(every process pays the compile once)."""

from __future__ import annotations

import os
import threading
import types
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

#: vertices per tile in the batch kernel (tile = 3 x _BLOCK x T floats, 12 KB)
_BLOCK = 32
#: frames per batch-kernel call (bones `(K, 12, T)` and the tile stay in L1/L2); 32 beat
#: 16, 48, 64 and 128 frames (benchmarks/decode_speed.py --sweep and the 2026-12-16 tuning)
_MAX_FRAMES = 32
#: the batch kernel runs on chunks of at least this many frames (LLVM vectorises its frame
#: loop 16 frames at a time: 8 or 12 frames run its scalar remainder, 2.7x slower than 16
#: and a little slower than frame by frame); smaller batches and the remainder of a batch
#: go frame by frame
BATCH_MIN_FRAMES = 16

#: batch threads: both cores of the 2-core machine measured faster than one, even shared
DEFAULT_THREADS = min(2, os.cpu_count() or 1)
#: a single frame's vertex loop is split over threads from this many vertices (below, the
#: parallel region's start costs more than the split saves)
PARALLEL_MIN_VERTICES = 4096

_FASTMATH = {"reassoc", "contract", "arcp", "nsz"}

KernelFn = Callable[..., None]


@dataclass(frozen=True)
class Kernels:
    """The compiled kernels (numba dispatchers) and whether they are disk-cached."""

    bones: KernelFn
    bones_batch: KernelFn
    skin_frame: KernelFn
    skin_batch: KernelFn
    decode_frame: KernelFn  # fused bones + skin of one frame, on the calling thread
    decode_frame_par: KernelFn  # the same, vertex ranges over numba's threads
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


#: numba's threading layers in the order we take them, unless NUMBA_THREADING_LAYER or
#: NUMBA_THREADING_LAYER_PRIORITY says otherwise. The workqueue first: it is always there,
#: its threads sleep between calls, and its one limit (not thread-safe) is what
#: `_parallel_lock` serialises; OpenMP would load a second libgomp beside torch's and spin
#: its workers after each call; TBB last, because its finalizer at interpreter exit spins
#: until its workers end, which on a loaded machine hung the demo's process for minutes
#: after its work was done (a system libtbb, e.g. Debian's Blender's, makes numba's
#: default order pick it)
THREADING_LAYERS = ("workqueue", "omp", "tbb")


def _parallel_twin(fn: Callable[..., None]) -> Callable[..., None]:
    """`fn`'s code as a second function under its own name: numba's disk cache keys a
    kernel by its function's qualified name, not by `parallel=True`, so the serial and the
    parallel compile of one body would share one cache entry and the parallel dispatcher
    could load the serial build (no parallel region at all on a fresh install)."""
    twin = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_parallel",
                              fn.__defaults__, fn.__closure__)
    twin.__qualname__ = fn.__qualname__ + "_parallel"
    return twin


def _compile() -> Kernels:
    import numba

    if not ({"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(os.environ)):
        numba.config.THREADING_LAYER_PRIORITY = list(THREADING_LAYERS)  # type: ignore[attr-defined]

    def jit(fn: Callable[..., None], parallel: bool = False) -> tuple[KernelFn, bool]:
        try:
            return numba.njit(fastmath=_FASTMATH, nogil=True, cache=True,
                              parallel=parallel)(fn), True
        except (RuntimeError, OSError):  # numba: "cannot cache function ...: no locator"
            return numba.njit(fastmath=_FASTMATH, nogil=True, cache=False,
                              parallel=parallel)(fn), False

    bones, c1 = jit(_bones_py)
    bones_batch, c2 = jit(_bones_batch_py)
    frame, c3 = jit(_skin_frame_py)
    batch, c4 = jit(_skin_batch_py)
    fused, c5 = jit(_decode_frame_py)
    # the same source with `prange` as numba's: its loop over vertex ranges runs in parallel
    global prange
    prange = numba.prange
    fused_par, c6 = jit(_parallel_twin(_decode_frame_py), parallel=True)
    return Kernels(bones, bones_batch, frame, batch, fused, fused_par,
                   c1 and c2 and c3 and c4 and c5 and c6)


# ---------------------------------------------------------------------------- kernel bodies
# Plain Python/numpy source compiled by numba in `_compile` (they also run, slowly, as
# Python: the tests compare both against the float64 reference).


def _bones_py(z: np.ndarray, x0: np.ndarray, basis: np.ndarray, out: np.ndarray) -> None:
    """out `(12K,)` = x0 `(12K,)` + z `(d,)` @ basis `(d, 12K)`."""
    d, m = basis.shape
    for q in range(m):
        out[q] = x0[q]
    for k in range(d):
        zk = z[k]
        for q in range(m):
            out[q] += zk * basis[k, q]


#: `range` in plain Python and in the serial compile; `numba.prange` once `_compile` ran
prange = range


def _decode_frame_py(z: np.ndarray, x0: np.ndarray, basis: np.ndarray, A: np.ndarray,
                     rest: np.ndarray, index: np.ndarray, weight: np.ndarray,
                     out: np.ndarray, parts: int) -> None:
    """One frame in one call: bones A `(12K,)` = x0 `(12K,)` + z `(d,)` @ basis `(d, 12K)`,
    then rest `(N, 3)` skinned with index/weight `(N, J)` -> out `(N, 3)`, the vertices in
    `parts` contiguous ranges (in parallel in the `parallel=True` compile)."""
    d, m = basis.shape
    for q in range(m):
        A[q] = x0[q]
    for k in range(d):
        zk = z[k]
        for q in range(m):
            A[q] += zk * basis[k, q]
    n, J = index.shape
    for p in prange(parts):
        for i in range(n * p // parts, n * (p + 1) // parts):
            x = rest[i, 0]
            y = rest[i, 1]
            w_ = rest[i, 2]
            o0 = np.float32(0.0)
            o1 = np.float32(0.0)
            o2 = np.float32(0.0)
            for j in range(J):
                b = 12 * index[i, j]
                w = weight[i, j]
                o0 += w * (A[b] * x + A[b + 1] * y + A[b + 2] * w_ + A[b + 3])
                o1 += w * (A[b + 4] * x + A[b + 5] * y + A[b + 6] * w_ + A[b + 7])
                o2 += w * (A[b + 8] * x + A[b + 9] * y + A[b + 10] * w_ + A[b + 11])
            out[i, 0] = o0
            out[i, 1] = o1
            out[i, 2] = o2


def _bones_batch_py(zT: np.ndarray, x0: np.ndarray, basis: np.ndarray,
                    out: np.ndarray) -> None:
    """out `(12K, T)` = x0 `(12K,)` + (zT `(d, T)`)^T @ basis `(d, 12K)`, transposed: the
    bones of T frames in the batch kernel's layout (frames contiguous)."""
    d, m = basis.shape
    T = zT.shape[1]
    for q in range(m):
        row = out[q]
        x = x0[q]
        for t in range(T):
            row[t] = x
        for k in range(d):
            b = basis[k, q]
            zk = zT[k]
            for t in range(T):
                row[t] += b * zk[t]


def _skin_frame_py(A: np.ndarray, rest: np.ndarray, index: np.ndarray, weight: np.ndarray,
                   out: np.ndarray) -> None:
    """One frame: bones A `(K, 12)` (rows of `[L | t]`), rest `(N, 3)`, index/weight `(N, J)`
    -> out `(N, 3)`."""
    n, J = index.shape
    for i in range(n):
        x = rest[i, 0]
        y = rest[i, 1]
        z = rest[i, 2]
        o0 = np.float32(0.0)
        o1 = np.float32(0.0)
        o2 = np.float32(0.0)
        for j in range(J):
            b = index[i, j]
            w = weight[i, j]
            o0 += w * (A[b, 0] * x + A[b, 1] * y + A[b, 2] * z + A[b, 3])
            o1 += w * (A[b, 4] * x + A[b, 5] * y + A[b, 6] * z + A[b, 7])
            o2 += w * (A[b, 8] * x + A[b, 9] * y + A[b, 10] * z + A[b, 11])
        out[i, 0] = o0
        out[i, 1] = o1
        out[i, 2] = o2


def _skin_batch_py(X: np.ndarray, rest: np.ndarray, index: np.ndarray, weight: np.ndarray,
                   out: np.ndarray, tile: np.ndarray) -> None:
    """A batch: bones X `(K, 12, T)`, rest `(N, 3)`, index/weight `(N, 4G)` (influences padded
    to groups of four with zero weights on the vertex's own first bone) -> out `(T, N, 3)`;
    tile `(3, B, T)` scratch (B vertices per block)."""
    n, J = index.shape
    T = X.shape[2]
    block = tile.shape[1]
    for i0 in range(0, n, block):
        nv = min(block, n - i0)
        for v in range(nv):
            i = i0 + v
            x = rest[i, 0]
            y = rest[i, 1]
            z = rest[i, 2]
            for g in range(0, J, 4):
                b0 = index[i, g]
                b1 = index[i, g + 1]
                b2 = index[i, g + 2]
                b3 = index[i, g + 3]
                w0 = weight[i, g]
                w1 = weight[i, g + 1]
                w2 = weight[i, g + 2]
                w3 = weight[i, g + 3]
                x0_, y0_, z0_ = w0 * x, w0 * y, w0 * z
                x1_, y1_, z1_ = w1 * x, w1 * y, w1 * z
                x2_, y2_, z2_ = w2 * x, w2 * y, w2 * z
                x3_, y3_, z3_ = w3 * x, w3 * y, w3 * z
                for c in range(3):
                    q = 4 * c
                    p00, p01, p02, p03 = X[b0, q], X[b0, q + 1], X[b0, q + 2], X[b0, q + 3]
                    p10, p11, p12, p13 = X[b1, q], X[b1, q + 1], X[b1, q + 2], X[b1, q + 3]
                    p20, p21, p22, p23 = X[b2, q], X[b2, q + 1], X[b2, q + 2], X[b2, q + 3]
                    p30, p31, p32, p33 = X[b3, q], X[b3, q + 1], X[b3, q + 2], X[b3, q + 3]
                    acc = tile[c, v]
                    if g == 0:
                        for t in range(T):
                            acc[t] = (x0_ * p00[t] + y0_ * p01[t] + z0_ * p02[t] + w0 * p03[t]
                                      + x1_ * p10[t] + y1_ * p11[t] + z1_ * p12[t] + w1 * p13[t]
                                      + x2_ * p20[t] + y2_ * p21[t] + z2_ * p22[t] + w2 * p23[t]
                                      + x3_ * p30[t] + y3_ * p31[t] + z3_ * p32[t] + w3 * p33[t])
                    else:
                        for t in range(T):
                            acc[t] += (x0_ * p00[t] + y0_ * p01[t] + z0_ * p02[t] + w0 * p03[t]
                                       + x1_ * p10[t] + y1_ * p11[t] + z1_ * p12[t] + w1 * p13[t]
                                       + x2_ * p20[t] + y2_ * p21[t] + z2_ * p22[t] + w2 * p23[t]
                                       + x3_ * p30[t] + y3_ * p31[t] + z3_ * p32[t] + w3 * p33[t])
        for t in range(T):
            o = out[t]
            for v in range(nv):
                o[i0 + v, 0] = tile[0, v, t]
                o[i0 + v, 1] = tile[1, v, t]
                o[i0 + v, 2] = tile[2, v, t]


# ---------------------------------------------------------------------------- the decoder


class SkinDecoder:
    """Linear blend skinning with bones linear in a latent, on the compiled kernels.

    rest `(N, 3)`, index `(N, J)` int (any bone count up to 65535), weight `(N, J)`;
    x0 `(K, 3, 4)` and basis `(d, K, 3, 4)` the bones at z = 0 and their latent basis
    (`A_k(z) = x0_k + sum_j z_j basis_jk`). All kept as float32 / int32 in memory.
    ValueError when the shapes disagree or an index is out of range."""

    def __init__(self, rest: np.ndarray, index: np.ndarray, weight: np.ndarray,
                 x0: np.ndarray, basis: np.ndarray):
        self.num_bones = int(x0.shape[0])
        self.rest = np.ascontiguousarray(rest, np.float32)
        self.index = np.ascontiguousarray(index, np.int64).astype(np.int32)
        self.weight = np.ascontiguousarray(weight, np.float32)
        # the kernels do not check bounds: every shape and index is checked here (a decoder
        # file is untrusted); ValueError, which a loader reports as a bad file
        n = self.rest.shape[0] if self.rest.ndim == 2 else -1
        K, d = self.num_bones, int(basis.shape[0])
        if (self.rest.shape != (n, 3) or self.index.ndim != 2 or self.index.shape[0] != n
                or self.weight.shape != self.index.shape or self.index.shape[1] < 1
                or tuple(x0.shape) != (K, 3, 4) or tuple(basis.shape) != (d, K, 3, 4)):
            raise ValueError(f"inconsistent skin: rest {self.rest.shape}, index "
                             f"{self.index.shape}, weight {self.weight.shape}, bones "
                             f"{tuple(x0.shape)}, basis {tuple(basis.shape)}")
        if self.index.size and (int(np.min(index)) < 0 or int(np.max(index)) >= K):
            raise ValueError(f"bone indices must be in [0, {K}), got "
                             f"{int(np.min(index))}..{int(np.max(index))}")
        J = self.index.shape[1]
        pad = -J % 4
        # padding influences: weight 0 on the vertex's own first bone (a NaN bone elsewhere
        # must not reach this vertex)
        self.index4 = np.ascontiguousarray(
            np.concatenate([self.index, np.repeat(self.index[:, :1], pad, axis=1)], axis=1))
        self.weight4 = np.ascontiguousarray(
            np.concatenate([self.weight, np.zeros((n, pad), np.float32)], axis=1))
        self.x0 = np.ascontiguousarray(np.asarray(x0, np.float32).reshape(-1))  # (12K,)
        d = int(basis.shape[0])
        self.basis = np.ascontiguousarray(np.asarray(basis, np.float32).reshape(d, -1))
        #: threads for batches of >= BATCH_MIN_FRAMES frames (vertex ranges); one frame, and
        #: smaller batches, always run on the calling thread only
        self.threads = DEFAULT_THREADS

    @property
    def num_vertices(self) -> int:
        return int(self.rest.shape[0])

    def _decode_frame(self, z: np.ndarray, out: np.ndarray) -> None:
        """One latent `(d,)` float32 -> out `(N, 3)` float32: the fused kernel, in parallel
        when the mesh is large, threads are allowed and no other parallel call runs."""
        k = kernels()
        A = np.empty(self.x0.shape, np.float32)
        parts = self.threads if self.num_vertices >= PARALLEL_MIN_VERTICES else 1
        if parts > 1 and _parallel_ok[0] and _parallel_lock.acquire(blocking=False):
            try:
                k.decode_frame_par(z, self.x0, self.basis, A, self.rest, self.index,
                                   self.weight, out, parts)
            finally:
                _parallel_lock.release()
            return
        k.decode_frame(z, self.x0, self.basis, A, self.rest, self.index, self.weight, out, 1)

    def bones(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` -> bones `(T, K, 3, 4)` float32 (compiled GEMVs, no BLAS)."""
        z = np.ascontiguousarray(latents, np.float32)
        if z.ndim == 1:
            out = np.empty(self.x0.shape, np.float32)
            kernels().bones(z, self.x0, self.basis, out)
            return out.reshape(self.num_bones, 3, 4)
        X = self._bones_t(z)  # (K, 12, T)
        return np.ascontiguousarray(X.transpose(2, 0, 1)).reshape(len(z), self.num_bones, 3, 4)

    def _bones_t(self, z: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` -> bones `(K, 12, T)` (frames contiguous)."""
        out = np.empty((self.x0.shape[0], len(z)), np.float32)
        kernels().bones_batch(np.ascontiguousarray(z.T), self.x0, self.basis, out)
        return out.reshape(self.num_bones, 12, len(z))

    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` / `(d,)` -> frames `(T, N, 3)` / `(N, 3)` float32."""
        z = np.ascontiguousarray(latents, np.float32)
        if z.ndim == 1:
            out = np.empty((self.num_vertices, 3), np.float32)
            self._decode_frame(z, out)
            return out
        if len(z) < BATCH_MIN_FRAMES:  # frame by frame, bones by the one-frame GEMV too
            out = np.empty((len(z), self.num_vertices, 3), np.float32)
            for t in range(len(z)):
                self._decode_frame(z[t], out[t])
            return out
        return self._skin_t(self._bones_t(z))

    def skin(self, bones: np.ndarray) -> np.ndarray:
        """Bones `(T, K, 3, 4)` / `(K, 3, 4)` -> frames `(T, N, 3)` / `(N, 3)` float32."""
        A = np.asarray(bones, np.float32)
        if A.ndim == 3:
            out = np.empty((self.num_vertices, 3), np.float32)
            kernels().skin_frame(np.ascontiguousarray(A.reshape(self.num_bones, 12)),
                                 self.rest, self.index, self.weight, out)
            return out
        return self._skin_t(A.reshape(len(A), self.num_bones, 12).transpose(1, 2, 0))

    def _skin_t(self, X: np.ndarray) -> np.ndarray:
        """Bones `(K, 12, T)` (any strides) -> frames `(T, N, 3)`: the batch kernel on chunks
        of `BATCH_MIN_FRAMES`..`_MAX_FRAMES` frames, the rest frame by frame."""
        k = kernels()
        T = X.shape[2]
        n = self.num_vertices
        out = np.empty((T, n, 3), np.float32)
        parts = max(1, min(self.threads, n // (4 * _BLOCK)))
        cuts = [n * p // parts // _BLOCK * _BLOCK for p in range(parts)] + [n]
        a = 0
        while T - a >= BATCH_MIN_FRAMES:
            b = min(T, a + _MAX_FRAMES)
            if T - b < BATCH_MIN_FRAMES and T - a <= _MAX_FRAMES + BATCH_MIN_FRAMES:
                b = T  # one chunk a little longer rather than a remainder frame by frame
            Xc = np.ascontiguousarray(X[:, :, a:b])

            def run(p: int, Xc: np.ndarray = Xc, a: int = a, b: int = b) -> None:
                lo, hi = cuts[p], cuts[p + 1]
                k.skin_batch(Xc, self.rest[lo:hi], self.index4[lo:hi], self.weight4[lo:hi],
                             out[a:b, lo:hi], np.empty((3, _BLOCK, b - a), np.float32))

            if parts == 1:
                run(0)
            else:  # the kernel releases the GIL: vertex ranges in parallel
                list(_pool(parts).map(run, range(parts)))
            a = b
        for t in range(a, T):
            k.skin_frame(np.ascontiguousarray(X[:, :, t]), self.rest, self.index, self.weight,
                         out[t])
        return out


_pools: dict[int, ThreadPoolExecutor] = {}


#: one parallel single-frame call at a time (numba's workqueue layer is not thread-safe)
_parallel_lock = threading.Lock()
#: False in a forked child: a parallel region there may abort (GNU OpenMP) or wait on the
#: parent's threads
_parallel_ok = [True]


def _forget_pools() -> None:  # a forked child has none of the parent's threads
    _pools.clear()
    _parallel_ok[0] = False


if hasattr(os, "register_at_fork"):  # POSIX only (Windows has no fork)
    os.register_at_fork(after_in_child=_forget_pools)


def _pool(threads: int) -> ThreadPoolExecutor:
    with _lock:
        if threads not in _pools:
            _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="dynsurf-skin")
        return _pools[threads]
