"""Compactions the kernels share, written with LLVM intrinsics numba has no syntax for.

:func:`compress_le8` keeps the entries of 8 consecutive candidates whose squared distance
is within a bound, packed, in order: the neighbour rows of :func:`proximity_all` and
:func:`grid_search`. It is LLVM's target-independent ``llvm.masked.compressstore``,
which LLVM compiles to one compress-store instruction where the CPU has one (AVX-512)
and to eight conditional scalar stores elsewhere: the same bytes on any CPU numba
targets, but the conditional stores branch, slower than a plain write-then-count loop.
So the kernels take it only where :data:`HAS_COMPRESS` (the CPU numba compiles for has
AVX-512F).

:func:`pack_le8` is the same packing for AVX2 (:data:`HAS_PERMD`): the 8 comparisons
give an 8-bit mask, a table row gives the kept lanes' positions, one ``vpermd`` moves them
to the front and one plain store writes all 8 lanes (the caller leaves room for them).
Without either the kernels take the plain loop. numba keys its disk cache by the CPU it
compiles for and its features, so a cache written on one kind of CPU is never loaded on
another.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ._target import target_features

__all__ = ["HAS_COMPRESS", "HAS_PERMD", "PACK_LUT", "compress_le8", "compress_close8", "pack_le8",
           "count8", "lut_row", "permd"]


# Read once, at import: the kernels compile one branch or the other.
HAS_COMPRESS = "avx512f" in target_features()
HAS_PERMD = "avx2" in target_features()


def _pack_lut() -> np.ndarray:
    """(256, 8) int32: row ``mask`` lists the set bits of ``mask``, lowest first, zero padded."""
    lut = np.zeros((256, 8), np.int32)
    for mask in range(256):
        kept = [b for b in range(8) if mask >> b & 1]
        lut[mask, :len(kept)] = kept
    return lut


# A global array: numba compiles it into the kernels as a constant.
PACK_LUT = _pack_lut()


def _c_array(a, dtype, ndim: int = 1) -> bool:
    """Whether numba type ``a`` is a C-contiguous array of ``dtype`` and ``ndim``."""
    return isinstance(a, types.Array) and a.dtype == dtype and a.ndim == ndim and a.layout == "C"


def _within8(context, builder, src, row, b, bound):
    """The 8 int32 entries of ``src[b:b + 8]`` and the <8 x i1> mask ``row[b:b + 8] <= bound``
    (``src``, ``row``: numba arrays; ``b`` int64 and ``bound`` float64 values)."""
    i32, f64 = ir.IntType(32), ir.DoubleType()
    v8i32, v8f64 = ir.VectorType(i32, 8), ir.VectorType(f64, 8)
    vals = builder.load(builder.bitcast(builder.gep(src.data, [b]), v8i32.as_pointer()), align=4)
    d2 = builder.load(builder.bitcast(builder.gep(row.data, [b]), v8f64.as_pointer()), align=8)
    lim = cgutils.get_null_value(v8f64)
    for q in range(8):
        lim = builder.insert_element(lim, bound, ir.Constant(i32, q))
    return vals, builder.fcmp_ordered("<=", d2, lim)


def count8(builder, mask):
    """The lanes set in ``mask`` (<8 x i1>, or its i8 bits), as an i64 value."""
    i8 = ir.IntType(8)
    bits = mask if mask.type == i8 else builder.bitcast(mask, i8)
    pop = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i8, [i8]), "llvm.ctpop.i8")
    return builder.zext(builder.call(pop, [bits]), ir.IntType(64))


def lut_row(context, builder, aty, ary, row):
    """Row ``row`` (an i64 value) of the (r, 8) int32 table ``ary`` (numba type ``aty``), as
    one <8 x i32> vector."""
    i64, v8i32 = ir.IntType(64), ir.VectorType(ir.IntType(32), 8)
    data = context.make_array(aty)(context, builder, ary).data
    at = builder.gep(data, [builder.mul(row, ir.Constant(i64, 8))])
    return builder.load(builder.bitcast(at, v8i32.as_pointer()), align=4)


def permd(builder, vals, perm):
    """AVX2's ``vpermd``: lane q of the result is lane ``perm[q]`` of ``vals`` (<8 x i32> each)."""
    v8i32 = ir.VectorType(ir.IntType(32), 8)
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(v8i32, [v8i32, v8i32]),
                                        "llvm.x86.avx2.permd")
    return builder.call(fn, [vals, perm])


@intrinsic
def compress_le8(typingctx, out, ne, src, row, b, bound):
    """``out[ne:]`` = the entries of ``src[b:b + 8]`` whose ``row[b:b + 8] <= bound``, in
    order (only those are written); returns ``ne`` plus their count.

    ``out``, ``src`` : 1-d C-contiguous int32; ``row`` : 1-d C-contiguous float64
    (a NaN is never within the bound). ``src`` and ``row`` must hold ``b + 8``
    entries, ``out`` room for the ones kept.
    """
    if not (_c_array(out, types.int32) and _c_array(src, types.int32)
            and _c_array(row, types.float64)):
        return None
    sig = types.int64(out, types.int64, src, row, types.int64, types.float64)

    def codegen(context, builder, signature, args):
        out_t, ne_t, src_t, row_t, b_t, bound_t = signature.args
        out_v, ne_v, src_v, row_v, b_v, bound_v = args
        ne_v = context.cast(builder, ne_v, ne_t, types.int64)
        out_a = context.make_array(out_t)(context, builder, out_v)
        vals, keep = _within8(context, builder, context.make_array(src_t)(context, builder, src_v),
                              context.make_array(row_t)(context, builder, row_v),
                              context.cast(builder, b_v, b_t, types.int64),
                              context.cast(builder, bound_v, bound_t, types.float64))
        i32 = ir.IntType(32)
        v8i32, v8i1 = ir.VectorType(i32, 8), ir.VectorType(ir.IntType(1), 8)
        mod = builder.module
        store = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.VoidType(), [v8i32, i32.as_pointer(), v8i1]),
            "llvm.masked.compressstore.v8i32")
        builder.call(store, [vals, builder.gep(out_a.data, [ne_v]), keep])
        return builder.add(ne_v, count8(builder, keep))

    return sig, codegen


@intrinsic
def compress_close8(typingctx, out_d, out_j, nc, row, src, b, thr, t_close):
    """``out_d[nc:]`` / ``out_j[nc:]`` = the entries of ``row[b:b + 8]`` / ``src[b:b + 8]``
    where ``row <= thr`` and ``row < t_close``, in order (only those are written); returns
    ``nc`` plus their count.

    ``out_d``, ``row`` : 1-d C-contiguous float64; ``out_j``, ``src`` : 1-d C-contiguous
    int64. ``src`` and ``row`` must hold ``b + 8`` entries, the outputs room for the ones kept.
    """
    if not (_c_array(out_d, types.float64) and _c_array(row, types.float64)
            and _c_array(out_j, types.int64) and _c_array(src, types.int64)):
        return None
    sig = types.int64(out_d, out_j, types.int64, row, src, types.int64, types.float64,
                      types.float64)

    def codegen(context, builder, signature, args):
        od_t, oj_t, nc_t, row_t, src_t, b_t, thr_t, tc_t = signature.args
        od_v, oj_v, nc_v, row_v, src_v, b_v, thr_v, tc_v = args
        od_a = context.make_array(od_t)(context, builder, od_v)
        oj_a = context.make_array(oj_t)(context, builder, oj_v)
        row_a = context.make_array(row_t)(context, builder, row_v)
        src_a = context.make_array(src_t)(context, builder, src_v)
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        v8i64, v8f64 = ir.VectorType(i64, 8), ir.VectorType(f64, 8)
        v8i1 = ir.VectorType(ir.IntType(1), 8)
        d2 = builder.load(builder.bitcast(builder.gep(row_a.data, [b_v]), v8f64.as_pointer()),
                          align=8)
        vals = builder.load(builder.bitcast(builder.gep(src_a.data, [b_v]), v8i64.as_pointer()),
                            align=8)
        lim = cgutils.get_null_value(v8f64)
        cap = cgutils.get_null_value(v8f64)
        for q in range(8):
            lim = builder.insert_element(lim, thr_v, ir.Constant(i32, q))
            cap = builder.insert_element(cap, tc_v, ir.Constant(i32, q))
        keep = builder.and_(builder.fcmp_ordered("<=", d2, lim),
                            builder.fcmp_ordered("<", d2, cap))
        mod = builder.module
        store_d = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.VoidType(), [v8f64, f64.as_pointer(), v8i1]),
            "llvm.masked.compressstore.v8f64")
        store_j = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.VoidType(), [v8i64, i64.as_pointer(), v8i1]),
            "llvm.masked.compressstore.v8i64")
        builder.call(store_d, [d2, builder.gep(od_a.data, [nc_v]), keep])
        builder.call(store_j, [vals, builder.gep(oj_a.data, [nc_v]), keep])
        return builder.add(nc_v, count8(builder, keep))

    return sig, codegen


@intrinsic
def pack_le8(typingctx, out, ne, src, row, b, bound, lut):
    """``out[ne:]`` = the entries of ``src[b:b + 8]`` whose ``row[b:b + 8] <= bound``, in
    order; returns ``ne`` plus their count. AVX2 only (:data:`HAS_PERMD`).

    All 8 lanes of ``out[ne:ne + 8]`` are written (those past the kept ones with other
    entries of ``src``): ``out`` must hold ``ne + 8``. ``out``, ``src`` : 1-d C-contiguous
    int32; ``row`` : 1-d C-contiguous float64 (a NaN is never within the bound); ``src``
    and ``row`` must hold ``b + 8`` entries; ``lut`` : :data:`PACK_LUT`.
    """
    if not (HAS_PERMD and _c_array(out, types.int32) and _c_array(src, types.int32)
            and _c_array(row, types.float64) and _c_array(lut, types.int32, 2)):
        return None  # (an x86 instruction: never compiled for a CPU without AVX2)
    sig = types.int64(out, types.int64, src, row, types.int64, types.float64, lut)

    def codegen(context, builder, signature, args):
        out_t, ne_t, src_t, row_t, b_t, bound_t, lut_t = signature.args
        out_v, ne_v, src_v, row_v, b_v, bound_v, lut_v = args
        ne_v = context.cast(builder, ne_v, ne_t, types.int64)
        out_a = context.make_array(out_t)(context, builder, out_v)
        vals, keep = _within8(context, builder, context.make_array(src_t)(context, builder, src_v),
                              context.make_array(row_t)(context, builder, row_v),
                              context.cast(builder, b_v, b_t, types.int64),
                              context.cast(builder, bound_v, bound_t, types.float64))
        mask = builder.bitcast(keep, ir.IntType(8))
        perm = lut_row(context, builder, lut_t, lut_v, builder.zext(mask, ir.IntType(64)))
        v8i32 = ir.VectorType(ir.IntType(32), 8)
        builder.store(permd(builder, vals, perm),
                      builder.bitcast(builder.gep(out_a.data, [ne_v]), v8i32.as_pointer()), align=4)
        return builder.add(ne_v, count8(builder, mask))

    return sig, codegen
