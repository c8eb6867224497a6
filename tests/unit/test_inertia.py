"""The consistent-mass inertia (hydro/dtfe/inertia.py, ``hydro.consistent_mass``): the element
Laplacian (NumPy reference and numba kernel) against a dense matrix, the inverse mass symmetric positive definite with
momentum exact, the dual faces tiling the box, and the dispersion it removes (the linear
stiffness of a sound wave on the BCC lattice at 12 cells per wavelength)."""
from __future__ import annotations

import numpy as np
import pytest

from dtfehydro.core.state import ParticleState
from dtfehydro.geometry.stars import star_geometry
from dtfehydro.geometry.tessellation import delaunay_edges, periodic_delaunay
from dtfehydro.hydro.dtfe import inertia as I
from dtfehydro.kernels.geometry import tet_laplacian
from tests.helpers import scheme


def _mesh(n=300, seed=3):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3))
    tess = periodic_delaunay(pos, 1.0, ids=np.arange(n))
    mesh = star_geometry(tess, pos, np.zeros((n, 3)))
    mass = (1.0 + 0.5 * rng.random(n)) / n
    rho = 4.0 * mass / mesh.vstar
    return rng, pos, tess, mesh, mass, rho


def test_laplacian_matches_the_dense_reference_and_the_edge_form():
    rng, pos, tess, mesh, mass, rho = _mesh()
    n = pos.shape[0]
    c = I.element_weights(tess.tets, mesh.vol, rho)
    dense = np.zeros((n, n))
    for t, ct in zip(tess.tets, c):          # c_T (4 I - 1 1^T) on the tetrahedron's rows
        for i in t:
            dense[i, i] += 4.0 * ct
            for j in t:
                dense[i, j] -= ct
    a = rng.normal(size=(n, 3))
    got = I.laplacian_apply(tess.tets, c, a, n)
    assert np.allclose(got, dense @ a, rtol=1e-12, atol=1e-14 * np.abs(dense @ a).max())
    kern = np.empty_like(a)
    tet_laplacian(tess.tets, c, a, kern)           # the numba kernel against the reference
    assert np.allclose(kern, got, rtol=1e-12, atol=1e-14 * np.abs(got).max())
    assert np.allclose(dense, dense.T) and np.linalg.eigvalsh(dense).min() > -1e-12
    # the same Laplacian over the Delaunay edges, with each edge's sum of c_T
    ed = delaunay_edges(tess)
    ce = np.bincount(ed.tet_edge.ravel(), weights=np.repeat(c, 6), minlength=ed.pi.shape[0])
    assert np.allclose(I.edge_laplacian_apply(ed.pi, ed.pj, ce, a, n), got, rtol=1e-12,
                       atol=1e-13 * np.abs(got).max())


@pytest.mark.parametrize("weights", ["volume", "dual"])
def test_inverse_mass_is_symmetric_positive_definite_and_conserves_momentum(weights):
    rng, pos, tess, mesh, mass, rho = _mesh(seed=5)
    n = pos.shape[0]
    if weights == "dual":
        ed = delaunay_edges(tess)
        area, length = I.dual_face_areas(pos, np.ones(3), tess.tets, tess.shifts, ed.tet_edge,
                                         ed.pi.shape[0])
        c = I.dual_weights(rho, ed.pi, ed.pj, area, length)

        def acc(f):
            return I.explicit_edges(ed.pi, ed.pj, c, mass, f, 2.0)
    else:
        c = I.element_weights(tess.tets, mesh.vol, rho)

        def acc(f):
            return I.explicit(tess.tets, c, mass, f, 2.0)
    f, g = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    af, ag = acc(f), acc(g)
    scale = np.abs(f).sum()
    # sum m a = sum F: momentum exact
    assert np.allclose((mass[:, None] * af).sum(axis=0), f.sum(axis=0), rtol=0,
                       atol=1e-13 * scale)
    # G . M^-1 F = F . M^-1 G, and F . M^-1 F >= F . m^-1 F (the Laplacian only adds)
    assert np.isclose(np.sum(g * af), np.sum(f * ag), rtol=1e-12)
    assert np.sum(f * af) > np.sum(f * f / mass[:, None])
    # it changes the accelerations by an O(1) fraction (the test can fail)
    assert np.abs(af - f / mass[:, None]).max() > 0.1 * np.abs(f / mass[:, None]).max()


def test_dual_faces_tile_the_box():
    """sum over the edges of A_ij d_ij = 3 V_box (each face's two pyramids, A d / 6 each, fill
    the Voronoi cells): the dual face areas are the Voronoi diagram's."""
    rng, pos, tess, mesh, mass, rho = _mesh(n=500, seed=7)
    ed = delaunay_edges(tess)
    area, length = I.dual_face_areas(pos, np.ones(3), tess.tets, tess.shifts, ed.tet_edge,
                                     ed.pi.shape[0])
    assert np.all(area >= 0)
    assert abs(np.sum(area * length) / 3.0 - 1.0) < 1e-10


def _stiffness_ratio(**keys):
    """omega^2 / (c k)^2 of the DTFE forces for a standing density wave on the BCC lattice at
    12 cells per wavelength (linear, adiabatic: a = -c^2 A k cos kx exactly)."""
    from dtfehydro.problems import REGISTRY
    mod = REGISTRY["soundwave"]
    amp = 1e-5
    s = mod.make_ic(dict(mod.PARAMS, n_x=12, n_yz=2, amplitude=amp), 5.0 / 3.0)
    s.vel[:] = 0.0
    d = scheme(viscosity="none", **keys).evaluate(s)
    acc = d.acc
    if d.cm_c is not None:            # the Hamiltonian form: dv/dt = K dw/dt = K (F / m)
        acc = I.velocity(d.tess.tets, d.cm_c, s.mass, d.acc, 1.0)   # cm_c holds beta
    k = 2.0 * np.pi
    cosk = np.cos(k * s.pos[:, 0])
    return -np.sum(acc[:, 0] * cosk) / (amp * k * np.sum(cosk ** 2))


@pytest.mark.parametrize("weights", ["volume", "count"])
def test_consistent_mass_removes_the_dispersion_of_the_lattice_wave(weights):
    plain = _stiffness_ratio(consistent_mass=0.0)
    cm = _stiffness_ratio(consistent_mass=2.0, consistent_mass_weights=weights)
    cm1 = _stiffness_ratio(consistent_mass=1.0, consistent_mass_weights=weights)
    assert 0.94 < plain < 0.97            # (0.979 c_s)^2: the lumped mass's dispersion
    assert abs(cm - 1.0) < 0.015          # the leading term cancelled
    assert plain < cm1 < cm               # beta = 1: part of it


# --- the Hamiltonian form (count weights) --------------------------------------------------
def _count_mesh(n=400, seed=11):
    rng, pos, tess, mesh, mass, rho = _mesh(n=n, seed=seed)
    c = I.count_weights(tess.tets, mass, mesh.nstar)
    return rng, pos, tess, mesh, mass, c


def test_count_weights_bound_the_laplacian_and_velocity_conserves_momentum():
    rng, pos, tess, mesh, mass, c = _count_mesh()
    n = pos.shape[0]
    # sum over the star of c_T <= m_i / 5: the correction never exceeds the lumped mass
    star_c = np.zeros(n)
    for k in range(4):
        star_c += np.bincount(tess.tets[:, k], weights=c, minlength=n)
    assert np.all(star_c <= mass / 5.0 * (1 + 1e-12)) and star_c.min() > 0.2 * (mass / 5).min()
    w = rng.normal(size=(n, 3))
    v = I.velocity(tess.tets, c, mass, w, 2.0)
    # sum m v = sum m w (the momentum), T = sum m w.v / 2 = p^T M^-1 p / 2 > sum m w^2 / 2
    assert np.allclose((mass[:, None] * v).sum(0), (mass[:, None] * w).sum(0), rtol=0,
                       atol=1e-14 * np.abs(mass[:, None] * w).sum())
    t = I.kinetic_energy(tess.tets, c, mass, w, 2.0)
    assert np.isclose(t, 0.5 * np.sum(mass[:, None] * w * v), rtol=1e-12)
    assert t > 0.5 * np.sum(mass[:, None] * w * w) * 1.05
    assert np.isclose(I.particle_energies(tess.tets, c, mass, np.zeros(n), w, 2.0).sum(), t,
                      rtol=1e-12)
    # K w = v inverted by conjugate gradients
    w2 = I.momentum_from_velocity(tess.tets, c, mass, v, 2.0)
    assert np.abs(w2 - w).max() < 1e-10 * np.abs(w).max()


def test_restore_clusters_makes_the_energy_exact_through_flips_and_a_remap():
    """Move the points so that the tessellation flips, change some masses, momenta and u (as a
    remap would): after the restore the energy with the new connectivity equals the old to
    round-off, the momentum sum m w is unchanged, and particles outside the changed clusters
    keep their w bitwise."""
    rng, pos, tess, mesh, mass, c = _count_mesh(n=3000, seed=2)
    n = pos.shape[0]
    beta = 2.0
    w = rng.normal(size=(n, 3))
    u = 1.0 + rng.random(n)
    e_old = I.kinetic_energy(tess.tets, c, mass, w, beta) + np.sum(mass * u)
    p_old = (mass[:, None] * w).sum(0)
    pos2 = pos.copy()
    moved = rng.choice(n, 4, replace=False)           # a few particles moved: local flips
    pos2[moved] = (pos2[moved] + 0.3 / n ** (1 / 3) * rng.normal(size=(4, 3))) % 1.0
    tess2 = periodic_delaunay(pos2, 1.0, ids=np.arange(n))
    mesh2 = star_geometry(tess2, pos2, np.zeros((n, 3)))
    # a remap-like exchange between two neighbours: mass, momentum and m u conserved
    a, b = tess2.tets[0, 0], tess2.tets[0, 1]
    mass2, w2, u2 = mass.copy(), w.copy(), u.copy()
    dm = 0.1 * mass[a]
    pa, pb = mass[a] * w[a], mass[b] * w[b]
    ua, ub = mass[a] * u[a], mass[b] * u[b]
    mass2[a] -= dm
    mass2[b] += dm
    w2[a], w2[b] = pa / mass2[a], pb / mass2[b]
    u2[a], u2[b] = ua / mass2[a], ub / mass2[b]
    c2 = I.count_weights(tess2.tets, mass2, mesh2.nstar)
    changed = not (np.array_equal(tess.tets, tess2.tets))
    assert changed                                  # the displacement flipped tetrahedra
    jump = I.kinetic_energy(tess2.tets, c2, mass2, w2, beta) + np.sum(mass2 * u2) - e_old
    assert abs(jump) > 1e-6 * abs(e_old)           # there is a jump to restore
    st = I.RestoreStats()
    w3, u3 = w2.copy(), u2.copy()
    nc = I.restore_clusters(tess.tets, c, mass, u, w, tess2.tets, c2, mass2, u3, w3, beta, st)
    e_new = I.kinetic_energy(tess2.tets, c2, mass2, w3, beta) + np.sum(mass2 * u3)
    assert nc > 0 and st.clusters == nc and st.short == 0
    assert abs(e_new - e_old) < 1e-13 * abs(e_old)
    assert np.allclose((mass2[:, None] * w3).sum(0), p_old, rtol=0, atol=1e-13 * np.abs(p_old).sum())
    assert np.array_equal(u3, u2)                   # taken kinetically: u untouched
    same = np.all(w3 == w2, axis=1)
    assert 0 < np.count_nonzero(~same) < n // 10    # local: most particles untouched


def test_hamiltonian_form_conserves_the_energy_that_the_explicit_form_does_not():
    """Sod (n_x = 32, 30 steps, flips and the mass remap): the energy error of the Hamiltonian
    consistent mass (count weights) stays at the lumped scheme's level; the explicit form
    with the volume weights, the same beta, is 10x and more off."""
    from dtfehydro.config import load_config
    from dtfehydro.driver.simulation import Simulation
    from dtfehydro.ics.deck import initial_state
    from pathlib import Path
    deck = Path(__file__).resolve().parents[2] / "problems" / "sod.toml"
    err = {}
    for name, keys in (("lumped", []), ("count", ["hydro.consistent_mass=2"]),
                       ("volume", ["hydro.consistent_mass=2",
                                   "hydro.consistent_mass_weights=volume"])):
        cfg = load_config(deck, ["problem.n_x=32", "problem.n_yz=4", "output.snapshot_dt=0",
                                 "run.max_steps=30"] + keys)
        sim = Simulation(cfg, initial_state(cfg), None)
        sim.run()
        err[name] = abs(sim.history[-1]["rel_e_err"])
        if name == "count":
            assert sim.scheme.cm_stats.clusters > 0       # flips were restored
            p = np.sum(sim.state.mass[:, None] * sim.state.vel, axis=0)
            assert np.abs(p[1:]).max() < 1e-13              # transverse momentum exact
    assert err["count"] < max(5 * err["lumped"], 2e-6)
    assert err["volume"] > 10 * err["count"]


def test_surviving_tetrahedra_carry_their_factors_and_the_kernels_match_numpy():
    """carried_factors: the tetrahedra that survive a local re-tessellation (the same four
    vertices) keep their old factor, the new ones take the fresh one (the merge against its
    NumPy twin, also with permuted ids, where the rows are not in order); mach_factors is 1 for
    a uniform flow and 1/2 at M_T = M_0, its kernel equal to its NumPy twin; the energy kernel
    of particle_energies equal to its NumPy twin."""
    rng, pos, tess, mesh, mass, c = _count_mesh(n=2000, seed=4)
    n = pos.shape[0]
    pos2 = pos.copy()
    moved = rng.choice(n, 3, replace=False)
    pos2[moved] = (pos2[moved] + 0.3 / n ** (1 / 3) * rng.normal(size=(3, 3))) % 1.0
    for ids in (np.arange(n), rng.permutation(n)):
        t1 = periodic_delaunay(pos, 1.0, ids=ids)
        t2 = periodic_delaunay(pos2, 1.0, ids=ids)
        old = {tuple(r) for r in np.sort(t1.tets, axis=1).tolist()}
        survive = np.array([tuple(r) in old for r in np.sort(t2.tets, axis=1).tolist()])
        assert 0 < np.count_nonzero(~survive) < 200         # a local change
        f_old = rng.random(t1.n_tets)
        fresh = np.full(t2.n_tets, -1.0)
        f = I.carried_factors(t1.tets, f_old, t2.tets, fresh)
        assert np.array_equal(f, I.carried_factors_numpy(t1.tets, f_old, t2.tets, fresh))
        assert np.all((f == -1.0) == ~survive)
        asked = []
        f2 = I.carried_factors(t1.tets, f_old, t2.tets,
                               lambda idx: (asked.append(idx), np.full(idx.size, -2.0))[1])
        assert np.array_equal(asked[0], np.nonzero(~survive)[0]) and np.all(f2[~survive] == -2)
    # the Mach factor
    cs = np.full(n, 2.0)
    vel = np.tile([0.3, -1.0, 0.5], (n, 1))
    assert np.all(I.mach_factors(tess.tets, vel, cs, 0.3) == 1.0)
    t = tess.tets[0]
    vel[t[0], 0] += 0.3 * 2.0                          # one edge at M_T = M_0
    fac = I.mach_factors(tess.tets, vel, cs, 0.3)
    touching = np.any(tess.tets == t[0], axis=1)
    assert np.allclose(fac[touching], 0.5) and np.all(fac[~touching] == 1.0)
    assert np.all(I.mach_factors(tess.tets, vel, cs, 0.0) == 1.0)
    vel = rng.normal(size=(n, 3))
    cs = 0.5 + rng.random(n)
    assert np.allclose(I.mach_factors(tess.tets, vel, cs, 0.3),
                       I.mach_factors_numpy(tess.tets, vel, cs, 0.3), rtol=1e-13)
    sub = np.array([5, 0, 17])
    assert np.array_equal(I.mach_factors(tess.tets, vel, cs, 0.3, sub),
                          I.mach_factors(tess.tets, vel, cs, 0.3)[sub])
    assert np.array_equal(I.count_weights(tess.tets, mass, mesh.nstar),
                          I.count_weights_numpy(tess.tets, mass, mesh.nstar))
    u = rng.random(n)
    assert np.allclose(I.particle_energies(tess.tets, c, mass, u, vel, 2.0),
                       I.particle_energies_numpy(tess.tets, c, mass, u, vel, 2.0), rtol=1e-12)


@pytest.mark.parametrize("n_moved", [3, 40, 2000])
def test_restore_kernels_match_their_numpy_twin(n_moved):
    """restore_clusters (union-find clusters, the quadratic's coefficients accumulated by a
    kernel) against restore_clusters_numpy (scipy's connected components, T at s = -1, 0, 1):
    the same clusters (the partition of cluster_labels equal to scipy's, numbered by smallest
    index), the same restored w and u to round-off, the energy exact with both; from a few
    separate clusters to one cluster spanning the set; a short cluster (its jump larger than
    its relative kinetic energy) takes the rest from u in both."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from dtfehydro.kernels.geometry import cluster_labels, cluster_quadratic_terms
    rng, pos, tess, mesh, mass, c = _count_mesh(n=2000, seed=7)
    n = pos.shape[0]
    beta = 2.0
    w = rng.normal(size=(n, 3))
    u = 1.0 + rng.random(n)
    pos2 = pos.copy()
    moved = rng.choice(n, n_moved, replace=False)
    pos2[moved] = (pos2[moved] + 0.3 / n ** (1 / 3) * rng.normal(size=(n_moved, 3))) % 1.0
    tess2 = periodic_delaunay(pos2, 1.0, ids=np.arange(n))
    c2 = I.count_weights(tess2.tets, mass, star_geometry(tess2, pos2, np.zeros((n, 3))).nstar)
    # the clusters: union-find against scipy on a flagged subset
    ch = np.zeros(n, dtype=bool)
    ch[np.unique(tess2.tets[rng.choice(tess2.n_tets, max(n_moved, 5))])] = True
    comp = np.empty(n, dtype=np.int64)
    nc = cluster_labels(tess2.tets.astype(np.int64), ch, comp)
    pairs = [(a, b) for a in range(4) for b in range(4) if a != b]
    r = np.concatenate([tess2.tets[:, a] for a, _ in pairs])
    q = np.concatenate([tess2.tets[:, b] for _, b in pairs])
    keep = ch[r] & ch[q]
    _, lab = connected_components(coo_matrix((np.ones(keep.sum()), (r[keep], q[keep])),
                                             shape=(n, n)), directed=False)
    _, ref = np.unique(lab[ch], return_inverse=True)
    assert nc == ref.max() + 1 and np.array_equal(comp[ch], ref) and np.all(comp[~ch] == -1)
    if n_moved == 40:
        assert nc > 1
    # the quadratic's coefficients: T(s) of one cluster at five values of s
    mu = np.array([(mass[ch, None] * w[ch]).sum(0) / mass[ch].sum()]) if nc == 1 else None
    if mu is not None:
        one = np.zeros(n, dtype=np.int64) - 1
        one[ch] = 0
        t64 = tess2.tets.astype(np.int64)
        grp = np.empty(n + t64.shape[0], dtype=np.int64)
        terms = np.empty((grp.size, 2))
        m = cluster_quadratic_terms(t64, c2, w, mass, one, mu, 0.5 * beta, np.arange(n),
                                    np.arange(t64.shape[0]), grp, terms)
        assert np.all(grp[:m] == 0) and np.all(terms[:m, 1] >= 0)
        a1, a2 = terms[:m].sum(axis=0)[:, None]
        ts = []
        for s in (-1.0, 0.0, 1.0):
            ws = w.copy()
            ws[ch] = mu[0] + s * (w[ch] - mu[0])
            ts.append(I.kinetic_energy(tess2.tets, c2, mass, ws, beta))
        scale = abs(ts[1])
        assert abs(0.5 * (ts[2] - ts[0]) - a1[0]) < 1e-11 * scale
        assert abs(0.5 * (ts[2] + ts[0]) - ts[1] - a2[0]) < 1e-11 * scale and a2[0] > 0
    # the whole restore
    e_old = I.kinetic_energy(tess.tets, c, mass, w, beta) + np.sum(mass * u)
    got = []
    for f in (I.restore_clusters, I.restore_clusters_numpy):
        w3, u3, st = w.copy(), u.copy(), I.RestoreStats()
        k = f(tess.tets, c, mass, u, w, tess2.tets, c2, mass, u3, w3, beta, st)
        e_new = I.kinetic_energy(tess2.tets, c2, mass, w3, beta) + np.sum(mass * u3)
        assert abs(e_new - e_old) < 1e-12 * abs(e_old)
        got.append((k, w3, u3))
    assert got[0][0] == got[1][0] > 0
    assert np.allclose(got[0][1], got[1][1], rtol=0, atol=1e-12 * np.abs(w).max())
    assert np.allclose(got[0][2], got[1][2], rtol=1e-13)
    # a cluster that cannot take its jump kinetically: w nearly uniform, u raised by the
    # change (a jump far larger than the relative kinetic energy)
    wu = np.tile([1.0, 0.0, 0.0], (n, 1)) + 1e-6 * rng.normal(size=(n, 3))
    u_old = u.copy()
    u_old[moved] *= 0.9
    res = []
    for f in (I.restore_clusters, I.restore_clusters_numpy):
        w3, u3, st = wu.copy(), u.copy(), I.RestoreStats()
        f(tess.tets, c, mass, u_old, wu, tess2.tets, c2, mass, u3, w3, beta, st)
        res.append((st.short, st.residual, u3))
    assert res[0][0] == res[1][0] > 0 and np.isclose(res[0][1], res[1][1], rtol=1e-9)
    assert np.allclose(res[0][2], res[1][2], rtol=1e-12)
