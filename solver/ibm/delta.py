"""The regularised delta kernel: 1-D weights, tensor-product stencils on the padded grid, and the
plain interpolation and spreading of fields that the tests check the forcing against.

A marker at X interacts with the nodes of a tensor-product stencil with weight
``W = phi(x - X) phi(y - Y) phi(z - Z)``. ``roma3`` (default): the 3-point kernel of Roma, Peskin
& Berger (1999), support |r| < 3/2, 27 nodes. ``peskin4``: Peskin's 4-point kernel, support
|r| < 2, 64 nodes. Both satisfy, in 1-D and for any offset, sum phi = 1 and sum r phi = 0, so
interpolating a linear field is exact and spreading conserves force and torque. Node coordinates
follow docs/architecture.md (padded index p at p - 0.5). Along a periodic axis stencil indices are
wrapped into [1, n], so spheres crossing x = 0 or x = L act on both sides. Solid nodes (walls,
ridge) get no weight, and each marker's weights over its fluid nodes are renormalised to sum to
one: interpolation stays consistent and spreading stays exactly force-conserving next to a wall,
while the first moment (and so the torque transfer) is only approximate there.

Stencils are separable: the forcing uses per marker three 1-D weight triples (``axis_weights``,
``roma_weights``; Roma: one square root per axis, from the kernel's moment conditions).
"""
import math

import numpy as np

from .. import jit
from ..jit import prange
from .settings import KERNEL_DEFAULT, KERNEL_WIDTH, kernel_id


@jit.inline
def combine3(a0, a1, a2, wx0, wx1, wx2):
    """The sums of a separable 3-point stencil from its three per-x-offset partial sums (4-tuples,
    each over the y-z rows of one x-offset): wx0 a0 + wx1 a1 + wx2 a2, lanes 0-2 (lane 3 zero)."""
    return (wx0 * a0[0] + wx1 * a1[0] + wx2 * a2[0], wx0 * a0[1] + wx1 * a1[1] + wx2 * a2[1],
            wx0 * a0[2] + wx1 * a1[2] + wx2 * a2[2], 0.0)


@jit.kernel
def phi(r, kid):
    """1-D kernel weight at distance ``r``: kid 0 = Roma 3-point, 1 = Peskin 4-point."""
    a = abs(r)
    if kid == 0:
        if a <= 0.5:
            return (1.0 + math.sqrt(1.0 - 3.0 * a * a)) / 3.0
        if a <= 1.5:
            b = 1.0 - a
            return (5.0 - 3.0 * a - math.sqrt(max(0.0, 1.0 - 3.0 * b * b))) / 6.0
        return 0.0
    if a <= 1.0:
        return (3.0 - 2.0 * a + math.sqrt(1.0 + 4.0 * a - 4.0 * a * a)) / 8.0
    if a <= 2.0:
        return (5.0 - 2.0 * a - math.sqrt(max(0.0, -7.0 + 12.0 * a - 4.0 * a * a))) / 8.0
    return 0.0


def delta_1d(r, kernel=KERNEL_DEFAULT):
    """The 1-D kernel phi(r) (numpy, elementwise) of ``kernel`` ('roma3' or 'peskin4')."""
    kid = kernel_id(kernel)
    r = np.asarray(r, dtype=np.float64)
    return np.vectorize(lambda x: phi(float(x), kid), otypes=[float])(r)


@jit.parallel
def _stencils(X, kid, S1, dims, periodic, solid, NY, NX, idx, w):
    """Stencil nodes (flat padded, -1 for none) and renormalised weights of markers ``X`` (M, 3).

    ``dims`` (nx, ny, nz), ``periodic`` (3,) int64, ``solid`` flat padded bool mask.
    """
    M = X.shape[0]
    CHUNK = 256
    for ch in prange((M + CHUNK - 1) // CHUNK):
        pidx = np.empty((3, 4), dtype=np.int64)
        pw = np.empty((3, 4))
        for m in range(ch * CHUNK, min(M, (ch + 1) * CHUNK)):
            for k in range(3):
                x = X[m, k]
                if S1 == 3:
                    base = int(math.floor(x))
                else:
                    base = int(math.floor(x + 0.5)) - 1
                n = dims[k]
                for s in range(S1):
                    p = base + s
                    pw[k, s] = phi((p - 0.5) - x, kid)
                    if periodic[k] != 0:
                        p = (p - 1) % n + 1
                    elif p < 0 or p > n + 1:
                        p = -1
                    pidx[k, s] = p
            tot = 0.0
            c = 0
            for sz in range(S1):
                pz = pidx[2, sz]
                for sy in range(S1):
                    py = pidx[1, sy]
                    wzy = pw[2, sz] * pw[1, sy]
                    for sx in range(S1):
                        px = pidx[0, sx]
                        node = -1
                        wt = 0.0
                        if pz >= 0 and py >= 0 and px >= 0:
                            nd = (pz * NY + py) * NX + px
                            if not solid[nd]:
                                wt = wzy * pw[0, sx]
                                node = nd
                        if wt == 0.0:
                            node = -1
                        idx[m, c] = node
                        w[m, c] = wt
                        tot += wt
                        c += 1
            if tot > 0.0:
                inv = 1.0 / tot
                for s in range(c):
                    w[m, s] *= inv


def stencils(X, geometry, kernel=KERNEL_DEFAULT):
    """Stencil nodes and weights of points ``X`` (M, 3) on ``geometry``'s padded grid.

    Returns ``idx`` (M, S) int64 flat padded node indices (-1 where there is no node: solid or
    zero weight) and ``w`` (M, S) float64, renormalised to sum to one over each point's fluid
    nodes. S = 27 (roma3) or 64 (peskin4).
    """
    kid = kernel_id(kernel)
    S1 = KERNEL_WIDTH[kernel]
    X = np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, 3))
    NZ, NY, NX = geometry.shape
    idx = np.empty((X.shape[0], S1 ** 3), dtype=np.int64)
    w = np.empty((X.shape[0], S1 ** 3))
    dims = np.array([geometry.nx, geometry.ny, geometry.nz], dtype=np.int64)
    per = np.array([1 if p else 0 for p in geometry.periodic], dtype=np.int64)
    _stencils(X, kid, S1, dims, per, np.ascontiguousarray(geometry.solid.ravel()), NY, NX, idx, w)
    return idx, w


@jit.kernel
def _interp_field(idx, w, field, out):
    """out (M, C) = sum_s w field[:, idx] for a flat field (C, N)."""
    for m in range(idx.shape[0]):
        for c in range(field.shape[0]):
            out[m, c] = 0.0
        for s in range(idx.shape[1]):
            n = idx[m, s]
            if n >= 0:
                for c in range(field.shape[0]):
                    out[m, c] += w[m, s] * field[c, n]


@jit.kernel
def _spread_field(idx, w, Fm, dV, field):
    """field (C, N) += sum_m w Fm dV (serial scatter)."""
    for m in range(idx.shape[0]):
        for s in range(idx.shape[1]):
            n = idx[m, s]
            if n >= 0:
                ww = w[m, s] * dV
                for c in range(field.shape[0]):
                    field[c, n] += ww * Fm[m, c]


def interpolate(idx, w, field):
    """Values (M, C) at the points of a stencil from a field (C, N) (flat padded nodes)."""
    field = np.ascontiguousarray(np.asarray(field, dtype=np.float64).reshape(np.shape(field)[0], -1))
    out = np.empty((idx.shape[0], field.shape[0]))
    _interp_field(idx, w, field, out)
    return out


def spread(idx, w, Fm, dV, N):
    """Spread point forces ``Fm`` (M, C) of volume ``dV`` to a new field (C, N)."""
    Fm = np.ascontiguousarray(np.asarray(Fm, dtype=np.float64))
    field = np.zeros((Fm.shape[1], N))
    _spread_field(idx, w, Fm, float(dV), field)
    return field


@jit.inline
def roma_weights(x):
    """Roma 3-point weights along one axis as scalars: (first node, w0, w1, w2) (as
    :func:`axis_weights`)."""
    p = math.floor(x)
    r1 = p + 0.5 - x
    w1 = (1.0 + math.sqrt(1.0 - 3.0 * r1 * r1)) / 3.0
    return int(p), 0.5 * (1.0 - w1 + r1), w1, 0.5 * (1.0 - w1 - r1)


@jit.inline
def axis_weights(x, kid, w):
    """1-D weights of the stencil of a point at ``x`` along one axis into ``w`` (3 or 4);
    returns the padded index of the first stencil node. Roma 3-point from its moment
    conditions (sum w = 1, sum r w = 0: one square root), Peskin 4-point from ``phi``."""
    if kid == 0:
        p, w[0], w[1], w[2] = roma_weights(x)
        return p
    base = int(math.floor(x + 0.5)) - 1
    for s in range(4):
        w[s] = phi((base + s - 0.5) - x, kid)  # kid 1 here (a runtime value: phi is compiled once)
    return base
