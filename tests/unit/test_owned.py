"""parallel/owned.py without MPI: P "ranks" as threads of this process, exchanging through a
thread communicator with the methods of parallel.comm.MPIComm, each evaluating the DTFE
scheme for its own particles (DTFEScheme._evaluate_owned) on the serial tessellation.  Every
derivative array, the time step, the flip-remap reference volumes and the regularised
positions are bitwise those of the serial scheme, for P = 2, 3 and the viscosity models and
options with owned work (and a model without: "tess", on the full arrays).  In SPH mode the
owned neighbour search (geometry/neighbours.owned_neighbours: h, the pairs with an owned
particle, the pair count) is bitwise the serial search on every path (grid, tree, periodic
images, a fall-back that only some ranks' particles need), and so is the evaluation after it.
The MPI runs themselves are tests/mpi (mpiexec)."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from dtfehydro.config import config_from_dict
from dtfehydro.driver.bench import make_state
from dtfehydro.geometry.tessellation import delaunay_edges
from dtfehydro.geometry.volumes import tet_volumes
from dtfehydro.hydro.base import make_scheme
from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel.owned import Ownership, OwnedStarGeometry


class _Shared:
    def __init__(self, size):
        self.slots = [None] * size
        self.barrier = threading.Barrier(size, timeout=120)


class ThreadComm:
    """The collectives of parallel.comm.MPIComm between threads (one per rank)."""

    is_mpi = True

    def __init__(self, rank, size, shared):
        self.rank, self.size, self.sh = rank, size, shared
        self.bytes_sent = 0

    def _all(self, obj):
        self.sh.slots[self.rank] = obj
        self.sh.barrier.wait()
        out = list(self.sh.slots)
        self.sh.barrier.wait()
        return out

    def allgather(self, obj):
        return self._all(obj)

    def allreduce_min(self, x):
        return min(self._all(x))

    def bcast(self, obj, root=0):
        return self._all(obj)[root]

    def allreduce_sum(self, x):
        return sum(self._all(x))

    def allreduce_array(self, arr, op):
        parts = self._all(np.asarray(arr, dtype=np.float64))
        out = parts[-1].copy()
        for p in parts[-2::-1]:      # reverse rank order (MPI picks its own: the sums are exact)
            out = np.maximum(out, p) if op == "max" else out + p
        return out

    def alltoallv(self, blocks):
        sent = self._all([np.array(b, dtype=np.float64) for b in blocks])
        self.bytes_sent += 8 * sum(b.size for q, b in enumerate(blocks) if q != self.rank)
        return [sent[q][self.rank] for q in range(self.size)]

    def allgatherv(self, arr):
        parts = self._all(np.ascontiguousarray(arr))
        self.bytes_sent += arr.nbytes * (self.size - 1)
        return np.concatenate(parts), [p.shape[0] for p in parts]

    def gatherv(self, arr, root=0):
        parts = self._all(np.ascontiguousarray(arr))
        if self.rank != root:
            self.bytes_sent += arr.nbytes
            return None, None
        return np.concatenate(parts), [p.shape[0] for p in parts]


def _on_ranks(nranks, work):
    """work(comm) on ``nranks`` thread ranks; their results in rank order (a rank's exception
    is raised here)."""
    shared = _Shared(nranks)
    results, errors = [None] * nranks, []

    def rank(r):
        try:
            results[r] = work(ThreadComm(r, nranks, shared))
        except Exception as exc:            # noqa: BLE001 (reported below)
            errors.append(exc)
            shared.barrier.abort()

    threads = [threading.Thread(target=rank, args=(r,)) for r in range(nranks)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def _cfg(overrides):
    return config_from_dict({"run": {"t_end": 1.0, "name": "t"}, "problem": {"type": "noise"}},
                            source="<test>", overrides=list(overrides))


def _step(scheme, st, evaluate, dt):
    """The first evaluation, its time step, a kick and drift with the scheme's after_drift,
    and the second evaluation (with the flip remap), as driver/integrator.kdk_step does."""
    d0 = evaluate(scheme, st, st.vel, None, 0)
    c0 = scheme.courant(st, d0, 0.3)
    h = 0.5 * dt
    if not scheme.kick(st, d0, h):         # the consistent mass kicks w, v = K w
        st.vel += h * d0.acc
    st.u += h * d0.dudt
    st.pos += dt * st.vel
    carry = scheme.after_drift(st, d0, dt)
    st.wrap()
    pos_after = st.pos.copy()
    vpred = st.vel + h * d0.acc
    d1 = evaluate(scheme, st, vpred, carry, 1)
    c1 = scheme.courant(st, d1, 0.3)
    if not scheme.kick(st, d1, h):
        st.vel += h * d1.acc
    return d0, c0, carry, pos_after, d1, c1, st


def _arrays(d):
    out = {k: getattr(d, k) for k in ("rho", "P", "cs", "spacing", "acc", "dudt", "div", "q")}
    out.update({f"mesh.{k}": getattr(d.mesh, k) for k in ("vstar", "nstar", "dvstar", "div",
                                                          "dvdt_tet", "vol", "grad")})
    return out


VARIANTS = {
    "default": [],                     # edge_limited, mass remap, the Hamiltonian consistent mass
    "edge-pressure-regularise-conduction": ["viscosity.model=edge", "hydro.flip_remap=pressure",
                                            "hydro.regularise=0.5", "hydro.conduction=0.1"],
    "tess-mass-regularise": ["viscosity.model=tess", "hydro.regularise=0.5"],
    "edge_limited-csw-none": ["viscosity.limiter=csw", "hydro.flip_remap=none"],
    # remap_mach 0.01: most clusters count as supersonic, so the switch's star velocity
    # gradients (exchanged between the ranks) and its shock test decide
    "mass-mach-low-no-balsara": ["hydro.remap_mach=0.01", "viscosity.limiter_balsara=false"],
    "lumped": ["hydro.consistent_mass=0"],
    "cmass-volume": ["hydro.consistent_mass_weights=volume"],
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("nranks", [2, 3])
def test_owned_evaluation_is_bitwise_serial(variant, nranks):
    cfg = _cfg(VARIANTS[variant])
    state = make_state(3000, seed=2)
    dt = 0.02                              # large: the drift flips the tessellation
    ser = make_scheme(cfg)
    tess = []

    def serial_eval(sch, st, vel, carry, k):
        d = sch.evaluate(st, vel=vel, carry=carry)
        tess.append(d.tess)
        return d

    ref = _step(ser, state.copy(), serial_eval, dt)
    assert ref[4].n_remapped > 0 or cfg.hydro.flip_remap == "none"
    if cfg.hydro.consistent_mass > 0 and cfg.hydro.consistent_mass_weights == "count" \
            and cfg.hydro.flip_remap != "none":
        # the consistent mass restored clusters: their sums were split between the ranks
        assert ser.cm_stats.clusters > 0, variant

    def work(comm):
        def owned_eval(sch, st, vel, carry, k):
            return sch._evaluate_owned(st, vel, carry, tess[k], comm)
        return _step(make_scheme(cfg), state.copy(), owned_eval, dt)

    from dtfehydro.parallel import owned as po
    po.STATS.reset()
    results = _on_ranks(nranks, work)
    if cfg.viscosity.model in ("edge_limited", "edge"):
        # the second evaluation's local edges came from the first's (seeded), bitwise
        assert po.STATS.edges_seeded == nranks, variant
    for r, got in enumerate(results):
        d0, c0, carry, pos, d1, c1, st = got
        # the state after the step: v (with the consistent mass v = K w, owned and exchanged)
        # and the canonical momentum
        assert np.array_equal(ref[6].vel, st.vel), f"{variant}, rank {r}: velocities"
        for k in ("cm_w",):
            assert (k in ref[6].extra) == (k in st.extra)
            if k in st.extra:
                assert np.array_equal(ref[6].extra[k], st.extra[k]), f"{variant}: {k}"
        assert isinstance(d0.mesh, OwnedStarGeometry)
        for which, a, b in (("first", ref[0], d0), ("second", ref[4], d1)):
            ra, ga = _arrays(a), _arrays(b)
            for k in ra:
                assert np.array_equal(ra[k], ga[k], equal_nan=True), \
                    f"{variant}, rank {r} of {nranks}: {which} evaluation, {k}"
            assert a.n_remapped == b.n_remapped
            if a.q_edge is None:
                assert b.q_edge is None
            elif r == 0:                      # the checkpoint's edge array: on rank 0
                assert np.array_equal(a.q_edge, b.q_edge), f"{variant}: q_edge"
            else:
                assert b.q_edge is None
        assert c0 == ref[1] and c1 == ref[5], f"{variant}, rank {r}: time step"
        if ref[2].vstar_old is not None:
            assert np.array_equal(ref[2].vstar_old, carry.vstar_old)
        assert np.array_equal(ref[3], pos), "regularised positions"


def test_ownership_partitions_and_local_edges():
    """Every particle is owned once, every tetrahedron is local to a rank, the local
    tetrahedra of a rank hold the whole star of each of its particles, and the edges with an
    owned end are the serial edges of those particles, in the serial order."""
    state = make_state(2000, seed=1)
    sch = make_scheme(_cfg([]))
    tess = sch.tessellate(state)
    ed = delaunay_edges(tess)
    vol, _ = tet_volumes(tess, state.pos)
    for p in (2, 3, 5):
        dom = dec.rcb(state.pos, state.box, p)
        owner = dec.owners(state.pos, dom, state.box)
        parts = [Ownership(tess, owner, r, p) for r in range(p)]
        for pt in parts:                  # the local rows' kernel against its NumPy twin
            assert np.array_equal(pt.lt, np.nonzero(np.any(pt.own[tess.tets], axis=1))[0])
        assert sum(pt.idx.size for pt in parts) == state.n
        assert np.all(np.any(np.stack([np.isin(np.arange(tess.n_tets), pt.lt)
                                       for pt in parts]), axis=0))
        nstar = np.bincount(tess.tets.ravel(), minlength=state.n)
        for pt in parts:
            local = np.bincount(pt.tets.ravel(), minlength=state.n)
            assert np.array_equal(local[pt.idx], nstar[pt.idx])
            pi, pj, sh, svol = pt.edges(vol[pt.lt])
            want = pt.own[ed.pi] | pt.own[ed.pj]
            assert np.array_equal(pi, ed.pi[want]) and np.array_equal(pj, ed.pj[want])
            assert np.array_equal(sh, ed.shift[want])
        # the per-edge array in the serial order from the ranks' blocks
        vals = np.arange(ed.pi.size, dtype=np.float64) * 1.5
        qb, cb = [], []
        for pt in parts:
            pi, pj, sh, _ = pt.edges(np.zeros(pt.n_local_tets))
            want = pt.own[ed.pi] | pt.own[ed.pj]
            a, b = pt.edge_order_block(pi, vals[want])
            qb.append(a)
            cb.append(b)
        assert np.array_equal(parts[0].assemble_edges(np.concatenate(qb), np.concatenate(cb)),
                              vals)


SPH_VARIANTS = {"sph": ["hydro.method=sph", "viscosity.model=sph"],
                "sph-tess": ["hydro.method=sph", "viscosity.model=tess"],
                "sph-nobalsara": ["hydro.method=sph", "viscosity.model=sph",
                                  "viscosity.balsara=false"]}


@pytest.mark.parametrize("search", ["owned", "replicated"])
@pytest.mark.parametrize("variant", sorted(SPH_VARIANTS))
@pytest.mark.parametrize("nranks", [2, 3])
def test_owned_sph_evaluation_is_bitwise_serial(variant, nranks, search, monkeypatch):
    """SPH mode: the owned neighbour search (or, DTFEHYDRO_OWNED_SEARCH=0, the serial search
    on every rank), then the density, velocity derivatives and forces over the pairs with an
    owned particle (SPHScheme._owned_pairs), exchanged, are bitwise the serial evaluation."""
    from dtfehydro.hydro.sph import scheme as sph_scheme
    from dtfehydro.parallel import owned as po
    from dtfehydro.parallel.comm import SerialComm
    cfg = _cfg(SPH_VARIANTS[variant])
    state = make_state(3000, seed=3)
    ref = make_scheme(cfg).evaluate(state.copy())
    local = threading.local()
    monkeypatch.setattr(sph_scheme, "world", lambda: getattr(local, "comm", SerialComm()))
    monkeypatch.setattr(po, "OWNED_SEARCH", search == "owned")

    def work(comm):
        local.comm = comm
        return make_scheme(cfg).evaluate(state.copy())

    keys = ("rho", "P", "cs", "spacing", "acc", "dudt", "div", "h", "vsig", "div_sph", "curl",
            "fbal")
    for r, got in enumerate(_on_ranks(nranks, work)):
        for k in keys:
            assert np.array_equal(getattr(ref, k), getattr(got, k)), f"{variant}, rank {r}: {k}"
        assert got.n_pairs == ref.n_pairs


def _mixed_set():
    """A dense clump and a few particles far from it: the minimum-image search serves the
    clump, not the far particles (their 2h exceeds half the box), so it fails on the ranks
    that own them only, and every rank must give it up."""
    rng = np.random.default_rng(7)
    pos = np.concatenate([0.25 + 0.03 * rng.normal(size=(1500, 3)),
                          0.75 + 0.1 * (rng.random((20, 3)) - 0.5)])
    return np.mod(pos, 1.0), np.ones(3), 40


def _coincident_set(k):
    """k + 2 particles at one point: the k + 1 nearest others of each lie at distance 0, the
    serial search runs the reference (k = 40: h = 0 there; k = 20: its error)."""
    pos = np.random.default_rng(1).random((1000, 3))
    pos[1:42] = pos[0]
    return pos, np.ones(3), k


NEIGHBOUR_SETS = ["random cube", "random box k=8", "perturbed bcc", "thin tube", "bcc ties",
                  "clumps", "duplicates", "mixed", "slab", "coincident"]


@pytest.mark.parametrize("name", NEIGHBOUR_SETS)
@pytest.mark.parametrize("nranks", [2, 3])
def test_owned_neighbour_search_is_bitwise_serial(name, nranks):
    """geometry/neighbours.owned_neighbours on P thread ranks: every rank's h is the serial h
    (all particles), its pairs are the serial pairs with an owned particle in the serial
    order (pi, pj, dx, r), and the pair count is the serial one; on the grid, tree and
    periodic-image paths, lattice ties, coincident pairs, and a set where the minimum-image
    search fails for one rank's particles only."""
    from dtfehydro.geometry import neighbours as G
    from dtfehydro.parallel.owned import Owners
    from tests.unit.test_sph import _case, _slab
    if name == "mixed":
        pos, box, k = _mixed_set()
    elif name == "coincident":
        pos, box, k = _coincident_set(40)
    elif name == "slab":                    # periodic images with several shifts per axis
        pos, box = _slab((12, 12, 2))
        k = 40
    else:
        pos, box, k = _case(name)
    ref = G.neighbours(pos, box, k)
    owner = dec.owners(pos, dec.rcb(pos, box, nranks), box)
    if name == "mixed":
        fails = [G._fast_edges(pos, G._box3(box), k, rows=np.nonzero(owner == r)[0]) is None
                 for r in range(nranks)]
        assert any(fails) and not all(fails)

    def work(comm):
        part = Owners(owner, comm.rank, comm.size, comm)
        return part, G.owned_neighbours(pos, box, k, part)

    for r, (part, (nb, n_pairs)) in enumerate(_on_ranks(nranks, work)):
        assert np.array_equal(nb.h, ref.h), f"{name}, rank {r}: h"
        sel = part.own[ref.pi] | part.own[ref.pj]
        assert 0 < np.count_nonzero(sel) < ref.pi.size
        for f in ("pi", "pj", "dx", "r"):
            a, b = getattr(ref, f)[sel], getattr(nb, f)
            assert a.dtype == b.dtype and np.array_equal(a, b), f"{name}, rank {r}: {f}"
        assert n_pairs == ref.pi.size


def test_owned_neighbour_search_error_on_every_rank():
    """Where the serial search fails (more than k + 1 particles at one point), every rank
    raises its error (none is left waiting in a collective)."""
    from dtfehydro.geometry import neighbours as G
    from dtfehydro.parallel.owned import Owners
    pos, box, k = _coincident_set(20)
    with pytest.raises(ValueError, match="coincide"):
        G.neighbours(pos, box, k)
    owner = dec.owners(pos, dec.rcb(pos, box, 3), box)
    errors = []

    def work(comm):
        try:
            G.owned_neighbours(pos, box, k, Owners(owner, comm.rank, comm.size, comm))
        except ValueError as exc:
            errors.append(str(exc))
    _on_ranks(3, work)
    assert len(errors) == 3 and all("coincide" in e for e in errors)


def test_seeded_local_edges_equal_the_edges_from_scratch():
    """Ownership.edges seeded by the last evaluation's edges (moved particles, wraps across
    the box, a new decomposition so that particles change owner; a seed from another rank,
    which mostly falls back) equals unique_edges over the local tetrahedra, bitwise, and the
    tet_edge map too."""
    from dtfehydro.parallel import owned as po
    state = make_state(3000, seed=4)
    sch = make_scheme(_cfg([]))
    t0 = sch.tessellate(state)
    rng = np.random.default_rng(1)
    st2 = state.copy()
    st2.pos += 0.03 * 3000 ** (-1 / 3) * rng.normal(size=st2.pos.shape)
    st2.pos[:40, 0] += 0.999                         # some cross the box
    st2.wrap()
    t1 = sch.tessellate(st2)
    assert not np.array_equal(t0.tets, t1.tets)
    for p, cut2 in ((2, False), (3, True)):
        d0 = dec.rcb(state.pos, state.box, p)
        d1 = dec.rcb((st2.pos + 0.02) % 1.0, st2.box, p) if cut2 else d0
        o0 = dec.owners(state.pos, d0, state.box)
        o1 = dec.owners(st2.pos, d1, st2.box)
        for r in range(p):
            for seed_rank in (r, (r + 1) % p):
                prev = Ownership(t0, o0, seed_rank, p)
                prev.edges(np.zeros(prev.n_local_tets))
                got = Ownership(t1, o1, r, p)
                got.previous = prev
                n0 = po.STATS.edges_seeded
                vol = np.linspace(1.0, 2.0, t1.n_tets) ** 2     # svol checks tet_edge
                e_seed = got.edges(vol[got.lt])
                if seed_rank == r:        # another rank's seed has too few of our edges
                    assert po.STATS.edges_seeded == n0 + 1
                ref = Ownership(t1, o1, r, p)
                e_ref = ref.edges(vol[ref.lt])
                for a, b in zip(e_seed, e_ref):
                    assert np.array_equal(a, b), (p, r, seed_rank)
                assert all(np.array_equal(a, b) for a, b in zip(got._all_edges,
                                                                  ref._all_edges))


def test_owned_evaluations_keep_one_previous_ownership():
    """The scheme links each owned evaluation's Ownership to the last one (for its edges and
    old energies) and no further back, whatever the viscosity (tess viscosity computes no
    edges, so nothing consumes the link)."""
    cfg = _cfg(["viscosity.model=tess"])
    state = make_state(1500, seed=3)
    ser = make_scheme(cfg)
    tess = [ser.tessellate(state)]

    def work(comm):
        sch = make_scheme(cfg)
        for _ in range(3):
            sch._evaluate_owned(state.copy(), state.vel, None, tess[0], comm)
        last = sch._last_part
        return last.previous is not None and last.previous.previous is None
    assert all(_on_ranks(2, work))
