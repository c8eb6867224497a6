"""The halo form's layout (parallel/halo.py) on 2-4 thread ranks: the local particles are the
owned ones and every particle with a periodic copy within the width of the domain, in
ascending global index; the halo exchange and the migration copy rows bitwise; and a
per-particle sum over neighbours computed on the local arrays is bitwise the serial one for
the owned particles (the layout's promise: local index order = global index order)."""
import numpy as np
import pytest

from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel.halo import Halo, ghost_targets, migrate
from tests.unit.test_owned import _on_ranks

BOX = np.array([1.0, 1.0, 0.5])


def _points(kind, n=4000, seed=1):
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.random((n, 3)) * BOX
    # clumps (a two-phase medium's cold clouds) and a uniform background
    c = rng.random((6, 3)) * BOX
    k = rng.integers(0, 6, n)
    pos = c[k] + 0.03 * rng.normal(size=(n, 3))
    nb = n // 4
    pos[:nb] = rng.random((nb, 3)) * BOX
    return np.mod(pos, BOX)


def _periodic_near(pos, dom, width):
    """Brute force: |x - the box of dom| <= width along every axis for some periodic copy."""
    ok = np.ones(pos.shape[0], dtype=bool)
    for a in range(3):
        lo, hi = dom[0, a] - width, dom[1, a] + width
        ok &= np.any([(pos[:, a] + s * BOX[a] >= lo) & (pos[:, a] + s * BOX[a] <= hi)
                      for s in (-1, 0, 1)], axis=0)
    return ok


def _neighbour_sum(pos, mass, radius):
    """sum_j m_j (1 - r_ij / R)^2 over the j within R (minimum image), in index order, and
    the count: a stand-in for the schemes' pair sums."""
    n = pos.shape[0]
    out = np.zeros(n)
    cnt = np.zeros(n, dtype=np.int64)
    for i in range(n):
        dx = pos - pos[i]
        dx -= BOX * np.round(dx / BOX)
        r = np.sqrt(np.einsum("ij,ij->i", dx, dx))
        sel = np.nonzero((r < radius) & (np.arange(n) != i))[0]
        for j in sel:                      # index order, one addition at a time
            out[i] += mass[j] * (1.0 - r[j] / radius) ** 2
        cnt[i] = sel.size
    return out, cnt


@pytest.mark.parametrize("kind", ["uniform", "clumpy"])
@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_layout_refresh_and_migration(kind, nranks):
    pos = _points(kind)
    n = pos.shape[0]
    rng = np.random.default_rng(nranks)
    vel = rng.normal(size=(n, 3))
    ids = rng.permutation(n).astype(np.int64)
    domains = dec.rcb(pos, BOX, nranks)
    owner = dec.owners(pos, domains, BOX)
    width = 0.08
    pos2 = np.mod(pos + 0.05 * rng.normal(size=(n, 3)), BOX)    # after a drift
    owner2 = dec.owners(pos2, domains, BOX)

    def work(comm):
        mine = np.nonzero(owner == comm.rank)[0]
        h = Halo(comm, BOX, domains, width, mine, pos[mine])
        # the local particles: owned + every particle near the domain, ascending
        want = np.nonzero((owner == comm.rank) | _periodic_near(pos, domains[comm.rank], width))[0]
        assert np.array_equal(h.gidx, want)
        assert np.array_equal(h.pos, pos[want])
        assert np.array_equal(h.gidx[h.own], mine) and np.array_equal(h.gidx[h.owned_at], mine)
        # the halo exchange of rows of several types
        v_loc, id_loc = h.local(vel[mine], ids[mine])
        assert np.array_equal(v_loc, vel[want]) and np.array_equal(id_loc, ids[want])
        assert id_loc.dtype == np.int64
        v_loc[h.own] *= 2.0                          # the owners change their rows
        h.refresh(v_loc)
        assert np.array_equal(v_loc, 2.0 * vel[want])
        # the migration after the drift: each rank's owned rows afterwards
        g, (p_new, v_new, i_new) = migrate(comm, mine, [pos2[mine], vel[mine], ids[mine]],
                                           owner2[mine])
        now = np.nonzero(owner2 == comm.rank)[0]
        assert np.array_equal(g, now)
        assert np.array_equal(p_new, pos2[now]) and np.array_equal(v_new, vel[now])
        assert np.array_equal(i_new, ids[now])
        return h.n_owned, h.n_local - h.n_owned, h.bytes_sent

    res = _on_ranks(nranks, work)
    assert sum(r[0] for r in res) == n
    # only the ghosts' rows travelled: far less than every owned row to every rank
    ghosts = sum(r[1] for r in res)
    assert ghosts < (nranks - 1) * n


@pytest.mark.parametrize("nranks", [2, 3])
def test_pair_sums_on_the_local_arrays_are_the_serial_ones(nranks):
    pos = _points("clumpy", n=1500, seed=5)
    n = pos.shape[0]
    mass = 1.0 + np.random.default_rng(2).random(n)
    radius = 0.07
    ref, cnt = _neighbour_sum(pos, mass, radius)
    assert cnt.mean() > 10
    domains = dec.rcb(pos, BOX, nranks)
    owner = dec.owners(pos, domains, BOX)

    def work(comm):
        mine = np.nonzero(owner == comm.rank)[0]
        h = Halo(comm, BOX, domains, radius, mine, pos[mine])
        m_loc, = h.local(mass[mine])
        got, c = _neighbour_sum(h.pos, m_loc, radius)
        assert np.array_equal(got[h.owned_at], ref[mine])
        assert np.array_equal(c[h.owned_at], cnt[mine])
        return h.ghost_fraction

    fr = _on_ranks(nranks, work)
    assert all(0 < f < nranks for f in fr)


def test_ghost_targets_wrap_and_skip():
    dom = np.array([[[0.0, 0.0, 0.0], [0.5, 1.0, 0.5]], [[0.5, 0.0, 0.0], [1.0, 1.0, 0.5]]])
    pos = np.array([[0.99, 0.5, 0.25], [0.51, 0.5, 0.25], [0.75, 0.5, 0.25]])
    t = ghost_targets(pos, dom, BOX, 0.05, skip=1)
    assert t[1].size == 0
    assert np.array_equal(t[0], [0, 1])        # 0.99 wraps to -0.01; 0.51 is 0.01 past 0.5
    with pytest.raises(ValueError, match="ascending"):
        from tests.unit.test_owned import ThreadComm, _Shared
        Halo(ThreadComm(0, 1, _Shared(1)), BOX, dom[:1], 0.1, np.array([2, 1]), pos[:2])


@pytest.mark.parametrize("kind", ["uniform", "clumpy", "thin-ghosts", "lattice"])
@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_own_buckets_from_the_halo_are_the_serial_tessellation(kind, nranks):
    """Every rank's buckets built from its owned particles and the halo's ghosts only
    (parallel/halo_tess.own_buckets) are the serial tessellation's rows of those buckets in
    the serial order, bitwise (ids permuted; a perturbed lattice with near-ties; clumps; a
    ghost layer started at 0.3 of the margin, which inconclusive circumspheres make grow)."""
    from dtfehydro.geometry.tessellation import periodic_delaunay
    from dtfehydro.parallel.halo_tess import own_buckets
    if kind == "lattice":
        g = (np.arange(12) + 0.5) / 12
        pos = np.stack(np.meshgrid(g, g, g[:6], indexing="ij"), -1).reshape(-1, 3)
        pos = np.mod(pos + 1e-9 * np.random.default_rng(3).normal(size=pos.shape), BOX)
    else:
        pos = _points("clumpy" if kind == "thin-ghosts" else kind, n=3000, seed=7)
    n = pos.shape[0]
    ids = np.random.default_rng(nranks).permutation(n).astype(np.int64) + 5
    tess = periodic_delaunay(pos, BOX, ids=ids, backend="numba", threads=1)
    domains = dec.rcb(pos, BOX, nranks)
    owner = dec.owners(pos, domains, BOX)
    bucket_owner = owner[tess.tets[:, 0]]            # vertex 0: the smallest id

    def work(comm):
        mine = np.nonzero(owner == comm.rank)[0]
        ob = own_buckets(comm, BOX, domains, mine, pos[mine], ids[mine], n,
                         ghost_factor=0.3 if kind == "thin-ghosts" else 1.0)
        sel = bucket_owner == comm.rank
        assert np.array_equal(ob.tets, tess.tets[sel]), f"rank {comm.rank}: rows"
        assert np.array_equal(ob.shifts, tess.shifts[sel]), f"rank {comm.rank}: shifts"
        assert ob.margin == tess.margin and ob.retries == tess.retries
        return ob.tets.shape[0], ob.width / ob.margin

    res = _on_ranks(nranks, work)
    assert sum(r[0] for r in res) == tess.n_tets
    if kind == "thin-ghosts":
        assert max(r[1] for r in res) > 0.3 * 1.4     # a ghost layer had to grow


@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_dtfe_forces_from_the_halo_alone_are_the_serial_ones(nranks):
    """The DTFE equations of motion in the halo form: from its owned particles and the
    halo's ghosts only, every rank builds its local tetrahedra (halo_tess.local_tessellation)
    and runs the owned kernels on local arrays (parallel/owned.owned_star_geometry;
    halo_run.dtfe_core, the pressure force and du/dt): the star volumes, counts, densities,
    pressures, accelerations and du/dt of its owned particles are the serial scheme's
    (lumped mass, no viscosity, no flip remap), bitwise."""
    from dtfehydro.driver.bench import make_state
    from dtfehydro.hydro.base import make_scheme
    from dtfehydro.parallel.halo_run import dtfe_core
    from dtfehydro.parallel.halo_tess import local_tessellation
    from dtfehydro.parallel.owned import owned_star_geometry
    from tests.unit.test_owned import _cfg
    cfg = _cfg(["viscosity.model=none", "hydro.flip_remap=none", "hydro.consistent_mass=0"])
    st = make_state(3000, seed=4)
    rng = np.random.default_rng(5)
    st.u = st.u * (1.0 + 0.5 * rng.random(st.n))
    st.vel = 0.3 * rng.normal(size=(st.n, 3))
    st.ids = rng.permutation(st.n).astype(np.int64)
    scheme = make_scheme(cfg)
    ref = scheme.evaluate(st.copy())
    gamma = scheme.gamma
    domains = dec.rcb(st.pos, st.box, nranks)
    owner = dec.owners(st.pos, domains, st.box)

    def work(comm):
        mine = np.nonzero(owner == comm.rank)[0]
        part = local_tessellation(comm, st.box, domains, mine, st.pos[mine], st.ids[mine], st.n)
        h = part.halo
        # only the tetrahedra with an owned vertex, each once
        assert np.all(np.any(h.own[part.tets], axis=1))
        want = np.any(owner[ref.tess.tets] == comm.rank, axis=1)
        assert part.n_local_tets == int(want.sum())
        assert np.array_equal(h.gidx[part.tets], ref.tess.tets[want])
        pos, vel, mass, u = h.local(st.pos[mine], st.vel[mine], st.mass[mine], st.u[mine])
        assert np.array_equal(pos, h.pos)
        mesh = owned_star_geometry(part, None, pos, vel)
        rho, P, _, _, acc, dudt = dtfe_core(part, mesh, mass, u, gamma)
        # the local tetrahedra's rows in the serial tessellation, and a per-tetrahedron
        # array put back in the serial order on rank 0 (a checkpoint's)
        from dtfehydro.parallel.halo_tess import serial_rows, serial_tet_values
        rows = serial_rows(part)
        assert np.array_equal(h.gidx[part.tets], ref.tess.tets[rows])
        assert np.array_equal(part.shifts, ref.tess.shifts[rows])
        full = serial_tet_values(part, mesh.dvdt_local)
        if comm.rank == 0:
            assert np.array_equal(full, ref.mesh.dvdt_tet)
        else:
            assert full is None
        o = h.owned_at
        for name, got, want_ in (("vstar", mesh.vstar, ref.mesh.vstar),
                                 ("nstar", mesh.nstar, ref.mesh.nstar),
                                 ("rho", rho, ref.rho), ("P", P, ref.P),
                                 ("acc", acc, ref.acc), ("dudt", dudt, ref.dudt)):
            assert np.array_equal(got[o], want_[mine]), f"rank {comm.rank}: {name}"
        return h.ghost_fraction

    fr = _on_ranks(nranks, work)
    assert all(f > 0 for f in fr)


@pytest.mark.parametrize("visc", ["none", "edge_limited", "rebalanced", "defaults",
                                  "conduction"])
@pytest.mark.parametrize("nranks", [2, 3])
def test_halo_run_is_the_serial_run(nranks, visc):
    """A DTFE run in the halo form (parallel/halo_run.HaloRun: owned rows only, migrated every
    step, each rank's tetrahedra rebuilt from its particles and the ghosts): 6 steps of a
    perturbed lattice with a velocity field that moves particles between domains give the
    serial run's time steps and criteria, and every owned particle's position, velocity and
    u, and the conserved sums, bitwise.  ``defaults``: the code's defaults (the mass flip
    remap with its shock heat, the Hamiltonian consistent mass, the edge_limited
    viscosity); ``conduction``: those with the conduction (``hydro.conduction``)."""
    from dtfehydro.driver.bench import make_state
    from dtfehydro.driver.integrator import kdk_step, timestep
    from dtfehydro.hydro.base import make_scheme
    from dtfehydro.parallel.halo_run import HaloRun
    from tests.unit.test_owned import _cfg
    model = "edge_limited" if visc in ("rebalanced", "defaults", "conduction") else visc
    cfg = _cfg([] if visc == "defaults" else ["hydro.conduction=0.1"] if visc == "conduction"
               else [f"viscosity.model={model}", "hydro.flip_remap=none",
                     "hydro.consistent_mass=0"])
    st = make_state(3000, seed=6)
    rng = np.random.default_rng(7)
    st.u = st.u * (1.0 + rng.random(st.n))
    st.vel = 0.5 * rng.normal(size=(st.n, 3))
    st.vel[:, :2] += (3.0, 1.0)          # a bulk flow: particles cross the domain faces
    st.ids = rng.permutation(st.n).astype(np.int64)
    ic = st.copy()
    scheme = make_scheme(cfg)
    cfl = cfg.run.cfl
    d = scheme.evaluate(st)
    steps = []
    for _ in range(6):
        dt, name = timestep(st, d, scheme, cfl)
        steps.append((dt, name))
        d = kdk_step(st, d, scheme, dt)
    domains = dec.rcb(ic.pos, ic.box, nranks)
    owner0 = dec.owners(ic.pos, domains, ic.box)
    owner_end = dec.owners(st.pos, domains, st.box)
    assert np.count_nonzero(owner0 != owner_end) > 40      # particles changed rank
    if visc in ("defaults", "conduction"):     # the mass remap moved mass
        assert np.ptp(st.mass) > 0 and "cm_w" in st.extra
    if visc != "none":
        assert any(nm == "courant" for _, nm in steps)
        assert scheme.viscosity.courant(st, d.mesh, d.cs, d.spacing) < np.inf

    def work(comm):
        mine = np.nonzero(owner0 == comm.rank)[0]
        hr = HaloRun(comm, cfg, ic.box, domains, ic.n, mine, ic.pos[mine], ic.vel[mine],
                     ic.u[mine], ic.mass[mine], ic.ids[mine], scheme.gamma, scheme.viscosity)
        if visc == "rebalanced":
            # a new parallel RCB cut after every step, with random weights: the particles
            # migrate to domains that have nothing to do with the serial run's
            hr.rebalance_weights = lambda r: 0.5 + np.random.default_rng(
                r.step_count * 10 + comm.rank).random(len(r.gidx))
        got = []
        for _ in range(6):
            dt, name = hr.timestep(cfl)
            got.append((dt, name))
            hr.step(dt)
        assert got == steps, f"rank {comm.rank}: time steps"
        g = hr.gidx
        if visc == "rebalanced":
            # the particles moved to the cuts made after step 5 (the one after step 6 takes
            # effect at the next migration)
            assert hr.rebalances == 6 and not np.array_equal(hr.domains, domains)
        else:
            assert np.array_equal(g, np.nonzero(owner_end == comm.rank)[0])
        for k, a, b in (("pos", hr.pos, st.pos[g]), ("vel", hr.vel, st.vel[g]),
                        ("u", hr.u, st.u[g]), ("mass", hr.mass, st.mass[g]),
                        ("acc", hr.d["acc"], d.acc[g]),
                        ("rho", hr.d["rho"], d.rho[g])):
            assert np.array_equal(a, b), f"rank {comm.rank}: {k}"
        if visc != "none":
            from dtfehydro.parallel.halo_tess import serial_edge_values
            q = serial_edge_values(hr.d["part"])
            if comm.rank == 0:
                assert np.array_equal(q, d.q_edge), "q_edge"
        s = hr.sums()
        assert s["e_kin"] == st.kinetic_energy() and s["e_th"] == st.thermal_energy()
        assert np.array_equal(s["momentum"], st.momentum())
        return g

    owned = _on_ranks(nranks, work)
    assert np.array_equal(np.sort(np.concatenate(owned)), np.arange(st.n))   # a partition


def test_halo_run_names_what_it_does_not_run():
    from dtfehydro.parallel.halo_run import check_supported
    from tests.unit.test_owned import _cfg
    with pytest.raises(NotImplementedError, match="viscosity.model"):
        check_supported(_cfg(["hydro.flip_remap=none", "hydro.consistent_mass=0",
                              "viscosity.model=tess"]))
    check_supported(_cfg(["hydro.flip_remap=none", "hydro.consistent_mass=0"]))
    with pytest.raises(NotImplementedError, match="hydro.consistent_mass_weights"):
        check_supported(_cfg(["hydro.flip_remap=pressure",
                              "hydro.consistent_mass_weights=dual"]))
    with pytest.raises(NotImplementedError, match="viscosity.limiter_switch"):
        check_supported(_cfg(["viscosity.limiter_switch=cd"]))
    check_supported(_cfg([]))              # the defaults: the mass remap, the consistent mass


@pytest.mark.parametrize("flips,cm", [("none", 0), ("deck", 0), ("none", 2), ("deck", 2),
                                      ("mass", 0), ("mass", 2)])
@pytest.mark.parametrize("nranks", [2, 3])
def test_halo_run_with_cooling_is_the_serial_run(nranks, flips, cm):
    """The halo-form run with the ISM deck's cooling and heating (Fi's tables, photoelectric
    heating; problems/ism_small.toml at 1000 particles, lumped mass, the deck's edge_limited
    viscosity), without a flip treatment or with the deck's (the pressure remap and the
    regularisation), a random and a bulk velocity that flip the tessellation and move
    particles between ranks: 5 steps of the serial Simulation against HaloRun with the same
    radiative update on the owned rows: time steps, positions, u, the radiated energy per
    particle and in all, every diagnostics row (the flip count included) and the state
    gathered to rank 0, bitwise.  ``cm`` = 2: the deck's default Hamiltonian consistent mass
    (parallel/halo_cm.py: the start-up solve, the carried Mach factors, the restore's clusters
    across the ranks, v = K w), the canonical momenta too."""
    from dtfehydro.driver.integrator import timestep
    from dtfehydro.driver.simulation import Simulation
    from dtfehydro.parallel.halo_run import HaloRun
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    extra = {"none": ["hydro.flip_remap=none", "hydro.regularise=0"], "deck": [],
             "mass": ["hydro.flip_remap=mass"]}[flips]
    sim = Simulation.from_deck(root / "problems" / "ism_small.toml",
                               ["problem.n=1000", "problem.glass_steps=2",
                                f"hydro.consistent_mass={cm}"] + extra)
    cs = np.sqrt(sim.scheme.gamma * (sim.scheme.gamma - 1.0) * sim.state.u.mean())
    rng = np.random.default_rng(3)
    sim.state.vel = cs * (0.5 * rng.normal(size=(sim.state.n, 3)) + [2.0, 1.0, 0.0])
    vel0 = sim.state.vel.copy()       # the consistent mass's start sets v = K w from it
    sim.initialise()
    ic = sim.state.copy()
    ic.vel = vel0
    cfl, dt_max = sim.cfg.run.cfl, sim.cfg.run.dt_max
    steps, remapped = [], 0
    rows = [sim.diagnostics()]
    for _ in range(5):
        dt, name = timestep(sim.state, sim.deriv, sim.scheme, cfl, dt_max)
        steps.append((dt, name))
        sim.step(dt)
        rows.append(sim.diagnostics(dt, name))
        remapped += sim.deriv.n_remapped
    st = sim.state
    assert sum(r["changed_tets"] for r in rows) > 0
    assert (remapped > 0) == (flips != "none")
    assert np.count_nonzero(st.extra["e_rad"]) == st.n        # every particle radiated
    if cm:
        assert sim.scheme.cm_stats.clusters > 0 and sim.scheme.cm_stats.jump != 0
    domains = dec.rcb(ic.pos, ic.box, nranks)
    owner0 = dec.owners(ic.pos, domains, ic.box)

    def work(comm):
        mine = np.nonzero(owner0 == comm.rank)[0]
        hr = HaloRun(comm, sim.cfg, ic.box, domains, ic.n, mine, ic.pos[mine], ic.vel[mine],
                     ic.u[mine], ic.mass[mine], ic.ids[mine], sim.scheme.gamma,
                     sim.scheme.viscosity, radiate=sim._radiate)
        got, n_rem = [], 0
        s0 = hr.sums()
        e0 = s0["e_kin"] + s0["e_th"] + s0["e_rad"]
        assert e0 == sim.e0
        diag = [hr.diagnostics(e0)]
        for _ in range(5):
            dt, name = hr.timestep(cfl, dt_max)
            got.append((dt, name))
            hr.step(dt)
            diag.append(hr.diagnostics(e0, dt, name))
            n_rem += hr.n_remapped
        assert got == steps, f"rank {comm.rank}"
        # every diagnostics row (the flip count included) is the serial row, but wall_s
        for a, b in zip(rows, diag):
            assert {k: v for k, v in a.items() if k != "wall_s"} == b, (a, b)
        full = hr.gather()
        if comm.rank == 0:
            for k in ("pos", "vel", "u", "mass", "ids"):
                assert np.array_equal(full[k], getattr(st, k)), k
            assert np.array_equal(full["e_rad"], st.extra["e_rad"])
            assert np.array_equal(full["rho"], sim.deriv.rho)
            assert np.array_equal(full["acc"], sim.deriv.acc)
        else:
            assert full is None
        g = hr.gidx
        assert np.array_equal(hr.u, st.u[g]) and np.array_equal(hr.pos, st.pos[g])
        assert np.array_equal(hr.e_rad, st.extra["e_rad"][g])
        assert hr.sums()["e_rad"] == sim.radiated_energy()
        if cm:
            assert np.array_equal(hr.w, st.extra["cm_w"][g])
            assert hr.cm_stats.clusters == sim.scheme.cm_stats.clusters
            if comm.rank == 0:
                assert np.array_equal(full["cm_w"], st.extra["cm_w"])
        return n_rem

    assert sum(_on_ranks(nranks, work)) == remapped


@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_parallel_rcb(nranks):
    """decomposition.rcb_parallel from each rank's rows only: the same domains on every rank,
    a valid bisection tree (decomposition.owners descends it), every rank's weight within 1%
    of the serial cut's balance, whatever rows the ranks hold."""
    pos = _points("clumpy", n=6000, seed=9)
    w = 1.0 + np.random.default_rng(1).random(pos.shape[0])
    held = np.random.default_rng(2).integers(0, nranks, pos.shape[0])   # any split

    def work(comm):
        mine = held == comm.rank
        return dec.rcb_parallel(comm, pos[mine], BOX, nranks, w[mine])

    doms = _on_ranks(nranks, work)
    for d in doms[1:]:
        assert np.array_equal(d, doms[0])
    own = dec.owners(pos, doms[0], BOX)
    assert np.array_equal(own, dec.owners_by_boxes(pos, doms[0], BOX))
    share = np.bincount(own, weights=w, minlength=nranks) / w.sum()
    ref = np.bincount(dec.owners(pos, dec.rcb(pos, BOX, nranks, w), BOX), weights=w,
                      minlength=nranks) / w.sum()
    assert np.allclose(share, ref, atol=0.01)


@pytest.mark.parametrize("nranks", [2, 3])
def test_touched_flags_of_particles_outside_the_halo(nranks):
    """halo_remap._touched_of: a flag per global index from the local arrays where the
    particle is local, else from its owner (the vertices of the last step's rows that left a
    rank's halo): every rank asks for every particle and gets the owners' flags."""
    from dtfehydro.parallel.halo_remap import _touched_of
    pos = _points("uniform", n=2000, seed=4)
    flag = np.random.default_rng(5).random(pos.shape[0]) < 0.3
    domains = dec.rcb(pos, BOX, nranks)
    owner = dec.owners(pos, domains, BOX)

    def work(comm):
        mine = np.nonzero(owner == comm.rank)[0]
        h = Halo(comm, BOX, domains, 0.05, mine, pos[mine])
        t_loc, = h.local(flag[mine])
        q = np.random.default_rng(comm.rank).permutation(pos.shape[0])
        got = _touched_of(comm, h, t_loc, q)
        assert np.array_equal(got, flag[q])
        assert h.n_local < pos.shape[0]           # some asked of their owners
        return True

    assert all(_on_ranks(nranks, work))


@pytest.mark.parametrize("nranks", [2, 3])
def test_halo_run_failure_is_seen_by_every_rank(nranks, monkeypatch):
    """HaloRun.check after a step (the test hook DTFEHYDRO_TEST_POISON=STEP:INDEX sets that
    particle's u to NaN): every rank raises the same HaloFailure, naming the particle by id
    and global index, as driver/forensics.first_bad_particle does serially (so the driver can
    gather the state and write the failure snapshot)."""
    from dtfehydro.driver.bench import make_state
    from dtfehydro.parallel.halo_run import HaloFailure, HaloRun
    from tests.unit.test_owned import _cfg
    cfg = _cfg(["viscosity.model=none", "hydro.flip_remap=none", "hydro.consistent_mass=0"])
    st = make_state(1500, seed=2)
    st.ids = np.random.default_rng(1).permutation(st.n).astype(np.int64)
    domains = dec.rcb(st.pos, st.box, nranks)
    owner = dec.owners(st.pos, domains, st.box)
    monkeypatch.setenv("DTFEHYDRO_TEST_POISON", "2:17")

    def work(comm):
        from dtfehydro.hydro.base import make_scheme
        mine = np.nonzero(owner == comm.rank)[0]
        sch = make_scheme(cfg)
        hr = HaloRun(comm, cfg, st.box, domains, st.n, mine, st.pos[mine], st.vel[mine],
                     st.u[mine], st.mass[mine], st.ids[mine], sch.gamma, sch.viscosity)
        hr.step(hr.timestep(cfg.run.cfl)[0])
        with pytest.raises(HaloFailure) as err:
            hr.step(hr.timestep(cfg.run.cfl)[0])
        return str(err.value)

    msgs = _on_ranks(nranks, work)
    assert len(set(msgs)) == 1
    assert msgs[0] == (f"particle id {int(st.ids[17])} (index 17) has internal energy nan "
                       "(1 bad particles)")


@pytest.mark.parametrize("nranks", [2, 3])
@pytest.mark.parametrize("balsara", [True, False])
def test_sph_halo_run_is_the_serial_run(nranks, balsara, monkeypatch):
    """SPH mode in the halo form (parallel/halo_sph.SPHHaloRun: each rank's neighbour search
    over its owned and ghost particles, the edges towards other ranks' particles sent to their
    owners): problems/ism_small.toml at 1,000 particles in SPH mode with the sph viscosity
    (with and without the Balsara factor), Fi's cooling, a random and a bulk velocity that
    move particles between ranks: 5 steps of the serial Simulation against the halo run:
    time steps, every diagnostics row, the gathered state, h, bitwise.  Without the Balsara
    factor the ghost layer starts at 0.3 of the kernel reach, so that it has to grow."""
    from dtfehydro.driver.integrator import timestep
    from dtfehydro.driver.simulation import Simulation
    from dtfehydro.parallel.halo_sph import SPHHaloRun
    from pathlib import Path
    monkeypatch.setattr(SPHHaloRun, "width0", 2.0 if balsara else 0.3)
    root = Path(__file__).resolve().parents[2]
    sim = Simulation.from_deck(root / "problems" / "ism_small.toml",
                               ["problem.n=1000", "problem.glass_steps=2", "hydro.method=sph",
                                "viscosity.model=sph", f"viscosity.balsara={str(balsara).lower()}"])
    cs = np.sqrt(sim.scheme.gamma * (sim.scheme.gamma - 1.0) * sim.state.u.mean())
    rng = np.random.default_rng(4)
    sim.state.vel = cs * (0.5 * rng.normal(size=(sim.state.n, 3)) + [2.0, 1.0, 0.0])
    sim.initialise()
    ic = sim.state.copy()
    cfl, dt_max = sim.cfg.run.cfl, sim.cfg.run.dt_max
    steps, rows = [], [sim.diagnostics()]
    for _ in range(5):
        dt, name = timestep(sim.state, sim.deriv, sim.scheme, cfl, dt_max)
        steps.append((dt, name))
        sim.step(dt)
        rows.append(sim.diagnostics(dt, name))
    st = sim.state
    domains = dec.rcb(ic.pos, ic.box, nranks)
    owner0 = dec.owners(ic.pos, domains, ic.box)
    assert np.count_nonzero(owner0 != dec.owners(st.pos, domains, st.box)) > 20

    def work(comm):
        mine = np.nonzero(owner0 == comm.rank)[0]
        hr = SPHHaloRun(comm, sim.cfg, ic.box, domains, ic.n, mine, ic.pos[mine],
                        ic.vel[mine], ic.u[mine], ic.mass[mine], ic.ids[mine],
                        sim.scheme.gamma, sim.scheme.viscosity, radiate=sim._radiate)
        s0 = hr.sums()
        e0 = s0["e_kin"] + s0["e_th"] + s0["e_rad"]
        assert e0 == sim.e0
        got, diag = [], [hr.diagnostics(e0)]
        for _ in range(5):
            dt, name = hr.timestep(cfl, dt_max)
            got.append((dt, name))
            hr.step(dt)
            diag.append(hr.diagnostics(e0, dt, name))
        assert got == steps, f"rank {comm.rank}"
        for a, b in zip(rows, diag):
            assert {k: v for k, v in a.items() if k != "wall_s"} == b, (a, b)
        full = hr.gather()
        arrays, scalars = hr.checkpoint_arrays()
        if comm.rank == 0:
            for k in ("pos", "vel", "u", "mass", "ids", "rho", "acc", "dudt", "P", "h"):
                ref = getattr(st, k) if k in ("pos", "vel", "u", "mass", "ids") \
                    else getattr(sim.deriv, k)
                assert np.array_equal(full[k], ref), k
            ser, ser_s = sim.scheme.checkpoint_arrays(sim.deriv)
            for k, a in ser.items():
                assert np.array_equal(arrays[k], a), k
            assert scalars["n_pairs"] == ser_s["n_pairs"]
        return hr.width

    assert all(w > 0 for w in _on_ranks(nranks, work))
