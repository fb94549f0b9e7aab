"""Eight-lane steps of the frontier kernel, written as LLVM vector code.

numba leaves LLVM's SLP vectoriser off and LLVM unrolls a loop of eight
before its loop vectoriser sees it, so an eight-candidate test written as a
loop compiles to eight scalar tests. These intrinsics emit the vector
operations themselves: generic LLVM IR (``<8 x double>`` arithmetic, compares,
selects, ``llvm.masked.load``/``store``/``gather``/``compressstore``,
``llvm.ctpop``), which LLVM lowers for any target (an AVX-512 instruction
each, AVX2 halves, or scalar code where a target has no such vectors).
Each lane does the IEEE multiplies, adds and compare of the scalar
expression it replaces, in the same order (separate ``fmul`` and ``fadd``,
no fast-math flags, so no FMA contraction): the results are those of the
scalar code bit for bit, which ``tests/test_kernels.py`` checks against it.

Where the target has AVX2 but not AVX-512, :func:`gather8_packed` does :func:`gather8`'s
work with an x86 permute (``vpermd``) and whole stores instead of compressing stores.

The arrays passed must be C-contiguous 1-d arrays; :func:`cover_mask8` and
:func:`gather8` read eight elements from the index given (the kernels pad
their buffers), :func:`settle_kept8` stops at the row's end.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ._simd import HAS_PERMD, count8, lut_row, permd
from ._target import target_features

__all__ = ["WIDE", "PAIR_LUT", "cover_mask8", "gather8", "gather8_packed", "settle_kept8"]


# Whether the target has 512-bit vectors with masks (AVX-512 F, VL, BW): there the
# compressing stores, masked byte loads and gathers of gather8 and settle_kept8 are one
# instruction each. Elsewhere LLVM lowers them lane by lane with a branch per lane,
# slower than the scalar loops they replace, so the kernels keep those (a constant to
# numba: the other branch is compiled out).
WIDE = {"avx512f", "avx512vl", "avx512bw"} <= target_features()


def _pair_lut() -> np.ndarray:
    """(16, 8) int32: for each 4-bit mask, the int32 lanes (2k, 2k + 1) of its set bits k,
    lowest first, zero padded: the positions of the kept float64 lanes of a 4-lane half."""
    lut = np.zeros((16, 8), np.int32)
    for mask in range(16):
        kept = [x for k in range(4) if mask >> k & 1 for x in (2 * k, 2 * k + 1)]
        lut[mask, :len(kept)] = kept
    return lut


# A global array: numba compiles it into the kernels as a constant.
PAIR_LUT = _pair_lut()

_F64 = ir.DoubleType()
_I8 = ir.IntType(8)
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_V8 = ir.VectorType(_F64, 8)


def _splat(builder: ir.IRBuilder, x: ir.Value) -> ir.Value:
    """``x`` in all eight lanes."""
    vt = ir.VectorType(x.type, 8)
    v = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(_I32, 0))
    return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, 8), [0] * 8))


def _ptr(context, builder, aty, ary, index):
    """Address of ``ary[index]`` (a C-contiguous 1-d array)."""
    return builder.gep(context.make_array(aty)(context, builder, ary).data, [index])


def _load8(context, builder, aty, ary, index):
    """Elements ``index .. index + 8`` of ``ary`` as one vector."""
    vt = ir.VectorType(context.get_value_type(aty.dtype), 8)
    return builder.load(builder.bitcast(_ptr(context, builder, aty, ary, index), vt.as_pointer()),
                        align=aty.dtype.bitwidth // 8)


def _compress_store(builder, value, ptr, mask):
    """``llvm.masked.compressstore``: the lanes of ``value`` under ``mask``, packed from ``ptr``."""
    vt = value.type
    name = f"llvm.masked.compressstore.v8{'f64' if vt.element == _F64 else f'i{vt.element.width}'}"
    fnty = ir.FunctionType(ir.VoidType(), [vt, ptr.type, mask.type])
    builder.call(cgutils.get_or_insert_function(builder.module, fnty, name), [value, ptr, mask])


@intrinsic
def cover_mask8(typingctx, ux, uy, uz, dx, dy, dz, dd, c0, two_r, slack):
    """Bit ``k`` (of 8): ``two_r * ((ux * dx[c] + uy * dy[c]) + uz * dz[c]) - dd[c] >= slack``
    for ``c = c0 + k``.

    Parameters
    ----------
    ux, uy, uz, two_r, slack : float64
    dx, dy, dz, dd : (>= c0 + 8,) float64, C-contiguous
    c0 : uint64
    """
    sig = types.uint32(ux, uy, uz, dx, dy, dz, dd, c0, two_r, slack)

    def codegen(context, builder, signature, args):
        ux, uy, uz, dx, dy, dz, dd, c0, two_r, slack = args
        tys = signature.args
        x, y, z, d = (_load8(context, builder, tys[k], args[k], c0) for k in (3, 4, 5, 6))
        s = builder.fadd(builder.fmul(_splat(builder, ux), x), builder.fmul(_splat(builder, uy), y))
        s = builder.fadd(s, builder.fmul(_splat(builder, uz), z))
        s = builder.fsub(builder.fmul(_splat(builder, two_r), s), d)
        hit = builder.fcmp_ordered(">=", s, _splat(builder, slack))
        return builder.zext(builder.bitcast(hit, _I8), _I32)

    return sig, codegen


@intrinsic
def gather8(typingctx, px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz, dd,
            cid, nc):
    """Of the eight entries ``b = b0 .. b0 + 8``, append those with ``d2 <= reach``,
    ``sid[b] != i`` and ``keep[b] >= need`` to the lists ``dx, dy, dz, dd, cid`` at ``nc``,
    in order; returns the new length.

    Entry ``b``: ``ex = px[b] - xi`` (and ``ey``, ``ez``), ``d2 = (ex * ex + ey * ey) + ez * ez``
    and ``cid = sid[b]`` (as int32).

    Parameters
    ----------
    px, py, pz : (>= b0 + 8,) float64
    sid : (>= b0 + 8,) int64
    keep : (>= b0 + 8,) uint8
    b0, i, nc : uint64
    xi, yi, zi, reach : float64
    need : uint8
    dx, dy, dz, dd : (>= nc + 8,) float64, out
    cid : (>= nc + 8,) int32, out
    """
    sig = types.uint64(px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz, dd, cid,
                       nc)

    def codegen(context, builder, signature, args):
        tys, nc = signature.args, args[17]
        ex, ey, ez, d2, s, ok = _gather_lanes(context, builder, tys, args)
        for k, value in ((12, ex), (13, ey), (14, ez), (15, d2)):
            _compress_store(builder, value, _ptr(context, builder, tys[k], args[k], nc), ok)
        _compress_store(builder, builder.trunc(s, ir.VectorType(_I32, 8)),
                        _ptr(context, builder, tys[16], args[16], nc), ok)
        return builder.add(nc, count8(builder, ok))

    return sig, codegen


def _gather_lanes(context, builder, tys, args):
    """:func:`gather8`'s lanes: the offsets, squared distances, slots and the lanes kept."""
    px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach = args[:12]
    ex = builder.fsub(_load8(context, builder, tys[0], px, b0), _splat(builder, xi))
    ey = builder.fsub(_load8(context, builder, tys[1], py, b0), _splat(builder, yi))
    ez = builder.fsub(_load8(context, builder, tys[2], pz, b0), _splat(builder, zi))
    d2 = builder.fadd(builder.fmul(ex, ex), builder.fmul(ey, ey))
    d2 = builder.fadd(d2, builder.fmul(ez, ez))
    s = _load8(context, builder, tys[3], sid, b0)
    ok = builder.fcmp_ordered("<=", d2, _splat(builder, reach))
    ok = builder.and_(ok, builder.icmp_unsigned("!=", s, _splat(builder, i)))
    k = _load8(context, builder, tys[4], keep, b0)
    ok = builder.and_(ok, builder.icmp_unsigned(">=", k, _splat(builder, need)))
    return ex, ey, ez, d2, s, ok


@intrinsic
def gather8_packed(typingctx, px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz,
                   dd, cid, nc, lut8, lut4):
    """:func:`gather8` for AVX2 (:data:`~swarm_env.kernels._simd.HAS_PERMD`): the kept lanes
    moved to the front by ``vpermd`` and stored whole, so the lists get 8 entries written
    from ``nc`` (those past the kept ones hold other lanes); ``lut8`` is
    :data:`~swarm_env.kernels._simd.PACK_LUT`, ``lut4`` :data:`PAIR_LUT`."""
    if not HAS_PERMD:
        return None  # (an x86 instruction: never compiled for a CPU without AVX2)
    sig = types.uint64(px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz, dd, cid,
                       nc, lut8, lut4)

    def codegen(context, builder, signature, args):
        tys, nc = signature.args, args[17]
        ex, ey, ez, d2, s, ok = _gather_lanes(context, builder, tys, args)
        v8i32 = ir.VectorType(_I32, 8)
        bits = builder.bitcast(ok, _I8)
        low = builder.and_(bits, ir.Constant(_I8, 15))
        high = builder.lshr(bits, ir.Constant(_I8, 4))
        rows = [lut_row(context, builder, tys[19], args[19], builder.zext(h, _I64)) for h in (low, high)]
        for k, value in ((12, ex), (13, ey), (14, ez), (15, d2)):
            # Each 4-lane half: the low one's kept lanes from nc, then the high one's.
            for half, at in ((0, nc), (1, builder.add(nc, count8(builder, low)))):
                four = builder.shuffle_vector(value, value, ir.Constant(ir.VectorType(_I32, 4),
                                                                        [4 * half + q for q in range(4)]))
                moved = permd(builder, builder.bitcast(four, v8i32), rows[half])
                builder.store(moved, builder.bitcast(_ptr(context, builder, tys[k], args[k], at),
                                                     v8i32.as_pointer()), align=8)
        ids = permd(builder, builder.trunc(s, v8i32),
                    lut_row(context, builder, tys[18], args[18], builder.zext(bits, _I64)))
        builder.store(ids, builder.bitcast(_ptr(context, builder, tys[16], args[16], nc),
                                           v8i32.as_pointer()), align=4)
        return builder.add(nc, count8(builder, bits))

    return sig, codegen


def _gather(context, builder, aty, ary, idx, mask):
    """``llvm.masked.gather``: lanes ``ary[idx]`` (``idx`` <8 x i64>) under ``mask``, zero
    elsewhere (no load there)."""
    et = context.get_data_type(aty.dtype)
    base = context.make_array(aty)(context, builder, ary).data
    size = aty.dtype.bitwidth // 8
    addr = builder.add(_splat(builder, builder.ptrtoint(base, _I64)),
                       builder.mul(idx, _splat(builder, ir.Constant(_I64, size))))
    pty = ir.VectorType(base.type, 8)
    vt = ir.VectorType(et, 8)
    name = f"llvm.masked.gather.v8{'f64' if et == _F64 else f'i{et.width}'}.v8p0"
    fnty = ir.FunctionType(vt, [pty, _I32, mask.type, vt])
    return builder.call(cgutils.get_or_insert_function(builder.module, fnty, name),
                        [builder.inttoptr(addr, pty), ir.Constant(_I32, size), mask,
                         ir.Constant(vt, None)])


def _masked(builder, op, vt, ptr, mask, value):
    """``llvm.masked.load`` (``value`` in the lanes where ``mask`` is off) or
    ``llvm.masked.store`` of ``value``."""
    tag = f"v8i{vt.element.width}.p0"
    align = ir.Constant(_I32, vt.element.width // 8)
    if op == "load":
        fnty = ir.FunctionType(vt, [ptr.type, _I32, mask.type, vt])
        return builder.call(cgutils.get_or_insert_function(builder.module, fnty,
                                                           f"llvm.masked.load.{tag}"),
                            [ptr, align, mask, value])
    fnty = ir.FunctionType(ir.VoidType(), [vt, ptr.type, _I32, mask.type])
    return builder.call(cgutils.get_or_insert_function(builder.module, fnty,
                                                       f"llvm.masked.store.{tag}"),
                        [value, ptr, align, mask])


@intrinsic
def settle_kept8(typingctx, ins, wit, out, stab, work, p0, q, nw):
    """Points ``p0 .. min(p0 + 8, q)`` of a row whose own position and shapePts are unchanged.

    A point outside the shape gets ``out`` False and witness -1; a shapePt
    whose witness is ``stab`` (stable) keeps both; the other shapePts' indices
    are appended to ``work`` at ``nw``. Returns the new count. The points from
    ``q`` on are neither read nor written.

    Parameters
    ----------
    ins : (q,) bool
        shapePt mask of the row (C-contiguous, as ``wit`` and ``out``).
    wit : (q,) int32, in/out
        Witness per point.
    out : (q,) bool, in/out
        frontierPt mask.
    stab : (n,) int32
        Stable (nonzero), per slot.
    work : (>= nw + 8,) int64, out
    p0, q, nw : uint64
    """
    sig = types.uint64(ins, wit, out, stab, work, p0, q, nw)

    def codegen(context, builder, signature, args):
        tys = signature.args
        p0, q, nw = args[5], args[6], args[7]
        v8i8 = ir.VectorType(_I8, 8)
        v8i32 = ir.VectorType(_I32, 8)
        v8i64 = ir.VectorType(_I64, 8)
        lanes = builder.add(_splat(builder, p0), ir.Constant(v8i64, list(range(8))))
        ok = builder.icmp_unsigned("<", lanes, _splat(builder, q))
        pin, pwit, pout = (_ptr(context, builder, tys[k], args[k], p0) for k in (0, 1, 2))
        inside = builder.icmp_unsigned("!=", _masked(builder, "load", v8i8, pin, ok,
                                                     ir.Constant(v8i8, None)),
                                       ir.Constant(v8i8, None))
        minus = _splat(builder, ir.Constant(_I32, -1))
        w = _masked(builder, "load", v8i32, pwit, ok, minus)
        w64 = builder.sext(w, v8i64)
        has = builder.and_(inside, builder.icmp_signed(">=", w64, ir.Constant(v8i64, None)))
        st = builder.icmp_unsigned("!=", _gather(context, builder, tys[3], args[3], w64, has),
                                   ir.Constant(v8i32, None))
        need = builder.and_(inside, builder.not_(builder.and_(has, st)))
        ob = _masked(builder, "load", v8i8, pout, ok, ir.Constant(v8i8, None))
        _masked(builder, "store", v8i8, pout, ok,
                builder.select(inside, ob, ir.Constant(v8i8, None)))
        _masked(builder, "store", v8i32, pwit, ok, builder.select(inside, w, minus))
        _compress_store(builder, lanes, _ptr(context, builder, tys[4], args[4], nw), need)
        return builder.add(nw, count8(builder, need))

    return sig, codegen
