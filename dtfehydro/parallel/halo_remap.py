"""The mass flip remap (``hydro.flip_remap = "mass"``, hydro/dtfe/remap.py) in the halo form
(parallel/halo_run.py), bitwise the serial remap.

The serial remap works on the *cluster nodes* only: the particles of the tetrahedra that
one connectivity has and the other lacks, among those with a touched vertex (a star volume
that the flips changed).  Its flux graph's nodes are sorted by index and its edges are the
unique sorted pairs, so the graph, the Laplacian solve and the transport depend on the set of
changed tetrahedra, not on their order.  So:

1. every rank finds the changed tetrahedra of its own buckets: the last step's own-bucket
   rows came to the new owner of their bucket's particle (parallel/halo_run.py's flip count),
   where a tetrahedron's old and new rows meet (geometry/tessellation.changed_tetrahedra on
   the rows of this rank's buckets, the vertices renumbered in their global order, the
   touched flags of vertices outside the halo asked of their owners);
2. the changed rows are gathered to rank 0, which builds the flux graph
   (remap.flux_graph) and broadcasts its nodes;
3. the owners send the nodes' rows (mass, u, the star volumes, the sound speed, the
   position, the star velocity gradient, the velocity fields) to rank 0, which runs
   remap.mass_remap on them (``plan``: the serial graph and potential on the nodes' rows) and
   sends every owner the new rows of its nodes.

The remap is therefore serial on rank 0, over the clusters' particles only: O(flipped
particles) of memory and time there, not O(N / P) (a distributed remap, per cluster on the
owner of its smallest index, is what docs/parallel.md's plan (d) has next).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.geometry.tessellation import vertex_rows
from dtfehydro.hydro.dtfe import remap as _remap


def _lookup(sorted_keys, query):
    """(found, at): where each of ``query`` is in ``sorted_keys`` (ascending)."""
    if sorted_keys.size == 0:
        return np.zeros(query.shape, dtype=bool), np.zeros(query.shape, dtype=np.int64)
    at = np.minimum(np.searchsorted(sorted_keys, query), sorted_keys.size - 1)
    return sorted_keys[at] == query, at


def _touched_of(comm, halo, touched_local, gidx_query):
    """The touched flag of every particle ``gidx_query`` (global indices): from the local
    arrays where the particle is local, else asked of its owner (one all-gather each way;
    rare: the vertices of the last step's rows that left this rank's halo)."""
    here, at = _lookup(halo.gidx, gidx_query)
    out = np.zeros(gidx_query.shape, dtype=bool)
    out[here] = touched_local[at[here]]
    missing = np.unique(gidx_query[~here])
    asked = comm.allgather(missing)
    go, t_own = halo.gidx[halo.owned_at], touched_local[halo.owned_at]
    mine = []
    for q in asked:
        ok, a = _lookup(go, q)
        mine.append((q[ok], t_own[a[ok]]))
    answers = comm.allgather(mine)
    if missing.size:
        keys = np.concatenate([a[comm.rank][0] for a in answers])
        vals = np.concatenate([a[comm.rank][1] for a in answers])
        o = np.argsort(keys)
        sel = ~here
        ok, a = _lookup(keys[o], gidx_query[sel])
        if not np.all(ok):
            raise RuntimeError(f"rank {comm.rank}: a vertex of the last step's rows has no "
                               "owner")
        out[sel] = vals[o][a]
    return out


def bucket_rows(part, old_rows):
    """(old, new): the last step's rows of this rank's buckets (``old_rows``: global vertex
    indices, any order) and the new ones (``part.bucket_tets``), as fresh int64 arrays.  The
    flip count, the consistent mass's carried factors and the mass remap's changed tetrahedra
    all compare these two lists; geometry/tessellation.vertex_rows keeps their sorted rows
    while the arrays live (the step's evaluation), by the arrays' identity."""
    return (np.ascontiguousarray(np.asarray(old_rows, dtype=np.int64).reshape(-1, 4)),
            np.array(part.bucket_tets, dtype=np.int64))


def sorted_rows(rows):
    """The lexicographically sorted vertex rows of ``rows`` and the permutation (or None)
    that sorts them (geometry/tessellation.vertex_rows)."""
    sv, perm = vertex_rows(rows)
    return (sv if perm is None else np.ascontiguousarray(sv[perm])), sv, perm


def changed_rows(comm, part, keys, touched_local):
    """The changed tetrahedra of this rank's buckets (step 1 of the module docstring) as
    sorted global vertex rows: geometry/tessellation.changed_tetrahedra (the rows of each list
    the other lacks, with a touched vertex) on :func:`bucket_rows`' ``keys``, the touched
    flags of the local particles ``touched_local`` (those of an old row's vertices that left
    the halo asked of their owners).  Collective."""
    from dtfehydro.kernels.periodic import unmatched_flags
    h = part.halo
    old, new = keys
    (a, sv_a, pa), (b, sv_b, pb) = sorted_rows(old), sorted_rows(new)
    fa, fb = np.empty(a.shape[0], dtype=np.uint8), np.empty(b.shape[0], dtype=np.uint8)
    unmatched_flags(a, b, fa, fb)
    flag_old, flag_new = fa.copy(), fb.copy()
    if pa is not None:
        flag_old[pa] = fa
    if pb is not None:
        flag_new[pb] = fb
    i_new = np.nonzero(flag_new)[0]
    t_new = np.any(touched_local[part.tets[part.own_at[i_new]]], axis=1)
    i_old = np.nonzero(flag_old)[0]
    q = old[i_old]
    here, at = _lookup(h.gidx, q)
    t_q = np.zeros(q.shape, dtype=bool)
    t_q[here] = touched_local[at[here]]
    missing = np.unique(q[~here])
    got = _touched_of(comm, h, touched_local, missing)     # collective, also when empty
    if missing.size:
        t_q[~here] = got[np.searchsorted(missing, q[~here])]
    return np.concatenate([sv_a[i_old[np.any(t_q, axis=1)]], sv_b[i_new[t_new]]])


def mass_remap(comm, part, fields, mass, u, vstar_old, vstar_new_local, keys, cs, pos,
               box, gradv_fn, n_global: int, tol: float = 1e-12, **options) -> int:
    """remap.mass_remap of the flips since the last step on the owned rows (module
    docstring): ``fields`` the owned velocity fields carried with the mass fluxes (the
    velocity first, then the predicted velocity and, with the consistent mass, w and
    w_pred), ``mass``, ``u`` the owned rows (all updated in place), ``vstar_old`` the owned
    particles' star volumes of the old connectivity at the new positions,
    ``vstar_new_local`` the new ones of the local particles, ``keys`` :func:`bucket_rows`'
    result, ``cs``, ``pos`` the owned sound
    speeds and wrapped positions, ``gradv_fn()`` the owned star velocity gradients (asked
    only where the options need them); ``options`` those of remap.mass_remap (entropy_jump,
    gamma, mach, shock).  Returns the number of particles remapped (all ranks).
    Collective."""
    h = part.halo
    o = h.owned_at
    vs_new = vstar_new_local[o]
    touched_own = np.abs(vs_new - vstar_old) > tol * vs_new
    touched_local, = h.local(touched_own)
    rows = changed_rows(comm, part, keys, touched_local)
    got, _ = comm.gatherv(np.ascontiguousarray(rows, dtype=np.float64).ravel(), root=0)
    nodes = None
    if comm.rank == 0:
        changed = got.reshape(-1, 4).astype(np.int64)
        nodes, ea, eb, comp = _remap.flux_graph(changed, n_global)
    nodes = comm.bcast(nodes, root=0)
    if nodes.size == 0:
        return 0
    g = h.gidx[o]
    at = np.minimum(np.searchsorted(nodes, g), nodes.size - 1)
    mine = np.nonzero(nodes[at] == g)[0]           # the owned rows that are nodes
    need_g = options.get("mach", 0.0) > 0 or options.get("shock", 0.0) > 0
    cols = [g[mine].astype(np.float64)[:, None], mass[mine, None], u[mine, None],
            vstar_old[mine, None], vs_new[mine, None], cs[mine, None], pos[mine]]
    if need_g:
        cols.append(gradv_fn()[mine].reshape(mine.size, 9))
    cols += [f[mine] for f in fields]
    block = np.concatenate(cols, axis=1)
    got, counts = comm.gatherv(np.ascontiguousarray(block).ravel(), root=0)
    blocks, n_rem = [np.zeros((0, 2 + 3 * len(fields)))] * comm.size, 0
    if comm.rank == 0:
        b = got.reshape(-1, block.shape[1])
        order = np.argsort(b[:, 0], kind="stable")   # the nodes' order (ascending index)
        b = b[order]
        k = nodes.size
        m_n, u_n = b[:, 1].copy(), b[:, 2].copy()
        vo, vn, cs_n = b[:, 3].copy(), b[:, 4].copy(), b[:, 5].copy()
        p_n = np.ascontiguousarray(b[:, 6:9])
        c = 9
        g_n = None
        if need_g:
            g_n = np.ascontiguousarray(b[:, 9:18]).reshape(k, 3, 3)
            c = 18
        f_n = [np.ascontiguousarray(b[:, c + 3 * i:c + 3 * i + 3]) for i in range(len(fields))]
        phi = _remap.laplacian_potential(vn - vo, ea, eb, comp)
        plan = (np.arange(k), phi, ea, eb, comp)
        n_rem = _remap.mass_remap(m_n, f_n[0], u_n, vo, vn, None, None, tuple(f_n[1:]),
                                  cs=cs_n, pos=p_n, box=box,
                                  gradv=(lambda: g_n) if need_g else None, plan=plan,
                                  **options)
        new = np.empty((k, 2 + 3 * len(fields)))
        new[order] = np.concatenate([m_n[:, None], u_n[:, None]] + f_n, axis=1)
        rows = np.cumsum([0] + [int(x) // block.shape[1] for x in counts])
        blocks = [new[rows[q]:rows[q + 1]] for q in range(comm.size)]   # back to the senders
    vals = comm.alltoallv(blocks)[0]                 # each rank's own nodes, in its order
    n_rem = comm.bcast(n_rem, root=0)
    mass[mine] = vals[:, 0]
    u[mine] = vals[:, 1]
    for i, f in enumerate(fields):
        f[mine] = vals[:, 2 + 3 * i:5 + 3 * i]
    return int(n_rem)
