"""The dynsurf decoder's machine code: two loop bodies written as LLVM vector IR (numba
intrinsics) and the numba kernels that call them; imported by `kernel.py` on the first
decode only (it loads numba).

Why IR: the vertex body is a blend of 4 x 4 matrices and a 4-lane transform, which LLVM
turns into 8-lane FMAs only when it is handed vectors. Written as scalar Python, numba's
compile either leaves it scalar (2-3x slower) or, with the SLP vectoriser and the body
unrolled, takes 20-40 s a kernel; these bodies compile in about a second all told.

Layouts (`kernel.SkinDecoder` builds them): a bone is 16 float32, its columns
`[L e0 | L e1 | L e2 | t]` each padded to four lanes with a zero (`A_k[c, a]` at
`16k + 4a + c`); rest `(N, 4)` float32 rows `(x, y, z, 1)`; index `(N, J4)` int32 and
weight `(N, J4)` float32, J4 a multiple of four (padding: weight 0 on the vertex's own
first bone, so a NaN bone elsewhere never reaches it); frames `(3N,)` float32, `(x, y, z)`
per vertex.

Floating point: reassociation and FMA contraction, no `nnan`/`ninf`: a NaN or infinite
bone reaches exactly the vertices it skins."""

from __future__ import annotations

import platform
from typing import Any

import numba
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic, register_jitable

#: the fast-math flags of every vector operation (no nnan/ninf: NaN bones propagate)
_FLAGS = ("reassoc", "contract")
#: numba's flags for the kernels' own (scalar) code, the same promise
FASTMATH = {"reassoc", "contract", "arcp", "nsz"}

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_F32 = ir.FloatType()
_V8 = ir.VectorType(_F32, 8)
_V4 = ir.VectorType(_F32, 4)
_I4 = ir.VectorType(_I32, 4)


def _mask(lanes: list[int]) -> ir.Constant:
    return ir.Constant(ir.VectorType(_I32, len(lanes)), lanes)


def _vload(builder: ir.IRBuilder, ptr: Any, offset: Any, ty: ir.VectorType) -> Any:
    """An unaligned vector load of `ty` at `ptr + offset` (elements)."""
    return builder.load(builder.bitcast(builder.gep(ptr, [offset]), ty.as_pointer()), align=4)


def _is(ty: Any, dtype: Any, ndim: int) -> bool:
    return isinstance(ty, nt.Array) and ty.dtype == dtype and ty.ndim == ndim and ty.layout == "C"


def _influences(builder: ir.IRBuilder, pix: Any, pw: Any, base: Any) -> tuple[list, list]:
    """Four influences at `base` of index/weight: the bones' offsets `16 b_j` and the
    weights broadcast to 8 lanes (one 4-lane load of each)."""
    iv = _vload(builder, pix, base, _I4)
    wv = _vload(builder, pw, base, _V4)
    return ([builder.shl(builder.sext(builder.extract_element(iv, _I32(j)), _I64), _I64(4))
             for j in range(4)],
            [builder.shuffle_vector(wv, wv, _mask([j] * 8)) for j in range(4)])


def _blend(builder: ir.IRBuilder, pA: Any, frame: Any, bs: list, ws: list, lo8: Any,
           hi8: Any) -> tuple[Any, Any]:
    """`lo8 | hi8` plus `sum_j w_j A_bj`, the bones of the frame at offset `frame` of A."""
    for b, w in zip(bs, ws, strict=True):
        at = builder.add(frame, b)
        lo8 = builder.fadd(lo8, builder.fmul(w, _vload(builder, pA, at, _V8), flags=_FLAGS),
                           flags=_FLAGS)
        hi8 = builder.fadd(hi8, builder.fmul(
            w, _vload(builder, pA, builder.add(at, _I64(8)), _V8), flags=_FLAGS), flags=_FLAGS)
    return lo8, hi8


#: the sums' start: -0.0, so that `-0.0 + x` folds to x (exact, no `nsz` needed)
_ZERO8 = ir.Constant(_V8, [-0.0] * 8)


def _rest_lanes(builder: ir.IRBuilder, pr: Any, i: Any) -> tuple[Any, Any]:
    """Vertex i's rest `(x, y, z, 1)` as the two 8-lane factors `(x x x x y y y y)` and
    `(z z z z 1 1 1 1)` of its blended columns."""
    r = _vload(builder, pr, builder.mul(i, _I64(4)), _V4)
    return (builder.shuffle_vector(r, r, _mask([0, 0, 0, 0, 1, 1, 1, 1])),
            builder.shuffle_vector(r, r, _mask([2, 2, 2, 2, 3, 3, 3, 3])))


def _transform_store(builder: ir.IRBuilder, lo8: Any, hi8: Any, xy: Any, zw: Any, dst: Any,
                     last: bool) -> None:
    """The blended columns `lo8 | hi8` applied to the rest lanes, stored at `dst`: four
    lanes (the fourth, zero, on the next vertex's x), or three for a range's last vertex."""
    p = builder.fadd(builder.fmul(lo8, xy, flags=_FLAGS), builder.fmul(hi8, zw, flags=_FLAGS),
                     flags=_FLAGS)
    o = builder.fadd(builder.shuffle_vector(p, p, _mask([0, 1, 2, 3])),
                     builder.shuffle_vector(p, p, _mask([4, 5, 6, 7])), flags=_FLAGS)
    if last:
        for c in range(3):
            builder.store(builder.extract_element(o, _I32(c)), builder.gep(dst, [_I64(c)]))
    else:
        builder.store(o, builder.bitcast(dst, _V4.as_pointer()), align=4)


@intrinsic
def skin_range(typingctx: Any, A: Any, rest: Any, index: Any, weight: Any, out: Any,
               lo: Any, hi: Any) -> Any:
    """Vertices `lo..hi` of one frame: bones A `(16K,)`, rest `(N, 4)`, index/weight
    `(N, J4)` -> out `(3N,)` at `3lo..3hi`. A vertex sums `w_j A_bj` as two 8-lane vectors
    (columns 0-1 and 2-3), applies the sum to `(x, y, z, 1)` and stores four lanes: the
    fourth (zero) lands on the next vertex's x, which that vertex then writes; the range's
    last vertex stores three, so ranges never touch."""
    f32 = nt.float32
    if not (_is(A, f32, 1) and _is(rest, f32, 2) and _is(index, nt.int32, 2)
            and _is(weight, f32, 2) and _is(out, f32, 1)
            and isinstance(lo, nt.Integer) and isinstance(hi, nt.Integer)):
        return None
    sig = nt.void(A, rest, index, weight, out, nt.int64, nt.int64)

    def codegen(context: Any, builder: ir.IRBuilder, signature: Any, args: Any) -> Any:
        tys = signature.args
        pA, pr, po = (context.make_array(tys[k])(context, builder, args[k]).data
                      for k in (0, 1, 4))
        ix = context.make_array(tys[2])(context, builder, args[2])
        pix = ix.data
        pw = context.make_array(tys[3])(context, builder, args[3]).data
        J = builder.extract_value(ix.shape, 1)
        groups = builder.udiv(J, _I64(4))
        lo_, hi_ = args[5], args[6]
        acc_lo = cgutils.alloca_once(builder, _V8)
        acc_hi = cgutils.alloca_once(builder, _V8)
        def vertex(i: Any, last: bool, one_group: bool) -> None:
            row = builder.mul(i, J)
            if one_group:  # J4 = 4, the common case: straight-line code
                lo8, hi8 = _blend(builder, pA, _I64(0), *_influences(builder, pix, pw, row),
                                  _ZERO8, _ZERO8)
            else:
                builder.store(_ZERO8, acc_lo)
                builder.store(_ZERO8, acc_hi)
                with cgutils.for_range(builder, groups) as g:
                    base = builder.add(row, builder.mul(g.index, _I64(4)))
                    lo8, hi8 = _blend(builder, pA, _I64(0),
                                      *_influences(builder, pix, pw, base),
                                      builder.load(acc_lo), builder.load(acc_hi))
                    builder.store(lo8, acc_lo)
                    builder.store(hi8, acc_hi)
                lo8, hi8 = builder.load(acc_lo), builder.load(acc_hi)
            xy, zw = _rest_lanes(builder, pr, i)
            _transform_store(builder, lo8, hi8, xy, zw,
                             builder.gep(po, [builder.mul(i, _I64(3))]), last)

        end = builder.sub(hi_, _I64(1))
        with builder.if_else(builder.icmp_signed("==", groups, _I64(1))) as (one, many):
            for block, one_group in ((one, True), (many, False)):
                with block:
                    with cgutils.for_range(builder, end, start=lo_) as loop:
                        vertex(loop.index, False, one_group)
                    with builder.if_then(builder.icmp_signed("<", lo_, hi_)):
                        vertex(end, True, one_group)
        return context.get_dummy_value()

    return sig, codegen


#: frames a vertex is taken through at once in batches (`skin_frames4`)
FRAMES_AT_ONCE = 4


@intrinsic
def skin_frames4(typingctx: Any, A: Any, rest: Any, index: Any, weight: Any, out: Any,
                 t0: Any, lo: Any, hi: Any) -> Any:
    """`skin_range` of frames `t0..t0+4` at once, J4 = 4 only: bones A `(T, 16K)`, out
    `(T, 3N)`. A vertex's index, weights and rest position are loaded once for the four
    frames (17 loads a vertex-frame become 10), each frame's bones stay in L1."""
    f32 = nt.float32
    if not (_is(A, f32, 2) and _is(rest, f32, 2) and _is(index, nt.int32, 2)
            and _is(weight, f32, 2) and _is(out, f32, 2)
            and all(isinstance(t, nt.Integer) for t in (t0, lo, hi))):
        return None
    sig = nt.void(A, rest, index, weight, out, nt.int64, nt.int64, nt.int64)

    def codegen(context: Any, builder: ir.IRBuilder, signature: Any, args: Any) -> Any:
        tys = signature.args
        arrays = [context.make_array(tys[k])(context, builder, args[k]) for k in range(5)]
        pA, pr, pix, pw, po = (a.data for a in arrays)
        m = builder.extract_value(arrays[0].shape, 1)  # 16K
        row_out = builder.extract_value(arrays[4].shape, 1)  # 3N
        t0_, lo_, hi_ = args[5], args[6], args[7]
        bases = [builder.mul(builder.add(t0_, _I64(f)), m) for f in range(FRAMES_AT_ONCE)]
        outs = [builder.mul(builder.add(t0_, _I64(f)), row_out) for f in range(FRAMES_AT_ONCE)]

        def vertex(i: Any, last: bool) -> None:
            bs, ws = _influences(builder, pix, pw, builder.mul(i, _I64(4)))
            xy, zw = _rest_lanes(builder, pr, i)
            for f in range(FRAMES_AT_ONCE):
                lo8, hi8 = _blend(builder, pA, bases[f], bs, ws, _ZERO8, _ZERO8)
                _transform_store(builder, lo8, hi8, xy, zw, builder.gep(
                    po, [builder.add(outs[f], builder.mul(i, _I64(3)))]), last)

        end = builder.sub(hi_, _I64(1))
        with cgutils.for_range(builder, end, start=lo_) as loop:
            vertex(loop.index, False)
        with builder.if_then(builder.icmp_signed("<", lo_, hi_)):
            vertex(end, True)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def bones_into(typingctx: Any, z: Any, x0: Any, basis: Any, A: Any) -> Any:
    """A `(m,)` = x0 `(m,)` + z `(d,)` @ basis `(d, m)`, m a multiple of 16: the bones'
    GEMV, in column blocks of 64 (eight 8-lane accumulators held over the d rows), then 16."""
    f32 = nt.float32
    if not (_is(z, f32, 1) and _is(x0, f32, 1) and _is(basis, f32, 2) and _is(A, f32, 1)):
        return None
    sig = nt.void(z, x0, basis, A)

    def codegen(context: Any, builder: ir.IRBuilder, signature: Any, args: Any) -> Any:
        tys = signature.args
        pz, px, pA = (context.make_array(tys[k])(context, builder, args[k]).data
                      for k in (0, 1, 3))
        B = context.make_array(tys[2])(context, builder, args[2])
        pB = B.data
        d = builder.extract_value(B.shape, 0)
        m = builder.extract_value(B.shape, 1)
        wide = builder.mul(builder.udiv(m, _I64(64)), _I64(64))

        def blocks(start: Any, stop: Any, vectors: int) -> None:
            accs = [cgutils.alloca_once(builder, _V8) for _ in range(vectors)]
            with cgutils.for_range_slice(builder, start, stop, _I64(8 * vectors)) as (q, _):
                for v, acc in enumerate(accs):
                    builder.store(_vload(builder, px, builder.add(q, _I64(8 * v)), _V8), acc)
                with cgutils.for_range(builder, d) as k:
                    zk = builder.load(builder.gep(pz, [k.index]))
                    zs = builder.shuffle_vector(
                        builder.insert_element(ir.Constant(_V8, ir.Undefined), zk, _I32(0)),
                        ir.Constant(_V8, ir.Undefined), _mask([0] * 8))
                    row = builder.add(builder.mul(k.index, m), q)
                    for v, acc in enumerate(accs):
                        b = _vload(builder, pB, builder.add(row, _I64(8 * v)), _V8)
                        builder.store(builder.fadd(builder.load(acc),
                                                   builder.fmul(zs, b, flags=_FLAGS),
                                                   flags=_FLAGS), acc)
                for v, acc in enumerate(accs):
                    dst = builder.gep(pA, [builder.add(q, _I64(8 * v))])
                    builder.store(builder.load(acc), builder.bitcast(dst, _V8.as_pointer()),
                                  align=4)

        blocks(_I64(0), wide, 8)
        blocks(wide, m, 2)
        return context.get_dummy_value()

    return sig, codegen


# ---------------------------------------------------------------------------- the helper
# One frame split between the calling thread and one helper thread that spins, waiting for
# work, for about a millisecond after each job, then parks in Python (`kernel._Helper`).
# Its control block `ctl` (int64): the state at 0, a job's arrays and range after it.

#: helper states (`ctl[0]`): spinning and free / a caller is writing a job / job posted /
#: the helper runs it / the helper left its spin loop (parked in Python)
SPIN, CLAIMED, JOB, RUNNING, PARKED = 0, 1, 2, 3, 4
#: `ctl` slots of a job: bones, rest, index, weight, out (addresses), vertices, J4, range
_A, _REST, _INDEX, _WEIGHT, _OUT, _N, _J, _LO, _HI, _M = range(1, 11)
CTL_SLOTS = 11
#: the helper loop's one signature (a C-contiguous int64 control block), compiled on the
#: caller's thread before the helper starts
SERVE_SIGNATURE = (nt.int64[::1],)
#: cycle-counter ticks the helper spins after its last job before it parks (about 1 ms
#: at 2-3 GHz), and the iterations it spins where the counter reads 0 (no counter)
SPIN_TICKS = 2_500_000
SPIN_ITERATIONS = 1_000_000


def _slot(builder: ir.IRBuilder, context: Any, ty: Any, arr: Any, i: Any) -> Any:
    return builder.gep(context.make_array(ty)(context, builder, arr).data, [i])


@intrinsic
def _load_acquire(typingctx: Any, ctl: Any, i: Any) -> Any:
    if not (_is(ctl, nt.int64, 1) and isinstance(i, nt.Integer)):
        return None

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        return builder.load_atomic(_slot(builder, context, sig.args[0], args[0], args[1]),
                                   "acquire", 8)

    return nt.int64(ctl, nt.int64), codegen


@intrinsic
def _store_release(typingctx: Any, ctl: Any, i: Any, v: Any) -> Any:
    if not (_is(ctl, nt.int64, 1) and isinstance(i, nt.Integer) and isinstance(v, nt.Integer)):
        return None

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        builder.store_atomic(args[2], _slot(builder, context, sig.args[0], args[0], args[1]),
                             "release", 8)
        return context.get_dummy_value()

    return nt.void(ctl, nt.int64, nt.int64), codegen


@intrinsic
def _swap(typingctx: Any, ctl: Any, i: Any, old: Any, new: Any) -> Any:
    """Compare-and-swap `ctl[i]` from `old` to `new`; whether it did."""
    if not (_is(ctl, nt.int64, 1) and all(isinstance(t, nt.Integer) for t in (i, old, new))):
        return None

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        res = builder.cmpxchg(_slot(builder, context, sig.args[0], args[0], args[1]),
                              args[2], args[3], "acq_rel", "acquire")
        return builder.extract_value(res, 1)

    return nt.boolean(ctl, nt.int64, nt.int64, nt.int64), codegen


_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


@intrinsic
def _pause(typingctx: Any) -> Any:
    """The spin-wait hint (x86 `pause`; nothing elsewhere)."""

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        if _X86:
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause")
            builder.call(fn, [])
        return context.get_dummy_value()

    return nt.void(), codegen


@intrinsic
def _ticks(typingctx: Any) -> Any:
    """The CPU's cycle counter (`llvm.readcyclecounter`; 0 where there is none)."""

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_I64, []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])

    return nt.int64(), codegen


def _pointer_at(dtype: Any, lltype: ir.Type) -> Any:
    """An intrinsic: the `dtype` pointer at an address (a job's array, `arr.ctypes.data`)."""

    def typer(typingctx: Any, addr: Any) -> Any:
        if not isinstance(addr, nt.Integer):
            return None

        def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], lltype.as_pointer())

        return nt.CPointer(dtype)(nt.int64), codegen

    typer.__name__ = f"_{dtype}_at"
    return intrinsic(typer)


_f32_at = _pointer_at(nt.float32, _F32)
_i32_at = _pointer_at(nt.int32, _I32)


# ---------------------------------------------------------------------------- the kernels
# numba compiles these at their first call (`kernel.kernels`); they release the GIL.


def _decode_frame(z: Any, x0: Any, basis: Any, A: Any, rest: Any, index: Any, weight: Any,
                  out: Any) -> None:
    """One frame: bones A `(16K,)` = x0 + z `(d,)` @ basis `(d, 16K)`, then the skin of
    every vertex -> out `(3N,)`."""
    bones_into(z, x0, basis, A)
    skin_range(A, rest, index, weight, out, 0, rest.shape[0])


def _decode_frames(Z: Any, x0: Any, basis: Any, A: Any, rest: Any, index: Any, weight: Any,
                   out: Any, lo: int, hi: int) -> None:
    """Frames `lo..hi` of a batch: latents Z `(T, d)` -> bones A `(T, 16K)` (scratch), then
    `_skin_frames` -> out `(T, 3N)`."""
    for t in range(lo, hi):
        bones_into(Z[t], x0, basis, A[t])
    _skin_rows(A, rest, index, weight, out, lo, hi)


def _skin_frames(A: Any, rest: Any, index: Any, weight: Any, out: Any, lo: int,
                 hi: int) -> None:
    """Frames `lo..hi` of given bones A `(T, 16K)` -> out `(T, 3N)`."""
    _skin_rows(A, rest, index, weight, out, lo, hi)


@register_jitable
def _skin_rows(A: Any, rest: Any, index: Any, weight: Any, out: Any, lo: int,
               hi: int) -> None:
    """Frames `lo..hi` of bones A `(T, 16K)` -> out `(T, 3N)`: four at a time where J4 = 4
    (`skin_frames4`), the rest one by one (inlined into the kernels that call it)."""
    n = rest.shape[0]
    t = lo
    if index.shape[1] == 4:
        while t + FRAMES_AT_ONCE <= hi:
            skin_frames4(A, rest, index, weight, out, t, 0, n)
            t += FRAMES_AT_ONCE
    for u in range(t, hi):
        skin_range(A[u], rest, index, weight, out[u], 0, n)


def _bones_rows(Z: Any, x0: Any, basis: Any, A: Any, lo: int, hi: int) -> None:
    """Frames `lo..hi` of a batch's bones: A `(T, 16K)` rows = x0 + Z `(T, d)` @ basis."""
    for t in range(lo, hi):
        bones_into(Z[t], x0, basis, A[t])


def _serve(ctl: Any) -> None:
    """The helper thread's loop: run each posted job, spin while free, and return (parked)
    once free for `SPIN_TICKS` cycle-counter ticks (or `SPIN_ITERATIONS` spins)."""
    spins = 0
    t0: int = _ticks()
    while True:
        state = _load_acquire(ctl, 0)
        if state == JOB and _swap(ctl, 0, JOB, RUNNING):
            n, J, m = ctl[_N], ctl[_J], ctl[_M]
            skin_range(numba.carray(_f32_at(ctl[_A]), m),
                       numba.carray(_f32_at(ctl[_REST]), (n, 4)),
                       numba.carray(_i32_at(ctl[_INDEX]), (n, J)),
                       numba.carray(_f32_at(ctl[_WEIGHT]), (n, J)),
                       numba.carray(_f32_at(ctl[_OUT]), 3 * n),
                       ctl[_LO], ctl[_HI])
            _store_release(ctl, 0, SPIN)
            spins = 0
            t0 = _ticks()
        elif state == SPIN:
            spins += 1
            t = _ticks()
            if ((t - t0 > SPIN_TICKS if t != 0 else spins > SPIN_ITERATIONS)
                    and _swap(ctl, 0, SPIN, PARKED)):
                return
        elif state == PARKED:
            return
        _pause()


def _decode_split(ctl: Any, z: Any, x0: Any, basis: Any, A: Any, rest: Any, index: Any,
                  weight: Any, out: Any) -> bool:
    """`_decode_frame` with the second half of the vertices posted to the helper when it is
    spinning (else all on this thread); whether it was. A job the helper has not started
    when this thread is done with its half is taken back, so a descheduled helper never
    holds the frame up."""
    bones_into(z, x0, basis, A)
    n = rest.shape[0]
    if not _swap(ctl, 0, SPIN, CLAIMED):
        skin_range(A, rest, index, weight, out, 0, n)
        return False
    half = n // 2
    ctl[_A], ctl[_REST], ctl[_INDEX] = A.ctypes.data, rest.ctypes.data, index.ctypes.data
    ctl[_WEIGHT], ctl[_OUT] = weight.ctypes.data, out.ctypes.data
    ctl[_N], ctl[_J], ctl[_LO], ctl[_HI], ctl[_M] = n, index.shape[1], half, n, A.shape[0]
    _store_release(ctl, 0, JOB)
    skin_range(A, rest, index, weight, out, 0, half)
    if _swap(ctl, 0, JOB, CLAIMED):  # not started: take it back
        skin_range(A, rest, index, weight, out, half, n)
        _store_release(ctl, 0, SPIN)
    else:  # running: wait for it to end (then SPIN, or PARKED if this thread was away long)
        while _load_acquire(ctl, 0) == RUNNING:
            _pause()
    return True


def compile_kernels(cache: bool) -> tuple[Any, Any, Any, Any, Any, Any]:
    """(decode_frame, decode_frames, skin_frames, bones_rows, decode_split, serve) numba
    dispatchers; `cache`: numba's disk cache (RuntimeError/OSError where it has nowhere
    to write)."""
    jit = numba.njit(fastmath=FASTMATH, nogil=True, cache=cache)
    return (jit(_decode_frame), jit(_decode_frames), jit(_skin_frames), jit(_bones_rows),
            jit(_decode_split), jit(_serve))
