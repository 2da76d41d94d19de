"""Soft-sphere repulsion, eq. A4 of the seed: a linear spring along the centre line,
``F_1 = k (delta0 - s) n`` for ``s < delta0``, radial, frictionless and elastic, with elastic
energy ``k (delta0 - s)^2 / 2``. ``delta0 = 0.015 a`` sphere-sphere, ``0.0075 a`` sphere-wall, one
stiffness ``k`` (``params.InteractionParams.k``). Per-link helpers of the force kernels
(``forces.py``); the spring is integrated explicitly by the caller (velocity Verlet)."""
from typing import NamedTuple

import numpy as np

from .. import jit


class SpringLaw(NamedTuple):
    """Eq. A4 for one kind of contact (sphere-sphere or sphere-wall): switch, stiffness, range."""

    on: bool
    k: float
    delta0: float


class ContactList(NamedTuple):
    """Engaged springs written by a force kernel: sphere, partner (sphere or surface id), gap."""

    i: np.ndarray
    j: np.ndarray
    s: np.ndarray


@jit.kernel
def engaged(s, law):
    """Whether the spring of eq. A4 acts at gap s."""
    return law.on and s < law.delta0


@jit.kernel
def spring_force(s, law):
    """Magnitude k (delta0 - s) of the eq. A4 force along n (repulsive for s < delta0)."""
    return law.k * (law.delta0 - s)


@jit.kernel
def spring_energy(s, law):
    """Elastic energy k (delta0 - s)^2 / 2 of an engaged eq. A4 spring."""
    return 0.5 * law.k * (law.delta0 - s) ** 2


@jit.kernel
def tally(out, i, j, s, law, a, ncon, maxov, energy):
    """Record an engaged spring (sphere i, partner j, gap s) as number ``ncon`` of the ContactList
    ``out``; returns the updated count, largest overlap -s/a and elastic energy."""
    out.i[ncon] = i
    out.j[ncon] = j
    out.s[ncon] = s
    return ncon + 1, max(maxov, -s / a), energy + spring_energy(s, law)
