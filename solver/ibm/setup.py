"""The per-sphere setup of a step: the cells of the sphere's box with a non-zero inner fraction
and the inner-fluid momentum, the sphere's footprint in a thread-private box, and per marker its
stencil, density and the share of a spread force that lands outside the spheres.

Inner cells: per sphere the volume fractions alpha (level set over the cell corners, Kempe &
Froehlich 2012, evaluated at the corners of the cells that straddle the surface only) give the
inner momentum before forcing
and a compact list of the sphere's inner cells (:func:`inner_cells`); their sum over the spheres
on the slots, ``A = sum_i alpha_i``, gives each marker the share of its spread force that lands
on any sphere's inner cells (:func:`marker_stencils`), for the added mass of the implicit body
solve. The loads of each pass then take the node force on each sphere's inner cells
(``bodies.apply_loads``).

The box of a sphere holds, per node of its footprint, 4 lanes (rho, fluid mask, A, -); lane 3 is
never written (it stays zero from the allocation, and no sum uses it).
"""
import math

import numpy as np

from .. import jit
from ..jit import vfma
from .bodies import add_force_moment
from .delta import axis_weights, combine3, roma_weights
from .settings import HALF_DIAG


@jit.inline
def _weight_rows(kid):
    """The stencil width of kernel ``kid`` and three buffers for its 1-D weights along x, y, z."""
    return (3 if kid == 0 else 4), np.empty(4), np.empty(4), np.empty(4)


@jit.inline
def cell_fraction(px0, py0, pz0, cx, cy, cz, d2, R, Ri, Ro):
    """Fraction of a cell inside the sphere of radius R centred at (cx, cy, cz) (Kempe &
    Froehlich's level-set formula over the cell's 8 corners, the level set |x - c| - R evaluated at
    each corner): 1 where the cell's centre lies within Ri = R - half a cell diagonal, 0 beyond
    Ro = R + half a diagonal (``d2``: the centre's squared distance). ``px0, py0, pz0``: the
    integer position of the cell's lower corner (its padded index - 1), so that every corner's
    offset from the centre is one rounding (also compiled for the device)."""
    if d2 <= Ri * Ri and Ri > 0.0:
        return 1.0
    if not d2 < Ro * Ro:
        return 0.0
    neg = 0.0
    tot = 0.0
    for kz in range(2):
        Z = pz0 + kz - cz
        for ky in range(2):
            Y = py0 + ky - cy
            yz = Y * Y + Z * Z
            for kx in range(2):
                X = px0 + kx - cx
                ph = math.sqrt(X * X + yz) - R
                tot += abs(ph)
                if ph < 0.0:
                    neg -= ph
    return neg / tot if neg != 0.0 else 0.0


@jit.kernel
def inner_cells(i, sph, fp, nodes, prm, inn, cells):
    """Sphere i's cells with a non-zero inner fraction alpha (:func:`cell_fraction`) into ``cells`` (``state.InnerCells``: slot,
    box position dx | dy << 8 | dz << 16, alpha; in box order), and the inner-fluid momentum before
    forcing ``inn.P0``, ``inn.L0`` (sum alpha (j + g), about the centre) and inner volume
    ``inn.vol``."""
    c, o, Tbox, xa, xb = sph.c, fp.o, fp.Tbox, fp.xa, fp.xb
    G, g = nodes.G, nodes.g
    R = prm.R
    B = xa.shape[1]
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    Ro = R + HALF_DIAG
    Ri = R - HALF_DIAG
    pl = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # sum alpha m, sum alpha (x - c_i) x m
    v = 0.0
    n = 0
    Ro2 = Ro * Ro
    for dz in range(B):
        Dz = oz + dz - 0.5 - cz
        for dy in range(B):
            Dy = oy + dy - 0.5 - cy
            q2 = Ro2 - Dy * Dy - Dz * Dz
            if q2 <= 0.0:
                continue  # no cell of the row within Ro of the centre: no inner fraction
            # the cells of the footprint interval within Ro of the centre (the others have no
            # inner fraction; the same cells in the same order as the whole interval gave)
            w = math.sqrt(q2) + 1.0
            lo = max(xa[i, dz, dy], int(math.floor(cx + 0.5 - ox - w)))
            hi = min(xb[i, dz, dy], int(math.ceil(cx + 0.5 - ox + w)))
            t = (dz * B + dy) * B
            for dx in range(lo, hi + 1):
                k = Tbox[i, t + dx]
                if G[k, 3] == 0.0:
                    continue
                Dx = ox + dx - 0.5 - cx
                d2 = Dx * Dx + Dy * Dy + Dz * Dz
                a = cell_fraction(ox + dx - 1, oy + dy - 1, oz + dz - 1, cx, cy, cz, d2, R, Ri, Ro)
                if a != 0.0:
                    pl = add_force_moment(pl, (1.0, Dx, Dy, Dz), a * (G[k, 0] + g[0]), a * (G[k, 1] + g[1]),
                                          a * (G[k, 2] + g[2]))
                    v += a
                    cells.k[i, n] = k
                    cells.d[i, n] = dx | (dy << 8) | (dz << 16)
                    cells.alpha[i, n] = a
                    n += 1
    cells.n[i] = n
    inn.P0[i, 0], inn.P0[i, 1], inn.P0[i, 2], inn.L0[i, 0], inn.L0[i, 1], inn.L0[i, 2] = pl
    inn.vol[i] = v


@jit.kernel
def no_inner_cells(i, inn, cells):
    """Sphere i without inner fluid (``inner="none"``): no inner cells, zero inner momentum."""
    cells.n[i] = 0
    for k in range(3):
        inn.P0[i, k] = 0.0
        inn.L0[i, k] = 0.0
    inn.vol[i] = 0.0


@jit.kernel
def add_alpha(i, t, zo, cells, A):
    """Add sphere i's inner fractions to the slots' sum ``A`` (``nodes.A``), for the cells in the
    box planes dz that worker t owns (``zo[dz] == t``; ``t`` < 0: every cell)."""
    for q in range(cells.n[i]):
        if t < 0 or zo[cells.d[i, q] >> 16] == t:
            A[cells.k[i, q]] += cells.alpha[i, q]


@jit.kernel
def fill_box(i, fp, nodes, box):
    """Sphere i's footprint into ``box``: per node (rho, fluid mask, A), 4 lanes."""
    Tbox, xa, xb = fp.Tbox, fp.xa, fp.xb
    G, A = nodes.G, nodes.A
    B = xa.shape[1]
    for dz in range(B):
        for dy in range(B):
            t = (dz * B + dy) * B
            for dx in range(xa[i, dz, dy], xb[i, dz, dy] + 1):
                k = Tbox[i, t + dx]
                rho = G[k, 3]
                q = (t + dx) * 4
                box[q] = rho
                box[q + 1] = 1.0 if rho != 0.0 else 0.0
                box[q + 2] = A[k]


@jit.inline
def _roma_box_sums(box, t0, B, w):
    """Roma kernel: the weighted sums over the 27 stencil nodes (box-local origin ``t0``,
    weights ``w`` = (wx0, wx1, wx2, wy0, .., wz2)) of the 4 box lanes. Three accumulators (one
    per x-offset), weighted by wx at the end."""
    wx0, wx1, wx2, wy0, wy1, wy2, wz0, wz1, wz2 = w
    z4 = (0.0, 0.0, 0.0, 0.0)
    a0 = z4
    a1 = z4
    a2 = z4
    for cc in range(3):
        wzc = wz0 if cc == 0 else (wz1 if cc == 1 else wz2)
        for bb in range(3):
            wzy = wzc * (wy0 if bb == 0 else (wy1 if bb == 1 else wy2))
            q = np.uint64(t0 + (cc * B + bb) * B) * np.uint64(4)
            a0 = vfma(a0, wzy, box, q)
            a1 = vfma(a1, wzy, box, q + np.uint64(4))
            a2 = vfma(a2, wzy, box, q + np.uint64(8))
    return combine3(a0, a1, a2, wx0, wx1, wx2)


@jit.inline
def _box_sums(box, t0, B, S1, wx, wy, wz):
    """Any kernel: the weighted sums over the S1^3 stencil nodes of the 4 box lanes."""
    s1 = (0.0, 0.0, 0.0, 0.0)
    for cc in range(S1):
        for bb in range(S1):
            wzy = wz[cc] * wy[bb]
            row = t0 + (cc * B + bb) * B
            for a in range(S1):
                s1 = vfma(s1, wzy * wx[a], box, (row + a) * 4)
    return s1


@jit.kernel
def marker_stencils(i, c, o, B, prm, mk, box):
    """Per marker of sphere i: its stencil (box-local origin ``T0``, 1-D weights ``W`` =
    (wx, wy, norm * wz), norm = 1 / sum of its weights over fluid nodes), ``mnorm``, the
    interpolated density ``rm`` and the share of a spread force that lands outside every
    sphere's inner cells, ``beta = 1 - sum w A`` (``box``: :func:`fill_box`)."""
    offs = mk.offs
    kid = prm.kid
    NL = offs.shape[0]
    S1, wx, wy, wz = _weight_rows(kid)
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    for j in range(NL):
        m = i * NL + j
        if kid == 0:
            bx, wx0, wx1, wx2 = roma_weights(cx + offs[j, 0])
            by, wy0, wy1, wy2 = roma_weights(cy + offs[j, 1])
            bz, wz0, wz1, wz2 = roma_weights(cz + offs[j, 2])
            wx[0], wx[1], wx[2] = wx0, wx1, wx2
            wy[0], wy[1], wy[2] = wy0, wy1, wy2
            wz[0], wz[1], wz[2] = wz0, wz1, wz2
            t0 = ((bz - oz) * B + by - oy) * B + bx - ox
            s1 = _roma_box_sums(box, t0, B, (wx0, wx1, wx2, wy0, wy1, wy2, wz0, wz1, wz2))
        else:
            bx = axis_weights(cx + offs[j, 0], kid, wx) - ox
            by = axis_weights(cy + offs[j, 1], kid, wy) - oy
            bz = axis_weights(cz + offs[j, 2], kid, wz) - oz
            t0 = (bz * B + by) * B + bx
            s1 = _box_sums(box, t0, B, S1, wx, wy, wz)
        nm = 1.0 / s1[1] if s1[1] > 0.0 else 0.0
        mk.mnorm[m] = nm
        mk.rm[m] = nm * s1[0]
        mk.T0[m] = t0
        for a in range(S1):
            mk.W[m, a] = wx[a]
            mk.W[m, S1 + a] = wy[a]
            mk.W[m, 2 * S1 + a] = nm * wz[a]
        mk.beta[m] = 1.0 - nm * s1[2]
