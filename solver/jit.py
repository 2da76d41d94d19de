"""All numba machinery in one place: the JIT flag sets every kernel is compiled with, and the
hand-written LLVM intrinsics the kernels use.

Kernels elsewhere are plain functions on arrays decorated with one of these; no module calls
``numba.njit`` itself, so the flags (on-disk cache, threading, inlining, FMA contraction) are set
and changed here only.

The intrinsics emit LLVM code that numba's own lowering does not produce: a software prefetch,
an atomic work-queue counter, and 4-wide float64 vector loads, FMAs and stores on
(x, y, z, h)-quadruplets of flat arrays (numba's loop vectoriser does not touch the short,
indirect loops of the immersed boundary). Pointers are built with ``cgutils.get_item_pointer``
and only bitcast, so the code is valid with typed and with opaque LLVM pointers.
"""
from llvmlite import ir
from numba import njit, prange, types  # noqa: F401  (prange re-exported for the kernels)
from numba.core import cgutils
from numba.extending import intrinsic

#: serial kernel, cached on disk
kernel = njit(cache=True)
#: small helper inlined into its callers at the numba IR level
inline = njit(cache=True, inline="always")
#: threaded kernel (``prange`` loops), cached on disk
parallel = njit(parallel=True, cache=True)
#: threaded kernel that lets LLVM contract a*b + c into fused multiply-adds
parallel_fma = njit(parallel=True, cache=True, fastmath={"contract"})

# ---------------------------------------------------------------------------------------------
# LLVM building blocks (used inside the codegen of the intrinsics below)
# ---------------------------------------------------------------------------------------------
#: LLVM type of a 4-wide float64 vector
V4 = ir.VectorType(ir.DoubleType(), 4)
I32 = ir.IntType(32)
#: numba type of the 4-tuples that stand for a vector outside the intrinsics
T4 = types.UniTuple(types.float64, 4)


def item_pointer(context, builder, aryty, ary_v, idx_v):
    """LLVM pointer to element ``idx_v`` of the 1-D array value ``ary_v`` (no wraparound)."""
    ary = context.make_array(aryty)(context, builder, ary_v)
    return cgutils.get_item_pointer(context, builder, aryty, ary, [idx_v], wraparound=False)


def vptr(context, builder, aryty, ary_v, idx_v):
    """LLVM pointer to the 4 float64 values ``ary[idx:idx + 4]``, as a pointer to ``V4``."""
    return builder.bitcast(item_pointer(context, builder, aryty, ary_v, idx_v), V4.as_pointer())


def splat(builder, x):
    """The vector (x, x, x, x) of an LLVM double."""
    v = builder.insert_element(ir.Constant(V4, ir.Undefined), x, ir.Constant(I32, 0))
    return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(I32, 4), [0, 0, 0, 0]))


def to_vec(builder, tup):
    """The vector of an LLVM value of numba type ``T4``."""
    v = ir.Constant(V4, ir.Undefined)
    for k in range(4):
        v = builder.insert_element(v, builder.extract_value(tup, k), ir.Constant(I32, k))
    return v


def to_tuple(context, builder, v):
    """The numba ``T4`` value of an LLVM vector."""
    out = cgutils.get_null_value(context.get_value_type(T4))
    for k in range(4):
        out = builder.insert_value(out, builder.extract_element(v, ir.Constant(I32, k)), k)
    return out


def fma(builder, a, b, c):
    """a * b + c on ``V4`` vectors, fused (llvm.fma.v4f64)."""
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(V4, [V4, V4, V4]), "llvm.fma.v4f64")
    return builder.call(fn, [a, b, c])


# ---------------------------------------------------------------------------------------------
# intrinsics (called from kernels like functions)
# ---------------------------------------------------------------------------------------------
@intrinsic
def prefetch(typingctx, arr, idx):
    """Software prefetch (llvm.prefetch, read, high locality) of ``arr[idx]``."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        ptr = item_pointer(context, builder, signature.args[0], args[0], args[1])
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, I32, I32, I32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(I32, 0), ir.Constant(I32, 2), ir.Constant(I32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def take_next(typingctx, counter):
    """Atomically ``counter[0] += 1`` (int64 array); returns the value before (a work queue)."""
    sig = types.int64(counter)

    def codegen(context, builder, signature, args):
        ptr = item_pointer(context, builder, signature.args[0], args[0], context.get_constant(types.intp, 0))
        return builder.atomic_rmw("add", ptr, ir.Constant(ir.IntType(64), 1), "seq_cst")

    return sig, codegen


@intrinsic
def vfma(typingctx, acc, w, arr, idx):
    """``acc + w * arr[idx:idx + 4]`` (acc a 4-tuple, w a float64), one vector FMA."""
    sig = T4(T4, types.float64, arr, idx)

    def codegen(context, builder, signature, args):
        acc_v, w_v, arr_v, idx_v = args
        v = builder.load(vptr(context, builder, signature.args[2], arr_v, idx_v), align=8)
        return to_tuple(context, builder, fma(builder, splat(builder, w_v), v, to_vec(builder, acc_v)))

    return sig, codegen


@intrinsic
def vspread(typingctx, arr, idx, w, f):
    """``arr[idx:idx + 4] += (w * arr[idx + 3]) * f`` (f a 4-tuple with f[3] = 0: the h lane is
    kept), one vector FMA and store."""
    sig = types.void(arr, idx, types.float64, T4)

    def codegen(context, builder, signature, args):
        arr_v, idx_v, w_v, f_v = args
        p = vptr(context, builder, signature.args[0], arr_v, idx_v)
        v = builder.load(p, align=8)
        h = builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(I32, 4), [3, 3, 3, 3]))
        s = builder.fmul(splat(builder, w_v), h)
        builder.store(fma(builder, s, to_vec(builder, f_v), v), p, align=8)
        return context.get_dummy_value()

    return sig, codegen
