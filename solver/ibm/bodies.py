"""The rigid bodies in the forcing (implicit coupling): the 6x6 system of each agglomerate, its
solve, and the exact load increments of each pass.

The IBM exchanges momentum with the fluid of a kernel shell about two lattice spacings thick
within one step. Its mass (and moment) is comparable to the sphere's own at a = 3-6 (the
spin-down time of a sphere at the seed's a = 6, rho_s = 2.5, nu = 1.61 is 3.7 steps), so driving
the markers with the sphere velocity of the start of the step and advancing the sphere with the
resulting load (explicit coupling) is unstable: a period-2 oscillation that grows, for the seed's
sphere without warm start, and with it at rho_s / rho = 1.5 (a = 6) or 2.5 (a = 3). The markers
are therefore driven to the velocity the agglomerate will have at the end of the step,
``v_a + (F_h + F_other) / m_a`` and ``I_a^-1 (L_a + T_h + T_other)``, solved together with the
forcing: every pass solves a 6x6 system per agglomerate for the body's response to its own force
increment (marker 'added mass' ``2 rho beta dV``, beta the share of the spread force landing
outside the spheres), then moves the end-of-step velocity by the exact load increment. The loads
returned are the exact ones; advancing the agglomerates with them (``rigid.Agglomerates.advance``)
reproduces ``v_end`` and ``omega_end``. This is stable for density ratios down to 0.5 at a = 3
(tested at 1.5).
"""
import numpy as np

from .. import jit


@jit.inline
def add_force_moment(acc, g, fx, fy, fz):
    """``acc`` (6-tuple) plus (g0 f, r x f) for ``g`` = (g0, r): a force and its moment (g0 = 1,
    r the arm), or a node force on an inner cell (g = (alpha, alpha (x - c)))."""
    g0, g1, g2, g3 = g[0], g[1], g[2], g[3]
    return (acc[0] + g0 * fx, acc[1] + g0 * fy, acc[2] + g0 * fz,
            acc[3] + (g2 * fz - g3 * fy), acc[4] + (g3 * fx - g1 * fz), acc[5] + (g1 * fy - g2 * fx))


@jit.inline
def add_solve_terms(es, cs, cm, ox, oy, oz, ex, ey, ez, first):
    """One marker's terms of the body solve (``forcing.interp_sphere``): the right-hand side sums
    ``es`` (6-tuple) plus c (e, off x e) and, on the ``first`` pass, the matrix sums ``cs``
    (10-tuple) plus c (1, off, off off^T as xx, yy, zz, xy, xz, yz); c = 2 rho_m beta dV (also
    compiled for the device)."""
    es = (es[0] + cm * ex, es[1] + cm * ey, es[2] + cm * ez, es[3] + cm * (oy * ez - oz * ey),
          es[4] + cm * (oz * ex - ox * ez), es[5] + cm * (ox * ey - oy * ex))
    if first:
        cs = (cs[0] + cm, cs[1] + cm * ox, cs[2] + cm * oy, cs[3] + cm * oz, cs[4] + cm * ox * ox,
              cs[5] + cm * oy * oy, cs[6] + cm * oz * oz, cs[7] + cm * ox * oy, cs[8] + cm * ox * oz,
              cs[9] + cm * oy * oz)
    return es, cs


@jit.inline
def marker_increment(r2, ex, ey, ez, X, rx, ry, rz):
    """A marker's force increment of a pass (``forcing.marker_forces``): r2 (e + the body's
    response X = (v, w) (6-tuple) at the marker's arm (rx, ry, rz)), r2 = 2 rho_m (also compiled
    for the device)."""
    return (r2 * (ex + X[0] + X[4] * rz - X[5] * ry), r2 * (ey + X[1] + X[5] * rx - X[3] * rz),
            r2 * (ez + X[2] + X[3] * ry - X[4] * rx))


@jit.inline
def push_arrays(a, ax, ay, az, mass, Iinv, va, wa, fx, fy, fz, tx, ty, tz):
    """:func:`push_body` on plain arrays (agglomerate a, the sphere's arm (ax, ay, az)): also
    compiled for the device (``solver/cuda/coupling.py``)."""
    Tx = tx + ay * fz - az * fy
    Ty = ty + az * fx - ax * fz
    Tz = tz + ax * fy - ay * fx
    va[a, 0] += fx / mass[a]
    va[a, 1] += fy / mass[a]
    va[a, 2] += fz / mass[a]
    for k in range(3):
        wa[a, k] += Iinv[a, k, 0] * Tx + Iinv[a, k, 1] * Ty + Iinv[a, k, 2] * Tz


@jit.inline
def push_body(bd, i, fx, fy, fz, tx, ty, tz):
    """Move the end-of-step velocities of sphere i's agglomerate by the load (F, T) on the sphere
    (T about its centre): v += F / m, omega += I^-1 (T + arm x F)."""
    push_arrays(bd.sph_agg[i], bd.arm[i, 0], bd.arm[i, 1], bd.arm[i, 2], bd.mass, bd.Iinv, bd.va, bd.wa,
                fx, fy, fz, tx, ty, tz)


@jit.kernel
def assemble_body(a, bd, csum):
    """The 6x6 matrix ``bd.A0[a]`` of agglomerate a: its mass and inertia plus the marker 'added
    mass' sums ``csum`` of its spheres (see :func:`forcing.interp_sphere`)."""
    assemble_matrix(a, bd.first, bd.order, bd.arm, bd.mass, bd.Iw, bd.A0, csum)


@jit.inline
def assemble_matrix(a, first, order, arm, mass, Iw, A0, csum):
    """:func:`assemble_body` on plain arrays (also compiled for the device)."""
    s_first, s_last = first[a], first[a + 1]
    for p in range(6):
        for q in range(6):
            A0[a, p, q] = 0.0
    for p in range(3):
        A0[a, p, p] = mass[a]
        for q in range(3):
            A0[a, 3 + p, 3 + q] = Iw[a, p, q]
    for k in range(s_first, s_last):
        i = order[k]
        ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        C0 = csum[i, 0]
        # s = sum c r and Q = sum c r r^T, r = arm + off
        sx = C0 * ax + csum[i, 1]
        sy = C0 * ay + csum[i, 2]
        sz = C0 * az + csum[i, 3]
        Qxx = C0 * ax * ax + 2.0 * ax * csum[i, 1] + csum[i, 4]
        Qyy = C0 * ay * ay + 2.0 * ay * csum[i, 2] + csum[i, 5]
        Qzz = C0 * az * az + 2.0 * az * csum[i, 3] + csum[i, 6]
        Qxy = C0 * ax * ay + ax * csum[i, 2] + ay * csum[i, 1] + csum[i, 7]
        Qxz = C0 * ax * az + ax * csum[i, 3] + az * csum[i, 1] + csum[i, 8]
        Qyz = C0 * ay * az + ay * csum[i, 3] + az * csum[i, 2] + csum[i, 9]
        tr = Qxx + Qyy + Qzz
        for p in range(3):
            A0[a, p, p] += C0
        A0[a, 0, 4] += sz
        A0[a, 0, 5] -= sy
        A0[a, 1, 3] -= sz
        A0[a, 1, 5] += sx
        A0[a, 2, 3] += sy
        A0[a, 2, 4] -= sx
        A0[a, 3, 1] -= sz
        A0[a, 3, 2] += sy
        A0[a, 4, 0] += sz
        A0[a, 4, 2] -= sx
        A0[a, 5, 0] -= sy
        A0[a, 5, 1] += sx
        A0[a, 3, 3] += tr - Qxx
        A0[a, 4, 4] += tr - Qyy
        A0[a, 5, 5] += tr - Qzz
        A0[a, 3, 4] -= Qxy
        A0[a, 4, 3] -= Qxy
        A0[a, 3, 5] -= Qxz
        A0[a, 5, 3] -= Qxz
        A0[a, 4, 5] -= Qyz
        A0[a, 5, 4] -= Qyz


@jit.kernel
def solve_body(a, bd, esum):
    """``bd.xs[a]``: the body's response for this pass's right-hand side -(sum c e, sum c r x e)."""
    bb = np.zeros(6)
    body_rhs(a, bd.first, bd.order, bd.arm, esum, bb)
    A = bd.A0[a].copy()
    solve6(A, bb, bd.xs[a])


@jit.inline
def body_rhs(a, first, order, arm, esum, bb):
    """The right-hand side -(sum c e, sum c r x e) of agglomerate a's solve added into ``bb``
    (6,; zero on entry), from its spheres' sums ``esum`` (also compiled for the device)."""
    for k in range(first[a], first[a + 1]):
        i = order[k]
        ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        E0x, E0y, E0z = esum[i, 0], esum[i, 1], esum[i, 2]
        bb[0] -= E0x
        bb[1] -= E0y
        bb[2] -= E0z
        bb[3] -= esum[i, 3] + ay * E0z - az * E0y
        bb[4] -= esum[i, 4] + az * E0x - ax * E0z
        bb[5] -= esum[i, 5] + ax * E0y - ay * E0x


@jit.kernel
def solve6(A, b, x):
    """x = A^-1 b for one 6x6 system (Gaussian elimination, partial pivoting; A, b overwritten)."""
    n = 6
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for k in range(n):
                t = A[c, k]
                A[c, k] = A[p, k]
                A[p, k] = t
            t = b[c]
            b[c] = b[p]
            b[p] = t
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        t = b[r]
        for k in range(r + 1, n):
            t -= A[r, k] * x[k]
        x[r] = t / A[r, r]


@jit.kernel
def inner_share(i, c, o, B, cells, nodes):
    """The node force on sphere i's inner cells, (sum alpha F, sum alpha (x - c_i) x F), with the
    node force F = 2 rho (u - u0) of the spreading so far (as ``footprints.node_force`` writes
    it: 1 / rho = 2 h exactly)."""
    G, U, g = nodes.G, nodes.U, nodes.g
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    sx, sy, sz = o[i, 0] - 0.5 - cx, o[i, 1] - 0.5 - cy, o[i, 2] - 0.5 - cz
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for q in range(cells.n[i]):
        k = cells.k[i, q]
        d = cells.d[i, q]
        a = cells.alpha[i, q]
        inv = 2.0 * U[k, 3]
        f2 = 2.0 * G[k, 3]
        fx = f2 * (U[k, 0] - (G[k, 0] + hx) * inv)
        fy = f2 * (U[k, 1] - (G[k, 1] + hy) * inv)
        fz = f2 * (U[k, 2] - (G[k, 2] + hz) * inv)
        acc = add_force_moment(acc, (a, a * ((d & 255) + sx), a * (((d >> 8) & 255) + sy), a * ((d >> 16) + sz)),
                               fx, fy, fz)
    return acc


@jit.kernel
def apply_loads(i, prm, ps, cells, nodes, c, o, B, bd, loads):
    """Exact load increments of sphere i for the spreading just done into ``loads``: minus its
    marker force increments (``ps.sums``) plus the change of the node force on its inner cells
    since the spreading before (:func:`inner_share` against ``ps.share``), which holds the
    spread forces of its own markers and of every neighbour's that reach its cells; for implicit
    coupling move its agglomerate's end-of-step velocities."""
    dV = prm.dV
    sums, share = ps.sums, ps.share
    Fsph, Tsph, Fibm, Tibm, Fin, Tin = loads
    if prm.inner:
        now = inner_share(i, c, o, B, cells, nodes)
        g = (now[0] - share[i, 0], now[1] - share[i, 1], now[2] - share[i, 2], now[3] - share[i, 3],
             now[4] - share[i, 4], now[5] - share[i, 5])
        for k in range(6):
            share[i, k] = now[k]
    else:
        g = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    d = (g[0] - dV * sums[i, 0], g[1] - dV * sums[i, 1], g[2] - dV * sums[i, 2], g[3] - dV * sums[i, 3],
         g[4] - dV * sums[i, 4], g[5] - dV * sums[i, 5])
    for k in range(3):
        Fsph[i, k] += d[k]
        Tsph[i, k] += d[3 + k]
        Fibm[i, k] -= dV * sums[i, k]
        Tibm[i, k] -= dV * sums[i, 3 + k]
        Fin[i, k] += g[k]
        Tin[i, k] += g[3 + k]
    if prm.implicit:
        push_body(bd, i, d[0], d[1], d[2], d[3], d[4], d[5])
