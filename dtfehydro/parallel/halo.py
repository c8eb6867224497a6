"""The halo form's particle layout (docs/parallel.md, "The halo form", steps (b) and (c)):
a rank holds the particles it owns and ghost copies of the other ranks' particles near its
domain, not the whole state.  The halo form (parallel/halo_run.py, ``DTFEHYDRO_HALO=1``) runs
on it; the replicated form holds the whole state on every rank (docs/parallel.md).

The layout keeps every rank's *local* particles (owned and ghosts) in ascending global index.
That one rule is what keeps the serial orders: a kernel that visits particles, pairs or
tetrahedra in index order visits the local ones in the order of their global indices, so a
per-particle sum of an owned particle over local data adds the serial terms in the serial
order (parallel/owned.py's argument, with local arrays instead of full ones), and every
index tie-break is the serial one.

- :func:`ghost_targets`: which of a rank's particles are ghosts of which other domain: those
  with a periodic copy within ``width`` of the domain's box (per axis, one of x, x - L, x + L
  in [lo - width, hi + width]; the copy is sent at its primary position, so a consumer that
  builds periodic images or minimum-image separations from the local set sees what it would
  see in the whole set, up to ``width`` from its domain).
- :class:`Halo`: the layout of one rank for given owned rows and domains (one Alltoallv of
  the ghosts' global indices and positions), and :meth:`Halo.refresh`, the halo exchange of
  any per-particle rows from their owners to the ranks that hold them as ghosts (one
  Alltoallv: only the ghosts' rows travel, not every owned row to every rank as the
  replicated form's all-gathers do).
- :func:`migrate`: after a drift or a new decomposition, the owned rows of the particles
  whose owner changed move to their new owner (one Alltoallv); every rank's owned rows stay
  in ascending global index.

Every row is copied, never combined: the results are bitwise.
"""
from __future__ import annotations

import numpy as np


def ghost_targets(pos: np.ndarray, domains: np.ndarray, box: np.ndarray, width,
                  skip: int | None = None) -> list:
    """For every domain q (``domains`` (P, 2, 3)), the rows of ``pos`` (n, 3), positions in
    [0, L)^3, with a periodic copy inside the box of q grown by ``width`` (a number, or one
    per domain) (ascending rows; an empty array for q = ``skip``)."""
    pos = np.asarray(pos, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    wq = np.broadcast_to(np.asarray(width, dtype=np.float64), (domains.shape[0],))
    out = []
    for q in range(domains.shape[0]):
        if q == skip:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        lo, hi = domains[q, 0] - wq[q], domains[q, 1] + wq[q]
        inside = np.ones(pos.shape[0], dtype=bool)
        for a in range(3):
            x = pos[:, a]
            ok = (x >= lo[a]) & (x <= hi[a])
            ok |= (x + box[a] >= lo[a]) & (x + box[a] <= hi[a])
            ok |= (x - box[a] >= lo[a]) & (x - box[a] <= hi[a])
            inside &= ok
        out.append(np.nonzero(inside)[0])
    return out


def _pack(rows_list, arrays) -> list:
    """For every destination, the rows of ``arrays`` (each (n, ...)) side by side as float64
    (integers < 2^53 exact)."""
    out = []
    for rows in rows_list:
        cols = []
        for a in arrays:
            k = int(np.prod(np.shape(a)[1:], dtype=np.int64))
            cols.append(np.asarray(a)[rows].reshape(rows.size, k).astype(np.float64))
        out.append(np.concatenate(cols, axis=1) if cols else np.zeros((rows.size, 0)))
    return out


def _unpack(block: np.ndarray, like) -> list:
    """The columns of ``block`` back into arrays shaped and typed as ``like`` (rows first)."""
    out, c = [], 0
    for a in like:
        a = np.asarray(a)
        k = int(np.prod(a.shape[1:], dtype=np.int64))
        out.append(block[:, c:c + k].astype(a.dtype).reshape((block.shape[0],) + a.shape[1:]))
        c += k
    return out


class Halo:
    """One rank's local particles: the owned rows (``gidx_owned`` ascending, their positions
    ``pos_owned``) and the ghosts of the other ranks within ``width`` of its domain, in one
    array in ascending global index (module docstring).  ``width``: a number, or every
    rank's own width (P,) (the same array on every rank: a sender uses the receiver's).

    ``gidx`` (n_local,) the global indices; ``own`` (n_local,) which are owned, ``owner`` the
    rank that owns each; ``owned_at``
    the local rows of the owned particles (in the order of ``gidx_owned``); ``pos`` the local
    positions.  ``ghost_fraction`` = ghosts / owned; ``bytes_sent`` what the layout's
    exchange sent."""

    def __init__(self, comm, box, domains, width: float, gidx_owned, pos_owned):
        self.comm = comm
        self.box = np.asarray(box, dtype=np.float64)
        self.domains = np.asarray(domains, dtype=np.float64)
        self.widths = np.broadcast_to(np.asarray(width, dtype=np.float64),
                                      (self.domains.shape[0],)).copy()
        self.width = float(self.widths[comm.rank])
        gidx_owned = np.asarray(gidx_owned, dtype=np.int64)
        pos_owned = np.asarray(pos_owned, dtype=np.float64)
        if gidx_owned.size > 1 and np.any(np.diff(gidx_owned) <= 0):
            raise ValueError("Halo: the owned global indices must be strictly ascending")
        # the owned rows each other rank needs as ghosts, and the exchange of their indices
        # and positions
        self.send_rows = ghost_targets(pos_owned, self.domains, self.box, self.widths,
                                       skip=comm.rank)
        sent0 = getattr(comm, "bytes_sent", 0)
        got = comm.alltoallv(_pack(self.send_rows, [gidx_owned, pos_owned]))
        self.bytes_sent = getattr(comm, "bytes_sent", 0) - sent0
        g_gidx = np.concatenate([b[:, 0] for b in got]).astype(np.int64)
        g_pos = np.concatenate([b[:, 1:4] for b in got]).reshape(-1, 3)
        self.recv_counts = [b.shape[0] for b in got]
        allg = np.concatenate([gidx_owned, g_gidx])
        order = np.argsort(allg, kind="stable")
        if allg.size > 1 and np.any(np.diff(allg[order]) == 0):
            raise RuntimeError("Halo: a particle arrived twice (two ranks own it: a bug)")
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        self.gidx = allg[order]
        self.n_owned = int(gidx_owned.size)
        self.owned_at = inv[:self.n_owned]
        self.ghost_at = inv[self.n_owned:]       # local rows of the ghosts, in arrival order
        self.own = np.zeros(self.gidx.size, dtype=bool)
        self.own[self.owned_at] = True
        self.owner = np.empty(self.gidx.size, dtype=np.int64)   # the rank owning each row
        self.owner[self.owned_at] = comm.rank
        self.owner[self.ghost_at] = np.repeat(np.arange(len(got)), self.recv_counts)
        self.pos = np.empty((self.gidx.size, 3))
        self.pos[self.owned_at] = pos_owned
        self.pos[self.ghost_at] = g_pos

    @property
    def n_local(self) -> int:
        return int(self.gidx.size)

    @property
    def ghost_fraction(self) -> float:
        return (self.n_local - self.n_owned) / max(self.n_owned, 1)

    def local(self, *owned_arrays) -> list:
        """Local arrays (n_local, ...) from owned rows (n_owned, ...): the owned rows placed,
        the ghosts' rows fetched from their owners (:meth:`refresh`)."""
        out = []
        for a in owned_arrays:
            a = np.asarray(a)
            full = np.zeros((self.n_local,) + a.shape[1:], dtype=a.dtype)
            full[self.owned_at] = a
            out.append(full)
        return self.refresh(*out)

    def refresh(self, *local_arrays) -> list:
        """The halo exchange: every ghost row of ``local_arrays`` (each (n_local, ...))
        replaced by its owner's row (one Alltoallv of the ghosts' rows only); the owned rows
        untouched.  Returns the arrays (updated in place)."""
        owned = [np.asarray(a)[self.owned_at] for a in local_arrays]
        sent0 = getattr(self.comm, "bytes_sent", 0)
        got = self.comm.alltoallv(_pack(self.send_rows, owned))
        self.bytes_sent += getattr(self.comm, "bytes_sent", 0) - sent0
        block = np.concatenate(got) if got else np.zeros((0, 0))
        for a, g in zip(local_arrays, _unpack(block, local_arrays)):
            a[self.ghost_at] = g
        return list(local_arrays)


def migrate(comm, gidx_owned, arrays, new_owner):
    """Move the owned rows whose owner changed: ``gidx_owned`` (n,) ascending, ``arrays`` the
    owned per-particle rows (each (n, ...)), ``new_owner`` (n,) the rank each is owned by
    next.  Returns (gidx, arrays) of this rank's owned particles after the move, in ascending
    global index (one Alltoallv; rows copied: bitwise)."""
    gidx_owned = np.asarray(gidx_owned, dtype=np.int64)
    new_owner = np.asarray(new_owner, dtype=np.int64)
    rows = [np.nonzero(new_owner == q)[0] for q in range(comm.size)]
    got = comm.alltoallv(_pack(rows, [gidx_owned] + list(arrays)))
    block = np.concatenate(got)
    g = block[:, 0].astype(np.int64)
    order = np.argsort(g, kind="stable")
    out = _unpack(block[order][:, 1:], arrays)
    return g[order], out
