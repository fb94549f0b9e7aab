"""A compaction the kernels share, written with an LLVM intrinsic numba has no syntax for.

:func:`compress_le8` keeps the entries of 8 consecutive candidates whose squared distance
is within a bound, packed, in order: the neighbour rows of :func:`proximity_all` and
:func:`grid_search`. It is LLVM's target-independent ``llvm.masked.compressstore``,
which LLVM compiles to one compress-store instruction where the CPU has one (AVX-512)
and to eight conditional scalar stores elsewhere: the same bytes on any CPU numba
targets, but the conditional stores branch, slower than a plain write-then-count loop.
So the kernels take it only where :data:`HAS_COMPRESS` (the CPU numba compiles for has
AVX-512F), and the plain loop elsewhere. numba keys its disk cache by that CPU and its
features, so a cache written on one kind of CPU is never loaded on the other.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ._target import target_features

__all__ = ["HAS_COMPRESS", "compress_le8", "compress_close8"]


# Read once, at import: the kernels compile one branch or the other.
HAS_COMPRESS = "avx512f" in target_features()


@intrinsic
def compress_le8(typingctx, out, ne, src, row, b, bound):
    """``out[ne:]`` = the entries of ``src[b:b + 8]`` whose ``row[b:b + 8] <= bound``, in
    order (only those are written); returns ``ne`` plus their count.

    ``out``, ``src`` : 1-d C-contiguous int32; ``row`` : 1-d C-contiguous float64
    (a NaN is never within the bound). ``src`` and ``row`` must hold ``b + 8``
    entries, ``out`` room for the ones kept.
    """
    if not (isinstance(out, types.Array) and out.dtype == types.int32 and out.ndim == 1
            and out.layout == "C" and isinstance(src, types.Array) and src.dtype == types.int32
            and src.ndim == 1 and src.layout == "C" and isinstance(row, types.Array)
            and row.dtype == types.float64 and row.ndim == 1 and row.layout == "C"):
        return None
    sig = types.int64(out, types.int64, src, row, types.int64, types.float64)

    def codegen(context, builder, signature, args):
        out_t, ne_t, src_t, row_t, b_t, bound_t = signature.args
        out_v, ne_v, src_v, row_v, b_v, bound_v = args
        ne_v = context.cast(builder, ne_v, ne_t, types.int64)
        b_v = context.cast(builder, b_v, b_t, types.int64)
        bound_v = context.cast(builder, bound_v, bound_t, types.float64)
        out_a = context.make_array(out_t)(context, builder, out_v)
        src_a = context.make_array(src_t)(context, builder, src_v)
        row_a = context.make_array(row_t)(context, builder, row_v)
        i32, f64 = ir.IntType(32), ir.DoubleType()
        v8i32, v8f64, v8i1 = ir.VectorType(i32, 8), ir.VectorType(f64, 8), ir.VectorType(ir.IntType(1), 8)
        vals = builder.load(builder.bitcast(builder.gep(src_a.data, [b_v]), v8i32.as_pointer()),
                            align=4)
        d2 = builder.load(builder.bitcast(builder.gep(row_a.data, [b_v]), v8f64.as_pointer()),
                          align=8)
        lim = cgutils.get_null_value(v8f64)
        for q in range(8):
            lim = builder.insert_element(lim, bound_v, ir.Constant(i32, q))
        keep = builder.fcmp_ordered("<=", d2, lim)
        mod = builder.module
        store = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.VoidType(), [v8i32, i32.as_pointer(), v8i1]),
            "llvm.masked.compressstore.v8i32")
        builder.call(store, [vals, builder.gep(out_a.data, [ne_v]), keep])
        pop = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.IntType(8), [ir.IntType(8)]), "llvm.ctpop.i8")
        count = builder.call(pop, [builder.bitcast(keep, ir.IntType(8))])
        return builder.add(ne_v, builder.zext(count, ir.IntType(64)))

    return sig, codegen


@intrinsic
def compress_close8(typingctx, out_d, out_j, nc, row, src, b, thr, t_close):
    """``out_d[nc:]`` / ``out_j[nc:]`` = the entries of ``row[b:b + 8]`` / ``src[b:b + 8]``
    where ``row <= thr`` and ``row < t_close``, in order (only those are written); returns
    ``nc`` plus their count.

    ``out_d``, ``row`` : 1-d C-contiguous float64; ``out_j``, ``src`` : 1-d C-contiguous
    int64. ``src`` and ``row`` must hold ``b + 8`` entries, the outputs room for the ones kept.
    """
    def ok(a, dtype):
        return (isinstance(a, types.Array) and a.dtype == dtype and a.ndim == 1
                and a.layout == "C")
    if not (ok(out_d, types.float64) and ok(row, types.float64) and ok(out_j, types.int64)
            and ok(src, types.int64)):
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
        pop = cgutils.get_or_insert_function(
            mod, ir.FunctionType(ir.IntType(8), [ir.IntType(8)]), "llvm.ctpop.i8")
        count = builder.call(pop, [builder.bitcast(keep, ir.IntType(8))])
        return builder.add(nc_v, builder.zext(count, i64))

    return sig, codegen
