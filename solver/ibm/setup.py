"""The per-sphere setup of a step: the sphere's footprint in a thread-private box, the volume
fractions of its inner cells and the inner-fluid momentum, and per marker its stencil, density
and the share of a spread force that lands on inner cells.

Inner cells: per sphere the volume fractions (level set over the cell corners, Kempe & Froehlich
2012, evaluated on the corner grid of the box) give the inner momentum before forcing; the inner
cells' share of a spread marker force is linear in the force, so per marker ``gam = sum w alpha``
and its first moment are computed once per step, for the marker's own sphere and, as "cross
entries", for the touching neighbours whose cells its stencil reaches. The loads of each pass and
the inner momentum after forcing then follow from the marker forces alone.

The box of a sphere holds, per node of its footprint, 8 lanes (rho, fluid mask, alpha, -,
alpha (x - c_i), -); lanes 3 and 7 are never written (they stay zero from the allocation, and no
sum uses them); behind the nodes, the level set at the (B + 1)^3 cell corners.
"""
import math

import numpy as np

from .. import jit
from ..jit import vfma
from .bodies import add_force_moment
from .delta import axis_weights, roma_weights
from .settings import HALF_DIAG


@jit.inline
def _weight_rows(kid):
    """The stencil width of kernel ``kid`` and three buffers for its 1-D weights along x, y, z."""
    return (3 if kid == 0 else 4), np.empty(4), np.empty(4), np.empty(4)


@jit.kernel
def _corner_level_set(phi, c, o, B, R):
    """Level set |x - c| - R of the sphere at the cell corners (integer positions o + d - 1,
    d = 0..B) of its box into ``phi``, where a cell that straddles the surface can need it."""
    cx, cy, cz = c[0], c[1], c[2]
    ox, oy, oz = o[0], o[1], o[2]
    B1 = B + 1
    far = (R + 2.0 * HALF_DIAG + 0.01) ** 2
    for kz in range(B1):
        Z = oz + kz - 1 - cz
        for ky in range(B1):
            Y = oy + ky - 1 - cy
            yz = Y * Y + Z * Z
            if yz >= far:
                continue
            t = (kz * B1 + ky) * B1
            for kx in range(B1):
                X = ox + kx - 1 - cx
                phi[t + kx] = math.sqrt(X * X + yz) - R


@jit.inline
def _volume_fraction(phi, B, dx, dy, dz):
    """Fraction of the cell (dx, dy, dz) of the box inside the sphere, from the level set at its
    8 corners (Kempe & Froehlich)."""
    B1 = B + 1
    neg = 0.0
    tot = 0.0
    for kz in range(2):
        for ky in range(2):
            tc = ((dz + kz) * B1 + dy + ky) * B1 + dx
            for kx in range(2):
                ph = phi[tc + kx]
                tot += abs(ph)
                if ph < 0.0:
                    neg -= ph
    return neg / tot if neg != 0.0 else 0.0


@jit.kernel
def _fill_box(i, sph, fp, nodes, prm, box, arow, inn):
    """Sphere i's footprint into ``box`` (rho, fluid mask, alpha, alpha (x - c_i)), per box row
    (dz, dy) the x-range of its nodes with alpha != 0 (``arow[2 (dz B + dy)]``, ``+ 1``; empty:
    B, -1), and the inner-fluid momentum before forcing ``inn.P0``, ``inn.L0`` (sum alpha (j + g),
    about the centre) and inner volume ``inn.vol``."""
    c, o, Tbox, xa, xb = sph.c, fp.o, fp.Tbox, fp.xa, fp.xb
    G, g = nodes.G, nodes.g
    R, inner = prm.R, prm.inner
    B = xa.shape[1]
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    phi = box[8 * B * B * B:]
    Ro = R + HALF_DIAG
    Ri = R - HALF_DIAG
    pl = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # sum alpha m, sum alpha (x - c_i) x m
    v = 0.0
    for dz in range(B):
        Dz = oz + dz - 0.5 - cz
        for dy in range(B):
            Dy = oy + dy - 0.5 - cy
            t = (dz * B + dy) * B
            alo = B
            ahi = -1
            for dx in range(xa[i, dz, dy], xb[i, dz, dy] + 1):
                k = Tbox[i, t + dx]
                rho = G[k, 3]
                q = (t + dx) * 8
                box[q] = rho
                box[q + 1] = 1.0 if rho != 0.0 else 0.0
                a = 0.0
                Dx = ox + dx - 0.5 - cx
                if inner and rho != 0.0:
                    d2 = Dx * Dx + Dy * Dy + Dz * Dz
                    if d2 <= Ri * Ri and Ri > 0.0:
                        a = 1.0
                    elif d2 < Ro * Ro:
                        a = _volume_fraction(phi, B, dx, dy, dz)
                    if a != 0.0:
                        alo = min(alo, dx)
                        ahi = dx
                        pl = add_force_moment(pl, (1.0, Dx, Dy, Dz), a * (G[k, 0] + g[0]), a * (G[k, 1] + g[1]),
                                              a * (G[k, 2] + g[2]))
                        v += a
                box[q + 2] = a
                box[q + 4] = a * Dx
                box[q + 5] = a * Dy
                box[q + 6] = a * Dz
            arow[2 * (dz * B + dy)] = alo
            arow[2 * (dz * B + dy) + 1] = ahi
    inn.P0[i, 0], inn.P0[i, 1], inn.P0[i, 2], inn.L0[i, 0], inn.L0[i, 1], inn.L0[i, 2] = pl
    inn.vol[i] = v


@jit.inline
def _roma_box_sums(box, t0, B, w, inner):
    """Roma kernel: the weighted sums over the 27 stencil nodes (box-local origin ``t0``,
    weights ``w`` = (wx0, wx1, wx2, wy0, .., wz2)) of the box lanes 0-3 and, with
    ``inner``, 4-7. Three accumulators per lane group (one per x-offset), weighted by wx at the
    end."""
    wx0, wx1, wx2, wy0, wy1, wy2, wz0, wz1, wz2 = w
    z4 = (0.0, 0.0, 0.0, 0.0)
    a0 = z4
    a1 = z4
    a2 = z4
    b0 = z4
    b1 = z4
    b2 = z4
    for cc in range(3):
        wzc = wz0 if cc == 0 else (wz1 if cc == 1 else wz2)
        for bb in range(3):
            wzy = wzc * (wy0 if bb == 0 else (wy1 if bb == 1 else wy2))
            q = np.uint64(t0 + (cc * B + bb) * B) * np.uint64(8)
            a0 = vfma(a0, wzy, box, q)
            a1 = vfma(a1, wzy, box, q + np.uint64(8))
            a2 = vfma(a2, wzy, box, q + np.uint64(16))
            if inner:
                b0 = vfma(b0, wzy, box, q + np.uint64(4))
                b1 = vfma(b1, wzy, box, q + np.uint64(12))
                b2 = vfma(b2, wzy, box, q + np.uint64(20))
    s1 = (wx0 * a0[0] + wx1 * a1[0] + wx2 * a2[0], wx0 * a0[1] + wx1 * a1[1] + wx2 * a2[1],
          wx0 * a0[2] + wx1 * a1[2] + wx2 * a2[2], 0.0)
    s2 = (wx0 * b0[0] + wx1 * b1[0] + wx2 * b2[0], wx0 * b0[1] + wx1 * b1[1] + wx2 * b2[1],
          wx0 * b0[2] + wx1 * b1[2] + wx2 * b2[2], 0.0)
    return s1, s2


@jit.inline
def _box_sums(box, t0, B, S1, wx, wy, wz, inner):
    """Any kernel: the weighted sums over the S1^3 stencil nodes of the box lanes 0-3 and, with
    ``inner``, 4-7."""
    s1 = (0.0, 0.0, 0.0, 0.0)
    s2 = s1
    for cc in range(S1):
        for bb in range(S1):
            wzy = wz[cc] * wy[bb]
            row = t0 + (cc * B + bb) * B
            for a in range(S1):
                ww = wzy * wx[a]
                q = (row + a) * 8
                s1 = vfma(s1, ww, box, q)
                if inner:
                    s2 = vfma(s2, ww, box, q + 4)
    return s1, s2


@jit.kernel
def _marker_stencils(i, c, o, B, prm, mk, box):
    """Per marker of sphere i: its stencil (box-local origin ``T0``, 1-D weights ``W`` =
    (wx, wy, norm * wz), norm = 1 / sum of its weights over fluid nodes), ``mnorm``, the
    interpolated density ``rm``, the weighted inner fraction of its stencil and its moment
    ``gam[m] = (sum w alpha, sum w alpha (x - c_i))`` (the inner cells' share of a spread force
    F_m is gam F_m), and ``beta = 1 - gam`` (the neighbours' cells are subtracted later)."""
    offs = mk.offs
    kid, inner = prm.kid, prm.inner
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
            s1, s2 = _roma_box_sums(box, t0, B, (wx0, wx1, wx2, wy0, wy1, wy2, wz0, wz1, wz2), inner)
        else:
            bx = axis_weights(cx + offs[j, 0], kid, wx) - ox
            by = axis_weights(cy + offs[j, 1], kid, wy) - oy
            bz = axis_weights(cz + offs[j, 2], kid, wz) - oz
            t0 = (bz * B + by) * B + bx
            s1, s2 = _box_sums(box, t0, B, S1, wx, wy, wz, inner)
        nm = 1.0 / s1[1] if s1[1] > 0.0 else 0.0
        mk.mnorm[m] = nm
        mk.rm[m] = nm * s1[0]
        mk.T0[m] = t0
        for a in range(S1):
            mk.W[m, a] = wx[a]
            mk.W[m, S1 + a] = wy[a]
            mk.W[m, 2 * S1 + a] = nm * wz[a]
        mk.gam[m, 0] = nm * s1[2]
        mk.gam[m, 1] = nm * s2[0]
        mk.gam[m, 2] = nm * s2[1]
        mk.gam[m, 3] = nm * s2[2]
        mk.beta[m] = 1.0 - nm * s1[2]


@jit.kernel
def setup_sphere(i, sph, fp, nodes, prm, mk, box, arow, inn):
    """Sphere i, once per step: its box (:func:`_fill_box`, after the corner level set when the
    inner fluid is on), then its markers' stencils and sums (:func:`_marker_stencils`)."""
    B = fp.xa.shape[1]
    if prm.inner:
        _corner_level_set(box[8 * B * B * B:], sph.c[i], fp.o[i], B, prm.R)
    _fill_box(i, sph, fp, nodes, prm, box, arow, inn)
    _marker_stencils(i, sph.c, fp.o, B, prm, mk, box)


@jit.kernel
def cross_sphere(i, sph, fp, arow, prm, box, cross, offs):
    """The markers of the neighbours of sphere i whose stencils reach its cells (alpha in the box
    of :func:`setup_sphere`, looked at only where it is non-zero, ``arow``): per entry the
    marker ``cross.x_m`` and ``cross.x_g`` = (sum w alpha, sum w alpha (x - c_i)), not yet
    normalised (the markers' norms come from their own spheres). The markers are those that
    :func:`clusters.count_cross` listed in ``cross.cand``."""
    c, o = sph.c, fp.o
    kid = prm.kid
    nb_first, nb_list, nb_shift, cand, x_first, x_m, x_g = cross
    B = fp.xa.shape[1]
    NL = offs.shape[0]
    S1, wx, wy, wz = _weight_rows(kid)
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    base = nb_first[i] * NL
    for q in range(x_first[i], x_first[i + 1]):
        code = cand[base + q - x_first[i]]
        p = code // NL
        j = code - p * NL
        jn = nb_list[p]
        # stencil of marker m of sphere jn in sphere i's frame (integer image shift)
        bx = axis_weights(c[jn, 0] + offs[j, 0], kid, wx) + nb_shift[p, 0] - ox
        by = axis_weights(c[jn, 1] + offs[j, 1], kid, wy) + nb_shift[p, 1] - oy
        bz = axis_weights(c[jn, 2] + offs[j, 2], kid, wz) + nb_shift[p, 2] - oz
        s = (0.0, 0.0, 0.0, 0.0)
        s0 = 0.0
        for cc in range(max(0, -bz), min(S1, B - bz)):
            z = bz + cc
            for bb in range(max(0, -by), min(S1, B - by)):
                y = by + bb
                # the stencil row where i's alpha is non-zero (the rest adds exact zeros)
                lo = max(bx, arow[2 * (z * B + y)])
                hi = min(bx + S1 - 1, arow[2 * (z * B + y) + 1])
                if lo > hi:
                    continue
                wzy = wz[cc] * wy[bb]
                t = (z * B + y) * B
                for x in range(lo, hi + 1):
                    ww = wzy * wx[x - bx]
                    qb = np.uint64(t + x) * np.uint64(8)
                    s0 += ww * box[qb + np.uint64(2)]
                    s = vfma(s, ww, box, qb + np.uint64(4))
        x_m[q] = jn * NL + j
        x_g[q, 0] = s0
        x_g[q, 1] = s[0]
        x_g[q, 2] = s[1]
        x_g[q, 3] = s[2]
