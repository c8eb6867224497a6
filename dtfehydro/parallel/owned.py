"""Step 2 of docs/parallel.md: every rank computes the per-tetrahedron and per-particle work
after the tessellation for the particles it owns, and the owned results are exchanged.

Ownership.  Rank r owns the particles inside its RCB domain (decomposition.owners: the
half-open boxes tile the periodic box, so every particle has exactly one owner) and works on
its *local tetrahedra*: those with at least one owned vertex, kept in the canonical order of
the (gathered, replicated) tessellation.  Every tetrahedron in the star of an owned particle
is local, so any per-particle scatter over tetrahedra (star volumes, dV_i/dt, the DTFE forces,
the star velocity gradients, the viscous heating, the star centroids) evaluated over the local
tetrahedra gives, for an owned particle, the same terms in the same order as the serial loop
over all tetrahedra: bitwise the serial value.  The rows of the other particles (ghosts) are
partial and are replaced by their owners' values in :meth:`Ownership.exchange` (one
Allgatherv of the owned rows, packed).  The Delaunay edges with an owned end are found from
the local tetrahedra alone (every tetrahedron around such an edge is local), in the serial
edge order (kernels/periodic.unique_edges sorts by (pi, pj, shift), whatever the subset), so
the edge viscosity's per-edge and per-particle sums are bitwise the serial ones too.

Minima (the time-step criteria over tetrahedra and edges) are exact whatever the order: each
rank takes its local minimum and one min-reduction gives the serial value.

SPH mode (hydro/sph/scheme.py) uses :class:`Owners` alone: every rank finds the smoothing
lengths of its own particles and the pairs with an owned particle, in the serial pair order
(geometry/neighbours.owned_neighbours: the h exchanged, the neighbour edges that cross to
another rank's particle all-gathered, the search's global decisions reduced over the ranks);
the density, velocity derivatives and forces are scatters over the pairs, so the pairs with
an owned particle, in the serial order, give the owned particles' sums bitwise.

This is the replicated-state form of step 2: every rank still holds the whole state and the
whole tessellation (the Allgatherv of step 1), and the exchange is an all-gather of the owned
rows (every rank receives every particle's values), not a halo exchange of the ghosts'.
"""
from __future__ import annotations

import os
import time

import numpy as np

from dtfehydro.geometry.volumes import tet_volumes
from dtfehydro.kernels.geometry import star_count, star_sum, tet_geometry, tet_rate
from dtfehydro.kernels.periodic import flagged_rows
from dtfehydro.kernels.viscosity import edge_volume_sum
from dtfehydro.parallel import decomposition as dec


# DTFEHYDRO_OWNED=0: the step-1 path (everything after the tessellation on every rank, also
# bitwise the serial run), for measuring one against the other (benchmarks/mpi_scaling.py)
ENABLED = os.environ.get("DTFEHYDRO_OWNED", "1") != "0"
# DTFEHYDRO_OWNED_SEARCH=0: SPH mode's neighbour search on every rank for all particles (the
# pair sums after it still owned), for measuring the owned search against it
OWNED_SEARCH = os.environ.get("DTFEHYDRO_OWNED_SEARCH", "1") != "0"


class Stats:
    """What the owned work of the last evaluations cost on this rank (the bench)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.calls = 0           # Ownership objects made (one per evaluation)
        self.exchanges = 0       # Allgatherv of owned rows
        self.t_setup = 0.0       # owners, local tetrahedra
        self.t_comm = 0.0        # the exchanges and the gathers to rank 0 (with waiting)
        self.bytes_sent = 0      # payload this rank sent to the others
        self.n_owned = 0         # particles this rank owns (last evaluation)
        self.n_particles = 0
        self.n_local_tets = 0    # tetrahedra with an owned vertex
        self.n_tets = 0
        self.n_local_edges = 0   # Delaunay edges with an owned end
        self.n_edges_found = 0   # edges of the local tetrahedra (also ghost-ghost ones)
        self.n_local_pairs = 0   # SPH: pairs with an owned particle
        self.n_pairs = 0
        self.rows_gathered = 0   # rows this rank sent by gather_others (SPH: neighbour edges)
        self.edges_seeded = 0    # local edge lists made from the last evaluation's

    def as_dict(self) -> dict:
        return dict(self.__dict__)


STATS = Stats()


def domains_for(pos, box, size: int) -> np.ndarray:
    """The domains of the current decomposition (parallel/tessellate.py, identical on every
    rank), or an RCB cut of ``pos`` when the tessellation did not make one (qhull backend)."""
    from dtfehydro.parallel import tessellate as pt
    st = pt.decomp()
    if st.domains is not None and st.key is not None and st.key[0] == pos.shape[0] \
            and st.key[2] == size:
        return st.domains
    return dec.rcb(pos, box, size)


_SPH_DOMAINS: dict = {}


class Owners:
    """Which particles this rank owns, and the exchange of owned rows.

    ``owner`` (N,) the rank of every particle; the same on every rank."""

    def __init__(self, owner: np.ndarray, rank: int, size: int, comm=None):
        self.comm, self.rank, self.size = comm, rank, size
        self.n = owner.shape[0]
        self.owner = owner
        self.own = owner == rank
        self.idx = np.nonzero(self.own)[0]
        # the owned rows of all ranks, concatenated in rank order (an Allgatherv's order)
        self.perm = np.argsort(owner, kind="stable")
        self.counts = np.bincount(owner, minlength=size)
        STATS.n_owned, STATS.n_particles = int(self.idx.size), int(self.n)

    @staticmethod
    def owners_of(pos, box, domains) -> np.ndarray:
        owner = dec.owners(pos, domains, box)
        if np.any(owner < 0):
            raise RuntimeError("a particle has no owning domain (a bug: please report it)")
        return owner

    @classmethod
    def of_particles(cls, pos, box, comm) -> "Owners":
        """For a scheme without a tessellation (SPH): the domains of the first RCB cut of this
        particle number and box on this many ranks, kept (any partition gives the serial
        result; this one keeps the pairs local)."""
        key = (pos.shape[0], tuple(np.asarray(box, dtype=np.float64).tolist()), comm.size)
        dom = _SPH_DOMAINS.get(key)
        if dom is None:
            dom = _SPH_DOMAINS[key] = dec.rcb(pos, box, comm.size)
        return cls(cls.owners_of(pos, box, dom), comm.rank, comm.size, comm)

    # -- the exchange of owned rows ------------------------------------------------------
    def pack(self, arrays) -> np.ndarray:
        """The owned rows of ``arrays`` (each (N, ...), float or integer) side by side as one
        float64 block (integers < 2^53 are exact in it)."""
        cols = [np.asarray(a).reshape(self.n, -1)[self.idx].astype(np.float64, copy=False)
                for a in arrays]
        return np.ascontiguousarray(np.concatenate(cols, axis=1))

    def unpack(self, arrays, block: np.ndarray) -> list:
        """Full arrays from ``block``, every rank's :meth:`pack` in rank order."""
        out, c = [], 0
        for a in arrays:
            a = np.asarray(a)
            full = np.empty(a.shape, dtype=a.dtype)
            w = full.reshape(self.n, -1)
            k = w.shape[1]
            w[self.perm] = block[:, c:c + k].astype(a.dtype, copy=False)
            c += k
            out.append(full)
        return out

    def gather_others(self, block: np.ndarray) -> np.ndarray:
        """The rows of ``block`` (M, ...) of every other rank, concatenated in rank order (one
        Allgatherv; this rank's own rows left out)."""
        t0 = time.perf_counter()
        sent0 = self.comm.bytes_sent
        got, rows = self.comm.allgatherv(np.ascontiguousarray(block))
        STATS.bytes_sent += self.comm.bytes_sent - sent0
        STATS.t_comm += time.perf_counter() - t0
        STATS.exchanges += 1
        STATS.rows_gathered += int(block.shape[0])
        start = int(sum(rows[:self.rank]))
        return np.concatenate([got[:start], got[start + rows[self.rank]:]])

    # -- reductions (exact in any order) -----------------------------------------------------
    def any(self, flag) -> bool:
        """True on every rank where ``flag`` is true on one."""
        return self.comm.allreduce_min(0.0 if flag else 1.0) == 0.0

    def max(self, x: float) -> float:
        return -self.comm.allreduce_min(-float(x))

    def sum(self, x: int) -> int:
        return int(self.comm.allreduce_sum(int(x)))

    def exchange(self, *arrays) -> list:
        """Every particle's row of ``arrays`` from its owner: each array (N, ...) holds
        correct rows for this rank's particles (the others may be partial); returns new full
        arrays, bitwise those of the serial computation."""
        block = self.pack(arrays)
        t0 = time.perf_counter()
        sent0 = self.comm.bytes_sent
        got, rows = self.comm.allgatherv(block)
        STATS.bytes_sent += self.comm.bytes_sent - sent0
        STATS.t_comm += time.perf_counter() - t0
        STATS.exchanges += 1
        if list(rows) != self.counts.tolist():
            raise RuntimeError("the ranks disagree on the owners of the particles")
        return self.unpack(arrays, got)


class Ownership(Owners):
    """This rank's particles and local tetrahedra for one tessellation (module docstring)."""

    def __init__(self, tess, owner: np.ndarray, rank: int, size: int, comm=None):
        t0 = time.perf_counter()
        super().__init__(owner, rank, size, comm)
        self.tess = tess
        self.box = tess.box
        lt = np.empty(tess.n_tets, dtype=np.int64)
        self.lt = lt[:flagged_rows(tess.tets, self.own, lt)]     # the local tetrahedra
        self.tets = np.ascontiguousarray(tess.tets[self.lt])
        self.shifts = np.ascontiguousarray(tess.shifts[self.lt])
        self._edges = None
        self._all_edges = None    # every edge of the local tetrahedra (the next one's seed)
        self.previous = None      # the last evaluation's Ownership (its edges seed ours)
        STATS.calls += 1
        STATS.n_local_tets, STATS.n_tets = int(self.lt.size), int(tess.n_tets)
        STATS.t_setup += time.perf_counter() - t0

    @classmethod
    def of(cls, tess, pos, comm) -> "Ownership":
        dom = domains_for(pos, tess.box, comm.size)
        return cls(tess, cls.owners_of(pos, tess.box, dom), comm.rank, comm.size, comm)

    @property
    def n_local_tets(self) -> int:
        return int(self.lt.size)

    # -- local geometry ------------------------------------------------------------------
    def tet_volumes(self, pos):
        """(vol, grad) of the local tetrahedra at ``pos`` (kernels/geometry.tet_geometry)."""
        m = self.n_local_tets
        vol, grad = np.empty(m), np.empty((m, 4, 3))
        tet_geometry(pos, self.box, self.tets, self.shifts, vol, grad)
        return vol, grad

    def star_sum(self, per_tet) -> np.ndarray:
        """sum over the local tetrahedra of every star (correct rows: the owned particles)."""
        out = np.empty(self.n)
        star_sum(self.tets, per_tet, out)
        return out

    def edges(self, vol_local):
        """The Delaunay edges with an owned end, in the serial edge order, and their summed
        tetrahedron volumes: (pi, pj, shift, svol), cached for this tessellation."""
        if self._edges is None:
            from dtfehydro.geometry.tessellation import edges_of
            ed = self._edges_from_previous()
            if ed is not None:
                STATS.edges_seeded += 1
            else:
                ed = edges_of(self.tets, self.shifts, self.n)
            pi, pj, sh = ed.pi, ed.pj, ed.shift
            ne = pi.shape[0]
            self._all_edges = (pi, pj, sh)
            svol = np.empty(ne)
            edge_volume_sum(ed.tet_edge, vol_local, svol)
            keep = self.own[pi] | self.own[pj]
            self._edges = (np.ascontiguousarray(pi[keep]), np.ascontiguousarray(pj[keep]),
                           np.ascontiguousarray(sh[keep]), np.ascontiguousarray(svol[keep]))
            STATS.n_local_edges, STATS.n_edges_found = int(np.count_nonzero(keep)), int(ne)
        return self._edges

    def _edges_from_previous(self):
        """The edges of the local tetrahedra from the last evaluation's (its local edges,
        their shifts moved by the particles' wraps between the two tessellations:
        geometry/tessellation._edges_from_previous, the serial repair's seeded edges): the
        same sorted unique list and tet_edge as unique_edges, bitwise, whatever the seed (an
        edge is kept only where a tetrahedron has it; the checks there fall back on a seed
        out of order).  None without a seed or where it does not apply."""
        from types import SimpleNamespace
        from dtfehydro.geometry.tessellation import Edges, _edges_from_previous
        prev, self.previous = self.previous, None
        if prev is None or prev._all_edges is None or prev.n != self.n:
            return None
        p0, p1 = getattr(prev.tess, "pos", None), getattr(self.tess, "pos", None)
        if p0 is None or p1 is None or p0.shape != p1.shape \
                or not np.array_equal(prev.box, self.box):
            return None
        wrap = np.rint((p0 - p1) / self.box).astype(np.int64)
        pi, pj, sh = prev._all_edges
        prev._all_edges = None
        local = SimpleNamespace(n_particles=self.n, n_tets=self.n_local_tets, tets=self.tets,
                                shifts=self.shifts)
        try:
            return _edges_from_previous(local, Edges(pi, pj, sh, None), wrap)
        except ValueError:
            return None

    def edge_order_block(self, pi, values):
        """(values of the edges whose lower end pi this rank owns, their count per owned
        particle): what :meth:`assemble_edges` needs from every rank."""
        first = self.own[pi]
        cnt = np.bincount(pi[first], minlength=self.n)[self.idx]
        return np.ascontiguousarray(values[first]), cnt

    def assemble_edges(self, q_block, cnt_block) -> np.ndarray:
        """The per-edge array in the serial edge order from every rank's
        :meth:`edge_order_block` (concatenated in rank order): the serial edges are sorted by
        their lower end pi first, and all the edges of pi come from pi's owner, in order."""
        c = np.zeros(self.n, dtype=np.int64)
        c[self.perm] = cnt_block
        start = np.concatenate([[0], np.cumsum(c)[:-1]])
        cp = c[self.perm]
        block_start = np.concatenate([[0], np.cumsum(cp)[:-1]])
        dest = np.repeat(start[self.perm] - block_start, cp) + np.arange(int(cp.sum()))
        out = np.empty(dest.size, dtype=q_block.dtype)
        out[dest] = q_block
        return out

    def gather_edges(self, pi, values):
        """The per-edge ``values`` of the local edges (:meth:`edges`) as the serial (E,)
        array, on rank 0 (None on the others): for the checkpoint, which rank 0 writes."""
        qb, cb = self.edge_order_block(pi, values)
        t0 = time.perf_counter()
        sent0 = self.comm.bytes_sent
        q_all, _ = self.comm.gatherv(qb)
        c_all, _ = self.comm.gatherv(cb.astype(np.int64))
        STATS.bytes_sent += self.comm.bytes_sent - sent0
        STATS.t_comm += time.perf_counter() - t0
        return None if q_all is None else self.assemble_edges(q_all, c_all)


class OwnedStarGeometry:
    """geometry/stars.StarGeometry on P ranks: the per-tetrahedron arrays of the local
    tetrahedra (``vol_local``, ``grad_local``, ``dvdt_local``), the per-particle ones full
    (exchanged: bitwise the serial ones).  The full per-tetrahedron arrays ``vol``, ``grad``,
    ``dvdt_tet`` are computed on first use, on the rank that asks (a checkpoint on rank 0, a
    viscosity model without owned work, a failure report): replicated work, the serial
    values."""

    def __init__(self, tess, part: Ownership, vol_local, grad_local, vstar, nstar, dvdt_local,
                 dvstar, pos, vel):
        self.tess, self.part = tess, part
        self.vol_local, self.grad_local, self.dvdt_local = vol_local, grad_local, dvdt_local
        self.vstar, self.nstar, self.dvstar = vstar, nstar, dvstar
        self.div = dvstar / vstar
        self._pos, self._vel = pos, vel
        self._full = None
        self._dvdt = None

    def _geometry(self):
        if self._full is None:
            self._full = tet_volumes(self.tess, self._pos)
        return self._full

    @property
    def vol(self):
        return self._geometry()[0]

    @property
    def grad(self):
        return self._geometry()[1]

    @property
    def dvdt_tet(self):
        if self._dvdt is None:
            d = np.empty(self.tess.n_tets)
            tet_rate(self.tess.tets, self.grad, self._vel, d)
            self._dvdt = d
        return self._dvdt

    @dvdt_tet.setter
    def dvdt_tet(self, value):       # a restart restores the checkpointed rates
        self._dvdt = value
        self.dvdt_local = np.ascontiguousarray(value[self.part.lt])


def owned_star_geometry(part: Ownership, tess, pos, vel, vol_grad_local=None
                        ) -> OwnedStarGeometry:
    """geometry/stars.star_geometry for the owned particles, exchanged: the same arrays,
    bitwise.  ``vol_grad_local``: (vol, grad) of the local tetrahedra already at ``pos``."""
    vol, grad = part.tet_volumes(pos) if vol_grad_local is None else vol_grad_local
    vstar = part.star_sum(vol)
    nstar = np.empty(part.n, dtype=np.int64)
    star_count(part.tets, nstar)
    dvdt = np.empty(part.n_local_tets)
    tet_rate(part.tets, grad, vel, dvdt)
    dvstar = part.star_sum(dvdt)
    vstar, dvstar, nstar = part.exchange(vstar, dvstar, nstar)
    return OwnedStarGeometry(tess, part, vol, grad, vstar, nstar, dvdt, dvstar,
                             np.array(pos, copy=True), np.array(vel, copy=True))
