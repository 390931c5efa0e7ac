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

from typing import Any

import numba
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic

#: the fast-math flags of every vector operation (no nnan/ninf: NaN bones propagate)
_FLAGS = ("reassoc", "contract")
#: numba's flags for the kernels' own (scalar) code, the same promise
FASTMATH = {"reassoc", "contract", "arcp", "nsz"}
#: vertices per block of the batch kernel: a block's rest, index and weight rows (48 B a
#: vertex) stay in L1 while it runs through every frame's bones
VERTEX_BLOCK = 256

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
        zero = ir.Constant(_V8, [0.0] * 8)

        def vertex(i: Any, last: bool) -> None:
            builder.store(zero, acc_lo)
            builder.store(zero, acc_hi)
            row = builder.mul(i, J)
            with cgutils.for_range(builder, groups) as g:
                base = builder.add(row, builder.mul(g.index, _I64(4)))
                iv = _vload(builder, pix, base, _I4)
                wv = _vload(builder, pw, base, _V4)
                lo8, hi8 = builder.load(acc_lo), builder.load(acc_hi)
                for j in range(4):
                    b = builder.shl(builder.sext(builder.extract_element(iv, _I32(j)), _I64),
                                    _I64(4))
                    w = builder.shuffle_vector(wv, wv, _mask([j] * 8))
                    lo8 = builder.fadd(lo8, builder.fmul(w, _vload(builder, pA, b, _V8),
                                                         flags=_FLAGS), flags=_FLAGS)
                    hi8 = builder.fadd(hi8, builder.fmul(
                        w, _vload(builder, pA, builder.add(b, _I64(8)), _V8), flags=_FLAGS),
                        flags=_FLAGS)
                builder.store(lo8, acc_lo)
                builder.store(hi8, acc_hi)
            r = _vload(builder, pr, builder.mul(i, _I64(4)), _V4)
            xy = builder.shuffle_vector(r, r, _mask([0, 0, 0, 0, 1, 1, 1, 1]))
            zw = builder.shuffle_vector(r, r, _mask([2, 2, 2, 2, 3, 3, 3, 3]))
            p = builder.fadd(builder.fmul(builder.load(acc_lo), xy, flags=_FLAGS),
                             builder.fmul(builder.load(acc_hi), zw, flags=_FLAGS), flags=_FLAGS)
            o = builder.fadd(builder.shuffle_vector(p, p, _mask([0, 1, 2, 3])),
                             builder.shuffle_vector(p, p, _mask([4, 5, 6, 7])), flags=_FLAGS)
            dst = builder.gep(po, [builder.mul(i, _I64(3))])
            if last:
                for c in range(3):
                    builder.store(builder.extract_element(o, _I32(c)),
                                  builder.gep(dst, [_I64(c)]))
            else:
                builder.store(o, builder.bitcast(dst, _V4.as_pointer()), align=4)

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


# ---------------------------------------------------------------------------- the kernels
# numba compiles these at their first call (`kernel.kernels`); they release the GIL.


def _decode_frame(z: Any, x0: Any, basis: Any, A: Any, rest: Any, index: Any, weight: Any,
                  out: Any) -> None:
    """One frame: bones A `(16K,)` = x0 + z `(d,)` @ basis `(d, 16K)`, then the skin of
    every vertex -> out `(3N,)`."""
    bones_into(z, x0, basis, A)  # type: ignore[call-arg]  # numba intrinsics: typingctx
    skin_range(A, rest, index, weight, out, 0, rest.shape[0])


def _skin_frames(A: Any, rest: Any, index: Any, weight: Any, out: Any, lo: int,
                 hi: int) -> None:
    """T frames of vertices `lo..hi`: bones A `(T, 16K)` -> out `(T, 3N)` at `3lo..3hi`, in
    blocks of `VERTEX_BLOCK` vertices, each through every frame."""
    for b0 in range(lo, hi, VERTEX_BLOCK):
        b1 = min(hi, b0 + VERTEX_BLOCK)
        for t in range(A.shape[0]):
            skin_range(A[t], rest, index, weight, out[t], b0, b1)  # type: ignore[call-arg]


def _bones_rows(Z: Any, x0: Any, basis: Any, A: Any, lo: int, hi: int) -> None:
    """Frames `lo..hi` of a batch's bones: A `(T, 16K)` rows = x0 + Z `(T, d)` @ basis."""
    for t in range(lo, hi):
        bones_into(Z[t], x0, basis, A[t])  # type: ignore[call-arg]


def compile_kernels(cache: bool) -> tuple[Any, Any, Any]:
    """(decode_frame, skin_frames, bones_rows) numba dispatchers; `cache`: numba's disk
    cache (RuntimeError/OSError where it has nowhere to write)."""
    jit = numba.njit(fastmath=FASTMATH, nogil=True, cache=cache)
    return jit(_decode_frame), jit(_skin_frames), jit(_bones_rows)
