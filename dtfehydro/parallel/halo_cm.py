"""The Hamiltonian consistent mass (hydro/dtfe/inertia.py, ``hydro.consistent_mass`` > 0 with
the ``count`` weights, the default) in the halo form (parallel/halo_run.py): every rank holds
the canonical momentum per mass w of its own particles, and the weights, the Mach factors, the
restore and the start-up solve run on its local arrays, bitwise the serial scheme's
(tests/unit/test_halo.py, tests/mpi).

- **Weights** c_T = beta f_T min_i m_i / (5 n_i): a function of the tetrahedron's vertices,
  computed on every local tetrahedron from the local masses and star counts (the ghosts' from
  their owners).
- **Mach factors** f_T, fixed when a tetrahedron is created: the owner of a bucket decides
  for the rows of its bucket.  The last step's own-bucket rows travel with their factors to
  the new owner of their bucket's particle (a tetrahedron's bucket is that of its
  smallest-id vertex, so a tetrahedron that survives the flips meets its old row there):
  a match keeps the old factor (inertia.carried_factors), a new row takes
  inertia.mach_factors from the local velocities and sound speeds.  The other local rows
  take their bucket owner's values (HaloPart.tet_values).
- **v = K w** (:func:`velocity`): the owned rows of inertia.velocity over the local
  tetrahedra (every tetrahedron of an owned particle is local: the serial sums in the serial
  order), w's ghost rows from their owners.
- **The restore** (:func:`restore`): the particle energies' jumps of the owned particles;
  the clusters of the flagged particles labelled by the smallest global index in them
  (:func:`cluster_labels`: local union-find, then min-label propagation over the halo until no
  label changes on any rank), numbered in the order of those indices (the serial numbering);
  the per-cluster sums as reproducible sums of each rank's terms (a particle's by its owner,
  a tetrahedron's by the owner of its bucket) reduced over the ranks; the update of the owned
  particles' w and u.  Every rank holds the per-cluster arrays (one all-gather of the
  clusters' smallest indices, and the sums' Allreduce over all clusters): O(clusters) per
  rank, not O(N / P).
- **The start-up solve** K w = v: inertia.momentum_from_velocity on the owned rows, its
  Laplacian from a halo exchange of the iterate, its dot products reproducible sums over the
  ranks.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.core import reprosum
from dtfehydro.hydro.dtfe import inertia
from dtfehydro.kernels.geometry import tet_laplacian


def laplacian_rows(part, c_local, y_owned) -> np.ndarray:
    """The owned rows of L y (L the weights' Laplacian over the local tetrahedra), the ghosts'
    rows of y from their owners."""
    y, = part.halo.local(np.ascontiguousarray(y_owned))
    lap = np.empty_like(y)
    tet_laplacian(part.tets, c_local, y, lap)
    return lap[part.halo.owned_at]


def velocity(part, c_local, mass_local, w_owned):
    """(v_owned, w_local): v = K w = w + m^-1 L w for the owned particles (inertia.velocity on
    the local arrays), and w with its ghosts' rows (the caller's particle energies use it)."""
    w, = part.halo.local(np.ascontiguousarray(w_owned))
    v = inertia.velocity(part.tets, c_local, mass_local, w, 1.0)
    return np.ascontiguousarray(v[part.halo.owned_at]), w


def momentum_from_velocity(part, c_local, mass_owned, v_owned, start=None):
    """w (owned rows) with K w = v: the serial start-up solve (inertia.momentum_from_velocity),
    bitwise, on the rows of this rank.  Collective."""
    return inertia.momentum_from_velocity(
        None, None, mass_owned, v_owned, 1.0, start=start,
        apply_lap=lambda y: laplacian_rows(part, c_local, y), comm=part.comm)


def factors(part, vel_local, cs_local, mach0: float, keys=None, old_f=None):
    """f_T of every local tetrahedron: the own buckets' rows carried from the last step's rows
    (``keys``: halo_remap.bucket_rows of them and the new rows) with their factors ``old_f``,
    or fresh (inertia.mach_factors) where new or without old rows; the other rows from their
    bucket's owner.  Returns (f_local, f_own)."""
    own = np.ascontiguousarray(part.tets[part.own_at])

    def fresh(idx=None):
        return inertia.mach_factors(own, vel_local, cs_local, mach0, idx)
    if keys is None:
        f_own = fresh()
    else:
        old, new = keys              # halo_remap.bucket_rows (their sorted rows are kept)
        f_own = inertia.carried_factors(old, np.asarray(old_f, dtype=np.float64), new, fresh)
    return part.tet_values(f_own), f_own


def cluster_labels(part, ch_local):
    """The clusters of the flagged local particles (``ch_local``: owned and ghosts, the ghosts'
    flags from their owners), connected through the tetrahedra as in
    kernels/geometry.cluster_labels, across the ranks: (comp_local, nc), comp the cluster's
    number in the order of the clusters' smallest global indices (the serial numbering), -1
    where not flagged; nc the number of clusters over all ranks.  Collective."""
    from dtfehydro.kernels.geometry import cluster_labels as _local_labels
    h, comm = part.halo, part.comm
    o = h.owned_at
    loc = np.empty(h.n_local, dtype=np.int64)
    nloc = int(_local_labels(part.tets, np.ascontiguousarray(ch_local), loc))
    fl = np.nonzero(ch_local)[0]
    lab = np.where(ch_local, h.gidx, -1).astype(np.int64)
    big = np.iinfo(np.int64).max
    while True:
        # every local component takes the smallest label of its members (the ghosts' labels
        # are their owners'); a particle's component on its owner's rank contains every
        # flagged neighbour it has, so the fixed point is the global cluster's smallest index
        cmin = np.full(max(nloc, 1), big, dtype=np.int64)
        np.minimum.at(cmin, loc[fl], lab[fl])
        new_o = np.where(ch_local[o], cmin[np.maximum(loc[o], 0)], -1)
        changed = int(np.count_nonzero(new_o != lab[o]))
        lab[o] = new_o
        h.refresh(lab)
        if comm.allreduce_sum(changed) == 0:
            break
    go = h.gidx[o]
    roots = np.sort(np.concatenate(comm.allgather(go[ch_local[o] & (lab[o] == go)])))
    comp = np.where(ch_local, np.searchsorted(roots, lab), -1).astype(np.int64)
    bad = ch_local & ((comp >= roots.size) | (roots[np.minimum(comp, max(roots.size - 1, 0))]
                                              != lab)) if roots.size else ch_local
    if np.any(bad):        # cannot happen at the fixed point; guards the kernels' indexing
        raise RuntimeError(f"rank {comm.rank}: the restore's cluster labels did not settle "
                           f"(particle {int(h.gidx[np.nonzero(bad)[0][0]])})")
    return comp, int(roots.size)


def restore(part, e_old, e_new, c_local, mass_local, w_local, w_owned, u_owned,
            n_global: int, m_global: int, stats=None) -> int:
    """inertia.restore_clusters on the owned rows (module docstring): ``e_old``, ``e_new``
    the owned particles' energies before and after the flips (inertia.particle_energies over
    the old and the new local tetrahedra); ``w_local`` the canonical momenta with the ghosts'
    rows (not yet restored); ``w_owned`` and ``u_owned`` updated in place.  Returns the
    number of clusters (all ranks).  Collective."""
    from dtfehydro.kernels.geometry import cluster_quadratic_terms
    comm, h = part.comm, part.halo
    de = e_new - e_old
    ch = np.abs(de) > 1e-14 * (np.abs(e_old) + np.abs(e_new))
    if comm.allreduce_sum(int(np.count_nonzero(ch))) == 0:
        return 0
    ch_local, = h.local(ch)
    comp_local, nc = cluster_labels(part, ch_local)
    o = h.owned_at
    comp = comp_local[o]
    idx = np.nonzero(ch)[0]
    jump, mc, mu = inertia._cluster_means(comp, nc, de, mass_local[o], w_owned, idx, comm,
                                          n_terms=n_global)
    tsel = np.ascontiguousarray(part.own_at, dtype=np.int64)
    pidx = np.ascontiguousarray(o[idx], dtype=np.int64)
    grp = np.empty(pidx.size + tsel.size, dtype=np.int64)
    terms = np.empty((grp.size, 2))
    m = cluster_quadratic_terms(part.tets, np.ascontiguousarray(c_local),
                                np.ascontiguousarray(w_local), mass_local, comp_local, mu, 0.5,
                                pidx, tsel, grp, terms)
    a = reprosum.group_sums(terms[:m], grp[:m], nc, n_terms=n_global + m_global, comm=comm)
    a1, a2 = a[:, 0], a[:, 1]
    return inertia._restore_apply(a2, a1 + 2.0 * a2, jump, mc, mu, comp[idx], idx, w_owned,
                                  u_owned, stats)
