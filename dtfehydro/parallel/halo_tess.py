"""The periodic Delaunay tessellation from the halo layout (docs/parallel.md, "The halo
form", step 2): every rank builds the tetrahedra of its own buckets from its owned particles
and the ghosts the halo exchange brings (parallel/halo.py), without the whole particle
state; parallel/halo_run.py (the halo form) uses it, the replicated form uses
parallel/tessellate.py.

The same steps as parallel/tessellate.py's distributed rebuild, on local arrays:

1. the layout (:class:`~dtfehydro.parallel.halo.Halo`) of the owned particles and of every
   particle with a periodic copy within the ghost width g of the domain; the local periodic
   images within the margin d of the box (geometry/tessellation.periodic_images of the local
   set: every image inside [lo - g, hi + g] is an image of a local particle);
2. tessellate the local images inside [lo - g, hi + g], keep the tetrahedra whose
   smallest-id vertex is an owned primary point, check their circumspheres
   (parallel/tessellate._local, unchanged: it works on whatever point set it is given, with
   the jitter of the particles' ids and the spacing of the *global* particle number);
3. inconclusive circumspheres grow that rank's g by 1.5 (every rank then redoes the layout:
   the exchange is collective, and a sender uses each receiver's own width); a circumsphere
   past the padded box grows d on every rank, as in the serial code;
4. the canonical order of the own buckets (tessellate._order_own_buckets with the ranks of
   the *local* ids: the order of ids is all it needs) and the rows in the serial form
   (kernels/periodic.place_rows), the local particle indices replaced by global ones;
5. the volume check: the signed volumes of all ranks' own buckets, a reproducible sum
   (core/reprosum.py), must be the box's; where not, the ghost widths double, as in
   tessellate.py.

The result is the serial tessellation's rows of this rank's buckets, in the serial order, bit
for bit (tests/unit/test_halo.py).

:func:`local_tessellation` then adds the other *local* tetrahedra, those with an owned vertex
in another rank's bucket: every rank sends each of its bucket rows to the ranks that own one
of its other vertices (one Alltoallv), and the received rows join its own in the serial order
(buckets in the order of their smallest id: a stable sort, since a bucket's rows arrive whole
and ordered from its one owner).  A received row with a vertex outside the receiver's halo
(its ghost layer too thin for that tetrahedron) makes every rank redo it all with ghost
layers 1.5 times as wide.  :class:`HaloPart` gives the local tetrahedra the interface of
parallel/owned.Ownership (``tets``, ``shifts``, ``star_sum``, ``tet_volumes``, ``exchange``
as the halo exchange), so the owned kernels run on local arrays: the DTFE star volumes,
densities, pressure forces and du/dt of the owned particles from the local data alone,
bitwise the serial ones (tests/unit/test_halo.py).  :meth:`HaloPart.tet_values` copies a
per-tetrahedron value decided by a bucket's owner to the other ranks that hold the row (the
consistent mass's factors, parallel/halo_cm.py); :func:`serial_tet_values` and
:func:`serial_rows` map the local rows to and from the serial tetrahedron order (checkpoints,
restarts).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.core import reprosum
from dtfehydro.geometry import tessellation as _serial
from dtfehydro.geometry.tessellation import (_DUP_MSG, JITTER, MAX_TRIES, TessellationError,
                                             jitter, mean_spacing, periodic_images)
from dtfehydro.kernels.geometry import star_sum as _star_sum
from dtfehydro.kernels.periodic import place_rows
from dtfehydro.parallel.halo import Halo
from dtfehydro.parallel.tessellate import GHOST_GROWTH, _local, _order_own_buckets


class OwnBuckets:
    """This rank's buckets of the periodic tessellation: ``tets`` (K,4) global particle
    indices and ``shifts`` (K,4,3) int8, in the serial canonical order; the margin ``margin``
    and retry count ``retries`` (the serial run's), the ghost width ``width`` that sufficed,
    and the halo layout ``halo`` of that width."""

    def __init__(self, tets, shifts, margin, retries, width, halo, ids_local):
        self.tets, self.shifts = tets, shifts
        self.margin, self.retries, self.width, self.halo = margin, retries, width, halo
        self.ids_local = ids_local       # the ids of the halo's local particles


def own_buckets(comm, box, domains, gidx_owned, pos_owned, ids_owned, n_global: int,
                margin: float = _serial.MARGIN, ghost_factor: float = 1.0) -> OwnBuckets:
    """The tetrahedra of this rank's buckets (module docstring) from its owned particles:
    ``gidx_owned`` ascending global indices, ``pos_owned`` their positions in [0, L)^3,
    ``ids_owned`` their particle ids; ``n_global`` the particle count of all ranks; ``domains``
    the decomposition (P, 2, 3) that owns them; the ghost width starts at ``ghost_factor``
    times the margin (as tessellate.py's remembered factor).  Collective."""
    box = np.asarray(box, dtype=np.float64)
    s = mean_spacing(int(n_global), box)
    js = JITTER * s
    d = margin * s
    dom = np.asarray(domains, dtype=np.float64)[comm.rank]
    vbox = float(np.prod(box))
    for attempt in range(MAX_TRIES):
        g = d * ghost_factor
        while True:
            widths = np.array(comm.allgather(g))
            halo = Halo(comm, box, domains, widths, gidx_owned, pos_owned)
            ids_loc, = halo.local(np.asarray(ids_owned, dtype=np.int64))
            n = halo.n_local
            pts, orig, shf = periodic_images(halo.pos, box, d)
            pts_j = pts + (jitter(ids_loc) * js)[orig]
            lo_g, hi_g = np.full(3, -d + js), box + d - js
            res = _local(pts, pts_j, orig, shf, ids_loc, n, dom, box, g, lo_g, hi_g, js)
            status = comm.allgather((res[1] > 0, res[2], res[3]))
            if any(x[2] for x in status):
                raise TessellationError(_DUP_MSG)
            if any(x[0] for x in status):
                if res[1] > 0:
                    g *= GHOST_GROWTH
                continue
            nbad = sum(x[1] for x in status)
            if nbad:
                break                            # the serial margin check fails: grow d
            kept = res[0]
            rank_of = np.empty(n, dtype=np.int64)
            rank_of[np.argsort(ids_loc, kind="stable")] = np.arange(n)
            mine = np.sort(rank_of[halo.owned_at])
            sv, neg, _ = _order_own_buckets(*kept, orig, shf, rank_of, n, mine)
            vid = np.empty((sv.shape[0], 4), dtype=np.int64)
            vsh = np.empty((sv.shape[0], 4, 3), dtype=np.int8)
            place_rows(np.ascontiguousarray(sv), np.ascontiguousarray(neg),
                       np.arange(sv.shape[0]), orig, shf, vid, vsh)
            vol = _signed_volumes(halo.pos, box, vid, vsh)
            total = reprosum.total(vol, comm=comm)
            if abs(total - vbox) > 1e-8 * vbox:
                covers = np.all(dom[0] - g <= -d) and np.all(dom[1] + g >= box + d)
                if not all(comm.allgather(bool(covers))):
                    g *= 2.0
                    continue
                nbad = -1
                break
            return OwnBuckets(halo.gidx[vid], vsh, d, attempt, g, halo, ids_loc)
        d *= 1.5
    raise TessellationError(f"the tessellation margin or volume check failed {MAX_TRIES} times "
                            f"(last margin {d / s:.3g} spacings)")


def _signed_volumes(pos, box, tets, shifts) -> np.ndarray:
    from dtfehydro.kernels.geometry import tet_geometry
    vol = np.empty(tets.shape[0])
    grad = np.empty((tets.shape[0], 4, 3))
    tet_geometry(np.ascontiguousarray(pos), box, np.ascontiguousarray(tets),
                 np.ascontiguousarray(shifts), vol, grad)
    return vol


class HaloPart:
    """The local tetrahedra of one rank on its halo layout, with the interface the owned
    kernels use (parallel/owned.Ownership's): ``tets`` (K,4) *local* particle indices and
    ``shifts`` in the serial order, ``n`` the local particle count, ``own`` / ``idx`` the owned
    rows, :meth:`exchange` the halo exchange (every ghost row from its owner)."""

    def __init__(self, halo, tets_local, shifts, box):
        self.halo, self.comm = halo, halo.comm
        self.rank, self.size = halo.comm.rank, halo.comm.size
        self.n = halo.n_local
        self.own = halo.own
        self.idx = halo.owned_at
        self.box = np.asarray(box, dtype=np.float64)
        self.tets = np.ascontiguousarray(tets_local, dtype=np.int64)
        self.shifts = np.ascontiguousarray(shifts)
        self.lt = None

    @property
    def n_local_tets(self) -> int:
        return int(self.tets.shape[0])

    def tet_volumes(self, pos):
        from dtfehydro.kernels.geometry import tet_geometry
        m = self.n_local_tets
        vol, grad = np.empty(m), np.empty((m, 4, 3))
        tet_geometry(np.ascontiguousarray(pos), self.box, self.tets, self.shifts, vol, grad)
        return vol, grad

    def star_sum(self, per_tet) -> np.ndarray:
        out = np.empty(self.n)
        _star_sum(self.tets, per_tet, out)
        return out

    def exchange(self, *arrays) -> list:
        """Copies of ``arrays`` (each (n_local, ...)) with every ghost row replaced by its
        owner's (the owned rows are this rank's)."""
        return self.halo.refresh(*[np.array(a, copy=True) for a in arrays])

    def tet_values(self, own_values) -> np.ndarray:
        """A per-tetrahedron array over all the local tetrahedra (part.tets) from its values on
        this rank's own buckets (``own_values`` (K,) in the order of ``bucket_tets``): every
        other local row from the owner of its bucket, by the routing of
        :func:`local_tessellation` (one Alltoallv; values copied: bitwise).  Collective."""
        v = np.asarray(own_values, dtype=np.float64)
        out = np.empty(self.n_local_tets)
        out[self.own_at] = v
        got = self.comm.alltoallv([v[r].reshape(-1, 1) for r in self.sent_rows])
        if self.recv_at.size:
            out[self.recv_at] = np.concatenate(got)[:, 0]
        return out

    def edges(self, vol_local):
        """The Delaunay edges with an owned end in the serial edge order (local indices) and
        their summed tetrahedron volumes (pi, pj, shift, svol), as Ownership.edges: the edges
        of the local tetrahedra from scratch (geometry/tessellation.edges_of sorts them by
        (pi, pj, shift), and the local order is the global one), those with an owned end."""
        if getattr(self, "_edges", None) is None:
            from dtfehydro.geometry.tessellation import edges_of
            from dtfehydro.kernels.viscosity import edge_volume_sum
            ed = edges_of(self.tets, self.shifts, self.n)
            svol = np.empty(ed.pi.shape[0])
            edge_volume_sum(ed.tet_edge, vol_local, svol)
            keep = self.own[ed.pi] | self.own[ed.pj]
            self._edges = tuple(np.ascontiguousarray(a[keep])
                                for a in (ed.pi, ed.pj, ed.shift, svol))
        return self._edges

    def gather_edges(self, pi, values):
        """The per-edge values of the edges with an owned end (the edge viscosity's q): kept
        here for :func:`serial_edge_values` (a checkpoint); returns None, as on the ranks
        other than 0 of the replicated form."""
        self.edge_values = (pi, values)
        return None


def _sorted_by_key(comm, key, values, root: int = 0):
    """Every rank's ``values`` (K, ...) float64 rows, on ``root``, stably sorted by ``key``
    (K,) int64 over the concatenation in rank order (each key's rows come from one rank, in
    order, so this is their serial order); None on the other ranks."""
    values = np.asarray(values, dtype=np.float64).reshape(len(key), -1)
    block = np.concatenate([np.asarray(key, dtype=np.float64)[:, None], values], axis=1)
    got, _ = comm.gatherv(np.ascontiguousarray(block).ravel(), root=root)
    if got is None:
        return None
    got = got.reshape(-1, block.shape[1])
    return got[np.argsort(got[:, 0], kind="stable"), 1:]


def serial_tet_values(part, per_tet, root: int = 0):
    """A per-tetrahedron array of the local tetrahedra (``per_tet`` (K,) over part.tets) as the
    serial (M,) array in the serial tetrahedron order, on ``root`` (a checkpoint): every rank
    sends its own buckets' rows keyed by their bucket's id (the serial order sorts the buckets
    by id, a bucket's rows in order).  Collective; None on the other ranks."""
    got = _sorted_by_key(part.comm, part.bucket_ids, np.asarray(per_tet)[part.own_at], root)
    return None if got is None else got[:, 0]


def serial_edge_values(part, root: int = 0):
    """The per-edge values kept by :meth:`HaloPart.gather_edges` as the serial (E,) edge array
    on ``root``: the serial edges are sorted by their lower end's index, and all the edges of
    a particle come from its owner, in order.  Collective; None on the other ranks (and
    everywhere without kept values)."""
    kept = getattr(part, "edge_values", None)
    if kept is None:
        return None
    pi, values = kept
    first = part.own[pi]
    got = _sorted_by_key(part.comm, part.halo.gidx[pi[first]], np.asarray(values)[first], root)
    return None if got is None else got[:, 0]


def serial_rows(part) -> np.ndarray:
    """The row of every local tetrahedron (part.tets) in the serial tessellation (a restart
    takes the checkpoint's per-tetrahedron arrays at them).  Every bucket's first row from one
    all-gather of the buckets' ids and counts; the owners send the rows of their buckets that
    went to other ranks (the same routing as :func:`local_tessellation`).  Collective."""
    comm = part.comm
    ub, cnt = np.unique(part.bucket_ids, return_counts=True)
    allb = comm.allgather((ub, cnt))
    ids = np.concatenate([a for a, _ in allb])
    counts = np.concatenate([c for _, c in allb])
    o = np.argsort(ids, kind="stable")
    start = np.empty(ids.size, dtype=np.int64)
    start[o] = np.concatenate([[0], np.cumsum(counts[o])[:-1]])
    first = start[sum(a.size for a, _ in allb[:comm.rank]):][:ub.size]
    # own rows: the first row of their bucket plus their place in it (the rows are in order)
    b_of = np.searchsorted(ub, part.bucket_ids)
    within = np.arange(part.bucket_ids.size) - np.searchsorted(part.bucket_ids,
                                                               part.bucket_ids, side="left")
    own_rows = first[b_of] + within
    out = np.empty(part.n_local_tets, dtype=np.int64)
    out[part.own_at] = own_rows
    got = comm.alltoallv([own_rows[r].astype(np.float64).reshape(-1, 1)
                          for r in part.sent_rows])
    out[part.recv_at] = np.concatenate(got)[:, 0].astype(np.int64)
    return out


def local_tessellation(comm, box, domains, gidx_owned, pos_owned, ids_owned, n_global: int,
                       margin: float = _serial.MARGIN, ghost_factor: float = 1.0) -> HaloPart:
    """Every tetrahedron with a vertex this rank owns, in the serial order, from the halo
    layout only (module docstring): the :class:`HaloPart` of this rank.  Collective."""
    for _ in range(MAX_TRIES):
        ob = own_buckets(comm, box, domains, gidx_owned, pos_owned, ids_owned, n_global,
                         margin, ghost_factor)
        h = ob.halo
        loc = np.searchsorted(h.gidx, ob.tets)            # every vertex is local here
        own_owner = h.owner[loc]                          # (K,4) the owner of every vertex
        rows = [np.nonzero(np.any(own_owner == q, axis=1))[0] if q != comm.rank
                else np.zeros(0, dtype=np.int64) for q in range(comm.size)]
        blocks = []
        for r in rows:
            blocks.append(np.concatenate([ob.tets[r].astype(np.float64),
                                          ob.shifts[r].reshape(r.size, 12).astype(np.float64)],
                                         axis=1))
        got = np.concatenate(comm.alltoallv(blocks))
        g_tets = got[:, :4].astype(np.int64)
        g_shf = got[:, 4:].reshape(-1, 4, 3).astype(np.int8)
        at = np.searchsorted(h.gidx, g_tets)
        at_c = np.minimum(at, h.n_local - 1)
        missing = bool(np.any(h.gidx[at_c] != g_tets))
        if any(comm.allgather(missing)):
            ghost_factor = max(ob.width / ob.margin, ghost_factor) * 1.5
            continue
        ids_loc = ob.ids_local
        tets = np.concatenate([loc, at_c])
        shifts = np.concatenate([ob.shifts, g_shf])
        order = np.argsort(ids_loc[tets[:, 0]], kind="stable")   # buckets by smallest id
        part = HaloPart(h, tets[order], shifts[order], box)
        part.bucket_tets, part.margin = ob.tets, ob.margin      # global rows of own buckets
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        k = loc.shape[0]
        part.own_at = inv[:k]            # where the own buckets' rows are in part.tets
        part.recv_at = inv[k:]           # where the received rows are, in arrival order
        part.sent_rows = rows            # which own rows went to which rank
        part.bucket_ids = ids_loc[loc[:, 0]]     # the bucket (smallest id) of each own row
        return part
    raise TessellationError("the local tetrahedra: the ghost layers stayed too thin "
                            f"after {MAX_TRIES} widenings")
