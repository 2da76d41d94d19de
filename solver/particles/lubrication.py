"""Radial lubrication, eqs A2/A3 of the seed (Nguyen & Ladd form: A2 minus its value at the cut-off):

    F_1 = -C mu a^2 (u12 . n) (1/s_e - 1/s0) n   for s < s0,   F_2 = -F_1,   s_e = max(s, delta),

and the sphere-wall form (``C = 6 pi``, ``u12`` the sphere velocity, ``n`` the wall normal). The
force is linear in the normal relative velocity ``g = u12 . n``: ``F_1 = -zeta(s) g n`` with
``zeta = C mu a^2 Phi'(s)`` (``Phi``: :func:`lubrication_potential`).

* explicit: :func:`explicit_force`, per link, used by the force kernels (``forces.py``);
* implicit: :func:`implicit_lubrication`, the impulse over a step solved per link in the new
  relative velocity with the inverse effective mass ``W`` of the link along n (translation and
  rotation of both agglomerates), "frozen-gap" (linearised backward Euler) or "gap-integral"
  (the damping averaged over the gap swept in the step; exact for an isolated pair whatever dt).
  Links are visited in order on the updated velocities (Gauss-Seidel); further sweeps converge the
  accumulated impulses towards the coupled solution. See the ``interactions`` module docstring.

Calibrated law (``prefactor: calibrated``): a LubLaw with a table ``dl`` replaces eq. A3 by
zeta(s) = c Phi'(s), c = 3 pi mu a, Phi'(s) = lambda_exact(s/a) - lambda_IBM(s/a) tabulated on
nodes uniform in log s from the saturation gap delta to s0 (the last node, where it is 0) and
interpolated linearly in log s (``squeeze.calibrated_table``); constant below delta, 0 above s0.
Phi' is negative where the immersed boundaries over-resolve the squeeze flow. A negative damping
added to the resolved one is unstable when it acts faster than the resolved resistance builds up
(over a few lattice steps): an approach then runs away into contact (measured, docs/validation.md).
In the implicit step a link's negative damping is therefore limited to W |zeta| <= ``LubLaw.neg_rate``
= ``NEGATIVE_RATE_LIMIT`` nu/a^2 (see :func:`link_impulse`), whatever the sub-step; the explicit
force is not limited.
"""
import math
from typing import NamedTuple

import numpy as np

from .. import jit
from .surfaces import N_SURF, separation, surface_gap

#: implicit lubrication schemes (see :func:`implicit_lubrication`)
IMPLICIT_SCHEMES = {"frozen-gap": 0, "gap-integral": 1}
#: largest rate W |zeta| of a negative (calibrated) damping in the implicit step, in units of the
#: viscous rate nu/a^2 of a sphere (W: the link's inverse effective mass; see :func:`link_impulse`)
NEGATIVE_RATE_LIMIT = 1.0
#: no table: eq. A3
NO_TABLE = np.zeros(0)
#: relative change of a link impulse below which a Gauss-Seidel sweep leaves the link as it is
#: (see :func:`_gauss_seidel`)
SWEEP_TOLERANCE = 1e-12
#: 3-point Gauss-Legendre abscissa
_GL3 = math.sqrt(0.6)


class LubLaw(NamedTuple):
    """Eq. A3 for one kind of link (sphere-sphere or sphere-wall): switch, C mu a^2, cut-off gap
    s0, saturation gap delta. With a non-empty table ``dl`` the calibrated law instead: c = 3 pi mu a,
    Phi' tabulated at s_k = exp(u0 + k du), k = 0 .. len(dl) - 1 (s_0 = delta, s_last = s0),
    and the largest rate W |zeta| of its negative part ``neg_rate`` (< 1 per lattice time unit)."""

    on: bool
    c: float
    s0: float
    delta: float
    u0: float = 0.0
    du: float = 1.0
    dl: np.ndarray = NO_TABLE
    neg_rate: float = 0.0


class RigidBodies(NamedTuple):
    """Agglomerate velocities (nagg, 3), updated in place, and inverse masses (nagg,) and
    world-frame inverse inertia tensors (nagg, 3, 3)."""

    v: np.ndarray
    w: np.ndarray
    inv_mass: np.ndarray
    inv_inertia: np.ndarray


@jit.kernel
def explicit_force(s, g, law):
    """Eq. A3: the force along n on sphere 1, -C mu a^2 (1/s_e - 1/s0) g (caller checks s < s0);
    the calibrated law: -c Phi'(s) g."""
    if law.dl.shape[0] > 0:
        return -law.c * _table_slope(s, law, -math.inf) * g
    return -law.c * (1.0 / max(s, law.delta) - 1.0 / law.s0) * g


@jit.kernel
def lubrication_potential(s, s0, delta):
    """Phi(s) with dPhi/ds = 1/s_e - 1/s0 below s0 and 0 above (s_e = max(s, delta)): the damping
    of eq. A3 is zeta(s) = C mu a^2 Phi'(s), so the lubrication impulse of an approach from s1 to s2
    is -C mu a^2 (Phi(s2) - Phi(s1)), whatever the velocity history. Continuous and non-decreasing."""
    if s >= s0:
        return math.log(s0) - 1.0
    if s >= delta:
        return math.log(s) - s / s0
    return math.log(delta) - delta / s0 + (1.0 / delta - 1.0 / s0) * (s - delta)


@jit.kernel
def _lubrication_slope(s, s0, delta):
    """Phi'(s) = 1/s_e - 1/s0 below s0, 0 above."""
    if s >= s0:
        return 0.0
    return 1.0 / max(s, delta) - 1.0 / s0


@jit.kernel
def _span(s, ds):
    """|ds| and the ends lo < hi of the gap interval swept by a step ds from s."""
    length = abs(ds)
    lo = s if ds > 0.0 else s + ds
    return length, lo, lo + length


@jit.kernel
def lubrication_increment(s, ds, s0, delta):
    """Phi(s + ds) - Phi(s) (see :func:`lubrication_potential`), integrated piecewise from the
    step ds itself, so that it stays accurate for |ds| << s (no cancellation)."""
    if ds == 0.0:
        return 0.0
    length, lo, hi = _span(s, ds)
    tot = 0.0
    if lo < delta:                        # saturated part, u < delta
        tot += (1.0 / delta - 1.0 / s0) * (length if hi <= delta else delta - lo)
    b0 = max(lo, delta)
    b1 = min(hi, s0)
    if b1 > b0:                           # delta <= u < s0
        l2 = length if (lo >= delta and hi <= s0) else b1 - b0
        tot += math.log1p(l2 / b0) - l2 / s0
    return tot if ds > 0.0 else -tot


@jit.kernel
def _table_slope(s, law, floor):
    """Phi'(s) of the calibrated law at s_e = max(s, delta): linear in log s between the table's
    nodes, 0 from s0 on, not below ``floor``."""
    if s >= law.s0:
        return 0.0
    x = (math.log(max(s, law.delta)) - law.u0) / law.du
    k = min(max(int(x), 0), law.dl.shape[0] - 2)
    f = x - k
    return max(law.dl[k] + f * (law.dl[k + 1] - law.dl[k]), floor)


@jit.kernel
def _table_piece(p, hw, law, floor):
    """Integral of Phi' over [p, p + 2 hw] inside one table cell (3-point Gauss-Legendre)."""
    m = p + hw
    return hw * (5.0 / 9.0 * (_table_slope(m - _GL3 * hw, law, floor) + _table_slope(m + _GL3 * hw, law, floor))
                 + 8.0 / 9.0 * _table_slope(m, law, floor))


@jit.kernel
def table_increment(s, ds, law, floor):
    """Phi(s + ds) - Phi(s) of the calibrated law (Phi' not below ``floor``): the integral of the
    tabulated Phi' cell by cell, from the step itself when it stays in one cell (no cancellation
    for |ds| << s)."""
    if ds == 0.0:
        return 0.0
    length, lo, hi = _span(s, ds)
    tot = 0.0
    if lo < law.delta:                    # saturated part, constant Phi'
        tot += _table_slope(law.delta, law, floor) * (length if hi <= law.delta else law.delta - lo)
    b0 = max(lo, law.delta)
    b1 = min(hi, law.s0)
    whole = lo >= law.delta and hi <= law.s0
    while b1 > b0:
        k = int((math.log(b0) - law.u0) / law.du)
        edge = math.exp(law.u0 + (k + 1) * law.du)
        if edge <= b0:
            edge = math.exp(law.u0 + (k + 2) * law.du)
        if edge >= b1:
            tot += _table_piece(b0, 0.5 * (length if whole else b1 - b0), law, floor)
            break
        tot += _table_piece(b0, 0.5 * (edge - b0), law, floor)
        whole = False
        b0 = edge
    return tot if ds > 0.0 else -tot


@jit.kernel
def _phi_slope(s, law, floor):
    """Phi'(s) of eq. A3 or of the calibrated law (``floor``: see :func:`table_increment`)."""
    if law.dl.shape[0] > 0:
        return _table_slope(s, law, floor)
    return _lubrication_slope(s, law.s0, law.delta)


@jit.kernel
def _phi_increment(s, ds, law, floor):
    """Phi(s + ds) - Phi(s) of eq. A3 or of the calibrated law."""
    if law.dl.shape[0] > 0:
        return table_increment(s, ds, law, floor)
    return lubrication_increment(s, ds, law.s0, law.delta)


@jit.kernel
def law_potential(s, law):
    """Phi(s) of a LubLaw: :func:`lubrication_potential` for eq. A3; for the calibrated law
    -int_s^s0 Phi' (0 from s0 on), so that zeta = c Phi' and the impulse of an approach from s1 to
    s2 is -c (Phi(s2) - Phi(s1)). Continuous; decreasing where Phi' < 0."""
    if law.dl.shape[0] == 0:
        return lubrication_potential(s, law.s0, law.delta)
    if s >= law.s0:
        return 0.0
    return -table_increment(s, law.s0 - s, law, -math.inf)


@jit.kernel
def _solve_gap_integral(b, s, dt, wc, law, floor):
    """Root x of x + wc (Phi(s + x dt) - Phi(s)) = b, increasing in x: safeguarded Newton
    iteration, the iterate kept inside the bracket, so sign(x) = sign(b). The root lies between 0
    and b for eq. A3 (Phi' >= 0), and between 0 and b/(1 - neg_rate dt) for the calibrated law (its
    slope 1 + wc dt Phi' >= 1 - neg_rate dt > 0, ``floor``, dt <= 1)."""
    if b == 0.0:
        return 0.0
    reach = 1.0 / (1.0 - law.neg_rate * dt) if law.dl.shape[0] > 0 else 1.0
    lo = min(b * reach, 0.0)
    hi = max(b * reach, 0.0)
    x = b / (1.0 + wc * dt * _phi_slope(s, law, floor))
    for _ in range(100):
        F = x + wc * _phi_increment(s, x * dt, law, floor) - b
        if F == 0.0:
            return x
        if F > 0.0:
            hi = x
        else:
            lo = x
        xn = x - F / (1.0 + wc * dt * _phi_slope(s + x * dt, law, floor))
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-15 * abs(b) or hi - lo <= 1e-15 * abs(b):
            return xn
        x = xn
    return x



@jit.kernel
def _point_velocity_n(b, d, n, bodies):
    """(v_b + w_b x d) . n"""
    v_agg = bodies.v
    w_agg = bodies.w
    return ((v_agg[b, 0] + w_agg[b, 1] * d[2] - w_agg[b, 2] * d[1]) * n[0]
            + (v_agg[b, 1] + w_agg[b, 2] * d[0] - w_agg[b, 0] * d[2]) * n[1]
            + (v_agg[b, 2] + w_agg[b, 0] * d[1] - w_agg[b, 1] * d[0]) * n[2])


@jit.kernel
def _compliance(b, d, n, bodies, c_out):
    """Inverse effective mass of body b along n at lever arm d: 1/M + (d x n).I^-1 (d x n);
    also writes I^-1 (d x n) (angular velocity change per unit impulse) into c_out."""
    inv_inertia = bodies.inv_inertia
    cx = d[1] * n[2] - d[2] * n[1]
    cy = d[2] * n[0] - d[0] * n[2]
    cz = d[0] * n[1] - d[1] * n[0]
    for r in range(3):
        c_out[r] = inv_inertia[b, r, 0] * cx + inv_inertia[b, r, 1] * cy + inv_inertia[b, r, 2] * cz
    return bodies.inv_mass[b] + cx * c_out[0] + cy * c_out[1] + cz * c_out[2]


@jit.kernel
def _pair_normal(pos, i, j, geom, n):
    """Centre distance of spheres i, j (minimum image) and the unit normal from j to i into n."""
    dx, dy, dz = separation(pos, i, j, geom)
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    n[0], n[1], n[2] = dx / dist, dy / dist, dz / dist
    return dist


@jit.kernel
def _arm(arm, i, d):
    for q in range(3):
        d[q] = arm[i, q]


@jit.kernel
def _collect_links(dt, spheres, lists, geom, a, pair, wall, bodies, scheme, links):
    """The links of one implicit step into ``links`` = (sphere 1, sphere 2 or -1 for a surface,
    normal, gap at the start): the gaps below s0, and for scheme 1 also those that the current
    velocity brings below s0 within dt. Returns their number."""
    pos, agg, arm = spheres
    pairs, wall_list = lists
    li, lj, ln, ls = links
    n = np.empty(3)
    di = np.empty(3)
    dj = np.empty(3)
    nl = 0
    for p in range(pairs.shape[0] if pair.on else 0):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if agg[i] == agg[j]:
            continue
        s = _pair_normal(pos, i, j, geom, n) - 2.0 * a
        if s >= pair.s0:
            if scheme == 0:
                continue
            _arm(arm, i, di)
            _arm(arm, j, dj)
            g = _point_velocity_n(agg[i], di, n, bodies) - _point_velocity_n(agg[j], dj, n, bodies)
            if s + g * dt >= pair.s0:
                continue
        li[nl] = i
        lj[nl] = j
        ln[nl, 0], ln[nl, 1], ln[nl, 2] = n[0], n[1], n[2]
        ls[nl] = s
        nl += 1
    for m in range(wall_list.shape[0] if wall.on else 0):
        i = wall_list[m]
        for q in range(N_SURF):
            ok, s, nx, ny, nz = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if not ok:
                continue
            if s >= wall.s0:
                if scheme == 0:
                    continue
                n[0], n[1], n[2] = nx, ny, nz
                _arm(arm, i, di)
                if s + _point_velocity_n(agg[i], di, n, bodies) * dt >= wall.s0:
                    continue
            li[nl] = i
            lj[nl] = -1
            ln[nl, 0], ln[nl, 1], ln[nl, 2] = nx, ny, nz
            ls[nl] = s
            nl += 1
    return nl


@jit.kernel
def link_impulse(b, s, dt, W, law, scheme):
    """Impulse J on sphere 1 of a link at gap s whose new relative normal velocity x solves
    x = b + W J(x) (b: the velocity without this link's impulse): scheme 0, J = -zeta(s) dt x
    (frozen gap); scheme 1, J = -C mu a^2 (Phi(s + x dt) - Phi(s)) (gap integral of eq. A3).
    For the calibrated law, Phi' is kept >= -neg_rate/(c W), i.e. W |zeta| <= neg_rate where
    zeta < 0 (so 1 + W zeta dt >= 1 - neg_rate dt > 0: no reversal of g)."""
    floor = -math.inf
    if law.dl.shape[0] > 0 and W * law.c > 0.0:
        floor = -law.neg_rate / (W * law.c)
    if scheme == 0:
        zdt = law.c * _phi_slope(s, law, floor) * dt
        x = b / (1.0 + zdt * W)
        return -zdt * x
    x = _solve_gap_integral(b, s, dt, W * law.c, law, floor)
    return -law.c * _phi_increment(s, x * dt, law, floor)


@jit.kernel
def _gauss_seidel(dt, agg, arm, links, nl, pair, wall, bodies, n_sweeps, scheme, impulse):
    """At most ``n_sweeps`` Gauss-Seidel sweeps over the links: each link's impulse replaces its
    previous one (accumulated impulses), applied to both bodies and added into ``impulse``. From
    the second sweep on, a link whose impulse changes by no more than ``SWEEP_TOLERANCE`` of itself
    is left as it is, and the sweeps stop when none changes: links that share no body converge in
    the first sweep, and further sweeps leave them bitwise as they are. Returns the sweeps done."""
    li, lj, ln, ls = links
    n = np.empty(3)
    di = np.empty(3)
    dj = np.empty(3)
    ci = np.empty(3)
    cj = np.empty(3)
    acc = np.zeros(nl)
    for sweep in range(n_sweeps):
        changed = False
        for k in range(nl):
            i = li[k]
            j = lj[k]
            A = agg[i]
            for r in range(3):
                n[r] = ln[k, r]
            _arm(arm, i, di)
            W = _compliance(A, di, n, bodies, ci)
            g = _point_velocity_n(A, di, n, bodies)
            B = -1
            if j >= 0:
                B = agg[j]
                _arm(arm, j, dj)
                W += _compliance(B, dj, n, bodies, cj)
                g -= _point_velocity_n(B, dj, n, bodies)
            # new relative velocity x from  x = g + W (J(x) - acc)
            b = g - W * acc[k]
            J = link_impulse(b, ls[k], dt, W, pair if j >= 0 else wall, scheme)
            dJ = J - acc[k]
            if sweep > 0 and abs(dJ) <= SWEEP_TOLERANCE * abs(J):
                continue  # converged link (an isolated link after its first sweep: round-off)
            changed = True
            acc[k] = J
            for r in range(3):
                bodies.v[A, r] += dJ * n[r] * bodies.inv_mass[A]
                bodies.w[A, r] += dJ * ci[r]
                impulse[i, r] += dJ * n[r]
            if B >= 0:
                for r in range(3):
                    bodies.v[B, r] -= dJ * n[r] * bodies.inv_mass[B]
                    bodies.w[B, r] -= dJ * cj[r]
                    impulse[j, r] -= dJ * n[r]
        if not changed:
            return sweep + 1
    return n_sweeps


@jit.kernel
def implicit_lubrication(dt, spheres, lists, geom, a, pair, wall, bodies, n_sweeps, scheme, impulse):
    """Implicit lubrication (eq. A3, and its sphere-wall form) over one step dt.

    ``spheres`` = (pos, agg, arm): centres (nsph, 3), agglomerate of each sphere, lever arms
    r_i - r_a; ``lists`` = (pairs, wall_list) (the Verlet lists); ``pair``, ``wall``: LubLaw of
    each kind of link; ``bodies``: RigidBodies, whose velocities are updated in place.

    For each link (pair, or sphere and surface) with relative normal velocity g (u1 - u2 along n,
    n from sphere 2 or the wall to sphere 1) and inverse effective mass W along n (translation and
    rotation of both bodies), the impulse J on sphere 1 (-J on sphere 2) solves

    * ``scheme = 0`` (frozen gap, linearised backward Euler): J = -zeta(s) dt g_new, so
      g_new = g*/(1 + zeta dt W);
    * ``scheme = 1`` (gap integral): J = -C mu a^2 (Phi(s + g_new dt) - Phi(s)), i.e. backward Euler
      with the damping averaged over the gap swept in the step (see :func:`lubrication_potential`);
      exact for an isolated pair whose gap moves by g_new dt, for any dt.

    with g_new = g* + W J. Both keep the sign of g (no reversal, no overshoot). Links are visited
    in order on the updated velocities (Gauss-Seidel); further sweeps, up to ``n_sweeps``, correct
    the accumulated impulses towards the coupled solution and stop once no link changes by more
    than ``SWEEP_TOLERANCE`` (:func:`_gauss_seidel`). The impulse on each sphere is added into ``impulse``
    (nsph, 3) (force = impulse/dt). Call it right before the position update over the same dt.
    Returns the number of links."""
    pairs, wall_list = lists
    npair = pairs.shape[0] if pair.on else 0
    nwall = wall_list.shape[0] if wall.on else 0
    nmax = npair + nwall * N_SURF
    if nmax == 0:
        return 0
    links = (np.empty(nmax, np.int64), np.empty(nmax, np.int64), np.empty((nmax, 3)), np.empty(nmax))
    nl = _collect_links(dt, spheres, lists, geom, a, pair, wall, bodies, scheme, links)
    if nl == 0:
        return 0
    _gauss_seidel(dt, spheres[1], spheres[2], links, nl, pair, wall, bodies, n_sweeps, scheme, impulse)
    return nl
