"""All numba machinery in one place: the JIT flag sets every kernel is compiled with.

Kernels elsewhere are plain functions on arrays decorated with one of these; no module calls
``numba.njit`` itself, so the flags (on-disk cache, threading, inlining, FMA contraction) are set
and changed here only.
"""
from numba import njit, prange  # noqa: F401  (prange re-exported for the kernels)

#: serial kernel, cached on disk
kernel = njit(cache=True)
#: small helper inlined into its callers at the numba IR level
inline = njit(cache=True, inline="always")
#: threaded kernel (``prange`` loops), cached on disk
parallel = njit(parallel=True, cache=True)
#: threaded kernel that lets LLVM contract a*b + c into fused multiply-adds
parallel_fma = njit(parallel=True, cache=True, fastmath={"contract"})
