"""Explicit force kernels over the Verlet lists: the soft-sphere springs (eq. A4, ``soft_sphere``)
and, optionally, explicit lubrication (eq. A3, ``lubrication.explicit_force``), sphere-sphere over
the pair list and sphere-wall over the wall list. Forces are radial, added into ``f_soft`` and
``f_lub`` (nsph, 3); engaged springs are listed in a ``soft_sphere.ContactList``. Each kernel
returns ``(n_contacts, max_overlap_over_a, n_lub, elastic_energy)``."""
import math

from .. import jit
from .lubrication import explicit_force
from .soft_sphere import engaged, spring_force, tally
from .surfaces import N_SURF, separation, surface_gap


@jit.kernel
def _add(f, i, fn, nx, ny, nz):
    f[i, 0] += fn * nx
    f[i, 1] += fn * ny
    f[i, 2] += fn * nz


@jit.kernel
def _sub(f, j, fn, nx, ny, nz):
    f[j, 0] -= fn * nx
    f[j, 1] -= fn * ny
    f[j, 2] -= fn * nz


@jit.kernel
def pair_forces(pos, vel, pairs, geom, a, spring, lub, f_soft, f_lub, contacts):
    """Sphere-sphere soft-sphere (eq. A4, ``spring``: SpringLaw) and explicit lubrication (eq. A3,
    ``lub``: LubLaw) forces over a pair list, added into ``f_soft`` and ``f_lub``; engaged springs
    (i, j, gap) into ``contacts``."""
    cut = 0.0
    if spring.on:
        cut = max(cut, spring.delta0)
    if lub.on:
        cut = max(cut, lub.s0)
    rcut2 = (2.0 * a + cut) ** 2
    ncon = 0
    nlub = 0
    maxov = 0.0
    energy = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        dx, dy, dz = separation(pos, i, j, geom)
        r2 = dx * dx + dy * dy + dz * dz
        if r2 >= rcut2:
            continue
        r = math.sqrt(r2)
        nx, ny, nz = dx / r, dy / r, dz / r
        s = r - 2.0 * a
        if engaged(s, spring):
            fn = spring_force(s, spring)
            _add(f_soft, i, fn, nx, ny, nz)
            _sub(f_soft, j, fn, nx, ny, nz)
            ncon, maxov, energy = tally(contacts, i, j, s, spring, a, ncon, maxov, energy)
        if lub.on and s < lub.s0:
            g = (vel[i, 0] - vel[j, 0]) * nx + (vel[i, 1] - vel[j, 1]) * ny + (vel[i, 2] - vel[j, 2]) * nz
            fl = explicit_force(s, g, lub)
            _add(f_lub, i, fl, nx, ny, nz)
            _sub(f_lub, j, fl, nx, ny, nz)
            nlub += 1
    return ncon, maxov, nlub, energy


@jit.kernel
def wall_forces(pos, vel, wall_list, geom, a, spring, lub, f_soft, f_lub, contacts):
    """Sphere-wall soft-sphere (eq. A4 with the wall normal) and explicit lubrication (wall form of
    eq. A3) forces for the spheres of ``wall_list``, added into ``f_soft``, ``f_lub``; engaged
    springs (sphere, surface id, gap) into ``contacts``."""
    ncon = 0
    nlub = 0
    maxov = 0.0
    energy = 0.0
    for m in range(wall_list.shape[0]):
        i = wall_list[m]
        for q in range(N_SURF):
            ok, s, nx, ny, nz = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if not ok:
                continue
            if engaged(s, spring):
                _add(f_soft, i, spring_force(s, spring), nx, ny, nz)
                ncon, maxov, energy = tally(contacts, i, q, s, spring, a, ncon, maxov, energy)
            if lub.on and s < lub.s0:
                g = vel[i, 0] * nx + vel[i, 1] * ny + vel[i, 2] * nz
                _add(f_lub, i, explicit_force(s, g, lub), nx, ny, nz)
                nlub += 1
    return ncon, maxov, nlub, energy
