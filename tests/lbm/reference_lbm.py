"""A plain numpy D3Q19 TRT + Guo lattice-Boltzmann step (two arrays, push streaming,
half-way bounce-back on a mask), written for clarity, to check the fused in-place kernel."""
import numpy as np

from solver.lbm import lattice


def collide(f, force, s_plus, s_minus):
    """TRT collision with Guo forcing of full populations f (19, ...) and force (3, ...)."""
    c = lattice.c.astype(float)
    w = lattice.w.reshape((19,) + (1,) * (f.ndim - 1))
    rho = f.sum(axis=0)
    j = np.tensordot(c.T, f, axes=(1, 0))
    u = (j + 0.5 * force) / rho
    cu = np.tensordot(c, u, axes=(1, 0))
    cF = np.tensordot(c, force, axes=(1, 0))
    usq = (u * u).sum(axis=0)
    uF = (u * force).sum(axis=0)
    feq = w * rho * (1 + 3 * cu + 4.5 * cu ** 2 - 1.5 * usq)
    S = w * (3 * (cF - uF) + 9 * cu * cF)
    opp = lattice.opposite
    fp, fm = 0.5 * (f + f[opp]), 0.5 * (f - f[opp])
    ep, em = 0.5 * (feq + feq[opp]), 0.5 * (feq - feq[opp])
    Sp, Sm = 0.5 * (S + S[opp]), 0.5 * (S - S[opp])
    return f - s_plus * (fp - ep) - s_minus * (fm - em) + (1 - s_plus / 2) * Sp + (1 - s_minus / 2) * Sm


def step(f, solid, force, s_plus, s_minus, periodic, corr=None):
    """One step on the unpadded box; f (19, nz, ny, nx) full populations, solid (nz, ny, nx).

    Non-periodic axes have walls outside the box. ``corr`` (19, nz, ny, nx) optional moving-wall
    terms added to bounced populations.
    """
    post = collide(f, force, s_plus, s_minus)
    post[:, solid] = 0.0
    new = np.empty_like(f)
    nz, ny, nx = solid.shape
    for q in range(19):
        cx, cy, cz = lattice.c[q]
        new[q] = np.roll(post[q], shift=(cz, cy, cx), axis=(0, 1, 2))
        # source node x - c of each node, and whether it is solid or outside a wall
        z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        sz, sy, sx = z - cz, y - cy, x - cx
        out = np.zeros(solid.shape, dtype=bool)
        for axis, (s, n) in enumerate(((sx, nx), (sy, ny), (sz, nz))):
            if not periodic[axis]:
                out |= (s < 0) | (s >= n)
        src_solid = solid[sz % nz, sy % ny, sx % nx] | out
        bounce = src_solid & ~solid
        qb = lattice.opposite[q]
        new[q][bounce] = post[qb][bounce] + (0 if corr is None else corr[q][bounce])
    new[:, solid] = 0.0
    return new
