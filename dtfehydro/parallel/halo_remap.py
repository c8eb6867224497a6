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
   broadcasts the new rows; every owner takes its own.

The remap is therefore serial on rank 0, over the clusters' particles only: O(flipped
particles) of memory and time there, not O(N / P) (a distributed remap, per cluster on the
owner of its smallest index, is what docs/parallel.md's plan (d) has next).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.geometry.tessellation import changed_tetrahedra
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


def changed_rows(comm, part, old_rows, touched_local):
    """The changed tetrahedra of this rank's buckets (step 1 of the module docstring), as
    global vertex rows (sorted within each row): the old rows ``old_rows`` (global, any order:
    the last step's rows of the buckets of this rank's particles) and the new own-bucket rows
    ``part.bucket_tets``, with the touched flags of the local particles ``touched_local``."""
    new_rows = np.asarray(part.bucket_tets, dtype=np.int64)
    old_rows = np.asarray(old_rows, dtype=np.int64).reshape(-1, 4)
    verts, inv = np.unique(np.concatenate([old_rows.ravel(), new_rows.ravel()]),
                           return_inverse=True)
    inv = inv.reshape(-1, 4)
    t_old = np.ascontiguousarray(inv[:old_rows.shape[0]])
    t_new = np.ascontiguousarray(inv[old_rows.shape[0]:])
    touched = _touched_of(comm, part.halo, touched_local, verts)
    a, b = changed_tetrahedra(t_old, t_new, touched)
    return verts[np.concatenate([a, b])]


def mass_remap(comm, part, fields, mass, u, vstar_old, vstar_new_local, old_rows, cs, pos,
               box, gradv_fn, n_global: int, tol: float = 1e-12, **options) -> int:
    """remap.mass_remap of the flips since the last step on the owned rows (module
    docstring): ``fields`` the owned velocity fields carried with the mass fluxes (the
    velocity first, then the predicted velocity and, with the consistent mass, w and
    w_pred), ``mass``, ``u`` the owned rows (all updated in place), ``vstar_old`` the owned
    particles' star volumes of the old connectivity at the new positions,
    ``vstar_new_local`` the new ones of the local particles, ``cs``, ``pos`` the owned sound
    speeds and wrapped positions, ``gradv_fn()`` the owned star velocity gradients (asked
    only where the options need them); ``options`` those of remap.mass_remap (entropy_jump,
    gamma, mach, shock).  Returns the number of particles remapped (all ranks).
    Collective."""
    h = part.halo
    o = h.owned_at
    vs_new = vstar_new_local[o]
    touched_own = np.abs(vs_new - vstar_old) > tol * vs_new
    touched_local, = h.local(touched_own)
    rows = changed_rows(comm, part, old_rows, touched_local)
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
    got, _ = comm.gatherv(np.ascontiguousarray(block).ravel(), root=0)
    new = None
    if comm.rank == 0:
        b = got.reshape(-1, block.shape[1])
        b = b[np.argsort(b[:, 0], kind="stable")]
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
        new = (n_rem, np.concatenate([m_n[:, None], u_n[:, None]] + f_n, axis=1))
    n_rem, vals = comm.bcast(new, root=0)
    mass[mine] = vals[at[mine], 0]
    u[mine] = vals[at[mine], 1]
    for i, f in enumerate(fields):
        f[mine] = vals[at[mine], 2 + 3 * i:5 + 3 * i]
    return int(n_rem)
