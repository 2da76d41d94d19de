"""The arrays of one step of the forcing, grouped by stage (numba takes NamedTuples of arrays as
one argument and unpacks them at no cost).

Indices: sphere i (0..nsph-1), marker m = i * NL + j (marker j of sphere i), agglomerate a, slot
k (0..K-1, and the dummy slot K of the nodes outside the fluid interior).
"""
from typing import NamedTuple

import numpy as np


class Spheres(NamedTuple):
    """Centres (nsph, 3) and, for prescribed motion, the velocities ``v`` and spins ``w``."""
    c: np.ndarray
    v: np.ndarray
    w: np.ndarray


class Footprint(NamedTuple):
    """Every sphere's box of B^3 padded nodes and the footprint in it (see ``footprints.py``).

    ``o`` (nsph, 3) box origin; per box row (dz, dy): ``row_id`` the physical row z * NY + y (-1
    outside the interior) and the box-local x-interval [xa, xb]; ``Tbox`` (nsph, B^3) int32 the
    slot of each footprint node."""
    o: np.ndarray
    row_id: np.ndarray
    xa: np.ndarray
    xb: np.ndarray
    Tbox: np.ndarray


class Runs(NamedTuple):
    """The x-runs of distinct footprint nodes: run t covers ``length[t]`` nodes of padded row
    ``row[t]`` from padded x ``x0[t]`` on, slots ``base[t]..``; ``cl[t]`` its cluster;
    ``row_first`` (nrows + 1) the runs of each row."""
    row: np.ndarray
    x0: np.ndarray
    length: np.ndarray
    base: np.ndarray
    cl: np.ndarray
    row_first: np.ndarray


class Nodes(NamedTuple):
    """Per slot: ``G`` = (jx, jy, jz, rho) from the lattice, ``U`` = (ux, uy, uz, h = 1/(2 rho)),
    ``A`` the inner fraction of the node summed over the spheres (sum_i alpha_i); ``g`` the
    uniform body force (3,)."""
    G: np.ndarray
    U: np.ndarray
    A: np.ndarray
    g: np.ndarray


class Params(NamedTuple):
    """The scalars of one step: kernel id, input radius ``R``, lattice inner fluid, marker volume,
    passes, warm start, implicit coupling, previous inner momenta known, one more interpolation
    for the final slip."""
    kid: int
    R: float
    inner: bool
    dV: float
    n_iter: int
    warm: bool
    implicit: bool
    have_prev: bool
    final_slip: bool


class ClusterQueue(NamedTuple):
    """The clusters left to one worker each, in the order they are taken (``order``, largest
    first), the shared counter of the work queue (``next`` (1,), zero on entry) and the spheres
    of cluster k, ``members[first[k]:first[k + 1]]``."""
    order: np.ndarray
    next: np.ndarray
    first: np.ndarray
    members: np.ndarray


class Owners(NamedTuple):
    """Who does what in the phases of the forcing over the spheres ``big`` (ascending; the
    clusters too large for one worker; ``forcing.py``). Their units (agglomerates with implicit
    coupling, else spheres): spheres ``big[unit_first[u]:unit_first[u + 1]]``. The channel's
    planes of constant z are cut into one slab per worker; worker t owns the units whose first
    sphere's centre lies in its slab, ``home_list[home_first[t]:home_first[t + 1]]``
    (``home_of``: the worker of each sphere, -1 for the others), and spreads into the nodes of
    its slab only: ``zown[i, dz]`` the worker of plane dz of sphere i's box (-1 outside the fluid
    interior; 0 for the spheres that are not in ``big``)."""
    home_first: np.ndarray
    home_list: np.ndarray
    home_of: np.ndarray
    zown: np.ndarray
    unit_first: np.ndarray
    big: np.ndarray


class Scratch(NamedTuple):
    """Thread-private work space of the per-sphere setup: the node box (4 lanes per node)."""
    box: np.ndarray


class InnerCells(NamedTuple):
    """Per sphere, the cells of its box with a non-zero inner fraction (``setup.py``): their
    number ``n`` (nsph,), and per cell (nsph, cap) its slot ``k``, its box position ``d``
    (dx + B (dy + B dz)) and its fraction ``alpha``."""
    n: np.ndarray
    k: np.ndarray
    d: np.ndarray
    alpha: np.ndarray


class MarkerSet(NamedTuple):
    """Per marker: offsets from the centre ``offs`` (NL, 3); stencil (1-D weights ``W``, box-local
    origin ``T0``, norm ``mnorm``), interpolated density ``rm``, the share of a spread force that
    lands outside every sphere's inner cells ``beta``; slip ``e`` and its size ``slip``; forces per unit volume:
    the previous step's ``Fm0``, this step's ``Fm`` and the increments ``dFm`` (2, M, 3) of pass
    k in ``dFm[k & 1]`` (pass -1: the warm start)."""
    offs: np.ndarray
    W: np.ndarray
    T0: np.ndarray
    mnorm: np.ndarray
    rm: np.ndarray
    beta: np.ndarray
    e: np.ndarray
    slip: np.ndarray
    Fm0: np.ndarray
    Fm: np.ndarray
    dFm: np.ndarray


class InnerFluid(NamedTuple):
    """Per sphere: inner-fluid momentum and angular momentum before forcing ``P0``, ``L0``, inner
    volume ``vol``, and those of the previous step ``Pp``, ``Lp``."""
    P0: np.ndarray
    L0: np.ndarray
    vol: np.ndarray
    Pp: np.ndarray
    Lp: np.ndarray


class Bodies(NamedTuple):
    """The agglomerates of implicit coupling: agglomerate of each sphere ``sph_agg``, spheres
    ``order[first[a]..first[a + 1] - 1]`` (``order`` the identity until an agglomerate breaks), arms ``arm`` (nsph, 3), mass, inertia ``Iw`` and its inverse,
    end-of-step velocities ``va``, ``wa`` (updated), and the 6x6 systems ``A0`` and their
    solutions ``xs``."""
    sph_agg: np.ndarray
    first: np.ndarray
    order: np.ndarray
    arm: np.ndarray
    mass: np.ndarray
    Iw: np.ndarray
    Iinv: np.ndarray
    va: np.ndarray
    wa: np.ndarray
    A0: np.ndarray
    xs: np.ndarray


class PassSums(NamedTuple):
    """Per sphere, per pass: right-hand side ``esum`` (6,) and matrix sums ``csum`` (10,) of the
    body solve, the marker force sums ``sums`` (6,) of the load increments, and ``share`` (6,)
    the node force on its inner cells (force, moment about the centre) after the spreading
    before."""
    esum: np.ndarray
    csum: np.ndarray
    sums: np.ndarray
    share: np.ndarray


class Loads(NamedTuple):
    """Per sphere (nsph, 3): hydrodynamic force and torque ``F``, ``T``, their marker parts
    ``Fibm``, ``Tibm`` and the force and torque spread onto the inner cells ``Fin``, ``Tin``."""
    F: np.ndarray
    T: np.ndarray
    Fibm: np.ndarray
    Tibm: np.ndarray
    Fin: np.ndarray
    Tin: np.ndarray
