"""Clusters of spheres that share no stencil node and no inner cell with the others.

Spheres closer than 2 (r_m + hw sqrt 3) may share stencil nodes, and a marker's stencil may reach
the inner cells of a sphere closer than r_m + R_in + hw sqrt 3; the connected groups of such
spheres (and of the spheres of one agglomerate) share none with the others. The multi-direct
passes of a cluster only read and write its own nodes, so each cluster runs its whole step alone,
on one thread (``forcing.py``). The pairs come from ``solver.particles.neighbours.pair_list``.
"""
import numpy as np

from .. import jit
from ..particles.neighbours import component_labels, union


@jit.kernel
def group(label, ngroup, first, members):
    """The elements of each group in increasing order: ``members[first[k]:first[k + 1]]``."""
    n = label.size
    for k in range(ngroup + 1):
        first[k] = 0
    for i in range(n):
        first[label[i] + 1] += 1
    for k in range(ngroup):
        first[k + 1] += first[k]
    fill = first[:ngroup].copy()
    for i in range(n):
        members[fill[label[i]]] = i
        fill[label[i]] += 1


@jit.kernel
def clusters(pairs, n, sph_agg, n_agg, implicit, cl):
    """Clusters of the n spheres whose stencils may share nodes or reach each other's inner cells
    (the pairs ``pairs`` = (npair, pi, pj, ...)) or that belong to one agglomerate (with
    ``implicit``; ``sph_agg``: agglomerate of each sphere, ``n_agg`` of them). Returns the number
    of clusters and fills ``cl`` = (cl_of, cl_first, cl_sph): the cluster of each sphere and the
    spheres of each cluster."""
    npair, pi, pj = pairs[0], pairs[1], pairs[2]
    cl_of, cl_first, cl_sph = cl
    parent = np.arange(n)
    for q in range(npair):
        union(parent, pi[q], pj[q])
    if implicit:
        first = np.full(n_agg, -1)
        for i in range(n):
            a = sph_agg[i]
            if first[a] < 0:
                first[a] = i
            else:
                union(parent, first[a], i)
    ncl = component_labels(parent, cl_of[:n])
    group(cl_of[:n], ncl, cl_first, cl_sph)
    return ncl
