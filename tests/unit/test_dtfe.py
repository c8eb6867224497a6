"""DTFE density, tessellation and equations of motion: exact properties to round-off."""
import logging

import numpy as np
import pytest

from dtfehydro import dtfe_density, dtfe_interpolate
from dtfehydro.mesh import interpolate_values
from dtfehydro.hydro.dtfe.scheme import DriftCarry, flip_remap
from tests.helpers import scheme
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.kernels.geometry import tet_geometry
from dtfehydro.core.state import ParticleState
from dtfehydro.geometry.tessellation import periodic_delaunay, tet_keys


def _sc_lattice(n, box=1.0):
    g = (np.arange(n) + 0.5) / n * box
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


@pytest.mark.parametrize("kind", ["random", "bcc", "simple-cubic", "fcc"])
def test_star_volumes_sum_to_four_box_volumes(kind):
    rng = np.random.default_rng(3)
    box = np.array([1.0, 1.0, 1.0])
    if kind == "random":
        box = np.array([1.0, 0.7, 1.3])
        pos = rng.random((800, 3)) * box
    elif kind == "bcc":
        pos = bcc_lattice((5, 5, 5), box)
    elif kind == "simple-cubic":
        pos = _sc_lattice(8)
    else:
        sc = _sc_lattice(5)
        a = 1.0 / 5
        pos = np.concatenate([sc, sc + [a / 2, a / 2, 0], sc + [a / 2, 0, a / 2],
                              sc + [0, a / 2, a / 2]]) % 1.0
    n = pos.shape[0]
    rho = dtfe_density(pos, 1.0, box)
    np.testing.assert_allclose(np.sum(4.0 / rho), 4.0 * np.prod(box), rtol=1e-12)
    assert np.all(rho > 0)
    if kind == "bcc":
        assert np.std(rho) / np.mean(rho) < 1e-12
        np.testing.assert_allclose(rho, n / np.prod(box), rtol=1e-12)
    if kind in ("simple-cubic", "fcc"):
        # degenerate (cospherical) input: deterministic, bitwise the same every time
        assert np.array_equal(rho, dtfe_density(pos, 1.0, box))


def test_degenerate_lattice_has_flat_tets_with_consistent_orientation():
    pos = _sc_lattice(6)
    t = periodic_delaunay(pos, 1.0)
    vol = np.empty(t.n_tets)
    grad = np.empty((t.n_tets, 4, 3))
    tet_geometry(pos, t.box, t.tets, t.shifts, vol, grad)
    assert np.min(vol) > -1e-15            # never inverted
    assert np.count_nonzero(np.abs(vol) < 1e-15) > 0   # flat tetrahedra exist and are kept
    assert abs(vol.sum() - 1.0) < 1e-13


def test_tessellation_independent_of_particle_order():
    rng = np.random.default_rng(7)
    pos = rng.random((500, 3))
    ids = np.arange(500)
    perm = rng.permutation(500)
    t1 = periodic_delaunay(pos, 1.0, ids=ids)
    t2 = periodic_delaunay(pos[perm], 1.0, ids=ids[perm])
    k1 = np.sort(tet_keys(t1))
    # map the permuted indices back to particle ids
    t2.tets = perm[t2.tets]
    k2 = np.sort(tet_keys(t2))
    assert np.array_equal(k1, k2)


def test_thin_margin_is_detected_and_enlarged(caplog):
    rng = np.random.default_rng(11)
    pos = rng.random((1000, 3))
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        t = periodic_delaunay(pos, 1.0, margin=1.0)
    assert t.retries >= 1 and "too thin" in caplog.text
    ref = periodic_delaunay(pos, 1.0, margin=3.0)
    assert np.array_equal(np.sort(tet_keys(t)), np.sort(tet_keys(ref)))


def test_incomplete_cover_is_detected_and_the_margin_enlarged(caplog, monkeypatch):
    """A triangulation whose kept tetrahedra all pass the circumsphere check but do not fill the
    box (seen next to the large voids of a two-phase ISM at 3 spacings) is never returned: the
    volume check makes the margin grow, as the circumsphere check does."""
    import dtfehydro.geometry.tessellation as T
    rng = np.random.default_rng(11)
    pos = rng.random((600, 3))
    real = T._check_volume
    calls = []

    def flaky(tess, p):
        calls.append(tess.margin)
        if len(calls) == 1:          # the first triangulation "misses" a tetrahedron
            tess = T.Tessellation(tess.tets[1:], tess.shifts[1:], tess.box, tess.n_particles,
                                  tess.margin, tess.n_images)
        real(tess, p)
    monkeypatch.setattr(T, "_check_volume", flaky)
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        t = periodic_delaunay(pos, 1.0, margin=3.0)
    assert "incomplete" in caplog.text and t.retries == 1
    assert calls[1] == pytest.approx(1.5 * calls[0])
    monkeypatch.setattr(T, "_check_volume", real)
    ref = periodic_delaunay(pos, 1.0, margin=3.0)
    assert np.array_equal(np.sort(tet_keys(t)), np.sort(tet_keys(ref)))


def test_mass_weighted_identity_random_masses():
    rng = np.random.default_rng(5)
    pos = rng.random((700, 3))
    m = rng.uniform(0.5, 2.0, 700)
    rho = dtfe_density(pos, m, 1.0)
    # sum_i m_i / rho_i = sum V_i / 4 = V_box
    np.testing.assert_allclose(np.sum(m / rho), 1.0, rtol=1e-12)


def test_interpolation_linear_field_exact_and_equal_at_particles():
    rng = np.random.default_rng(9)
    pos = rng.random((1500, 3))
    q = 0.25 + 0.5 * rng.random((500, 3))
    f = lambda x: 2.0 + x[:, 0] - 0.5 * x[:, 1] + 0.3 * x[:, 2]
    np.testing.assert_allclose(interpolate_values(pos, 1.0, f(pos), q), f(q), atol=1e-13)
    rho = dtfe_density(pos, 1.0, 1.0)
    np.testing.assert_allclose(dtfe_interpolate(pos, 1.0, 1.0, pos[:50]), rho[:50], rtol=1e-9)


def test_uniform_pressure_gives_zero_acceleration(random_state):
    s = random_state
    d = scheme(viscosity="none").evaluate(s)
    s.u[:] = 1.0 / d.rho        # P = (gamma-1) rho u uniform
    d = scheme(viscosity="none").evaluate(s)
    scale = np.mean(d.P) * np.mean(d.vstar) ** (2 / 3) / np.mean(s.mass)   # P l^2 / m
    assert np.max(np.abs(d.acc)) < 1e-12 * scale


@pytest.mark.parametrize("visc", ["none", "tess", "edge", "edge_limited"])
def test_momentum_and_energy_rates_vanish(random_state, visc):
    s = random_state
    s.extra["alpha"] = np.random.default_rng(2).random(s.n)
    d = scheme(viscosity=visc).evaluate(s)
    f = s.mass[:, None] * d.acc
    fscale = np.sum(np.abs(f))
    assert np.all(np.abs(f.sum(axis=0)) < 1e-13 * fscale)
    power_kin = np.sum(f * s.vel)
    power_th = np.sum(s.mass * d.dudt)
    assert abs(power_kin + power_th) < 1e-12 * (abs(power_kin) + abs(power_th))


def test_torque_vanishes_per_tetrahedron(random_state):
    """sum_k x_k x dV_T/dx_k = 0 for every T: with P_T shared by its 4 vertices, the pressure
    forces conserve angular momentum (periodic boxes have no global angular momentum)."""
    s = random_state
    d = scheme(viscosity="none").evaluate(s)
    t = d.tess
    x = s.pos[t.tets] + t.shifts * t.box
    torque = np.cross(x, d.grad).sum(axis=1)
    scale = np.abs(np.cross(x, d.grad)).sum(axis=1)
    assert np.all(np.abs(torque) <= 1e-12 * scale[:, None])


@pytest.mark.parametrize("visc", ["tess", "edge"])
def test_galilean_invariance(random_state, visc):
    s = random_state
    s.extra["alpha"] = np.full(s.n, 0.7)
    d1 = scheme(viscosity=visc).evaluate(s)
    s2 = s.copy()
    s2.vel += np.array([3.0, -2.0, 5.0])
    d2 = scheme(viscosity=visc).evaluate(s2)
    np.testing.assert_allclose(d1.acc, d2.acc, rtol=1e-9, atol=1e-9 * np.abs(d1.acc).max())
    np.testing.assert_allclose(d1.dudt, d2.dudt, rtol=1e-8, atol=1e-9 * np.abs(d1.dudt).max())


def test_viscosity_only_dissipates(random_state):
    s = random_state
    s.extra["alpha"] = np.ones(s.n)
    d0 = scheme(viscosity="none").evaluate(s)
    d1 = scheme(viscosity="tess").evaluate(s)
    assert np.all(d1.q >= 0)
    heating = np.sum(s.mass * (d1.dudt - d0.dudt))
    assert heating > 0


def test_edge_viscosity_conserves_angular_momentum_and_dissipates(random_state):
    """Central pair forces: zero total torque (about any origin, since the total force is
    zero) to round-off; the heating is positive and equals minus the viscous power."""
    s = random_state
    s.extra["alpha"] = np.random.default_rng(6).random(s.n)
    d0 = scheme(viscosity="none").evaluate(s)
    d1 = scheme(viscosity="edge").evaluate(s)
    f = s.mass[:, None] * (d1.acc - d0.acc)
    from dtfehydro.geometry.tessellation import delaunay_edges
    ed = delaunay_edges(d1.tess)
    # unwrapped positions: every edge's force acts along its image vector, so sum the
    # torques pair by pair (x_i x F + (x_j + s L) x (-F) = (x_i - x_j - s L) x F = 0)
    dx = s.pos[ed.pi] - s.pos[ed.pj] - ed.shift * s.box
    assert np.all(d1.q_edge >= 0) and np.count_nonzero(d1.q_edge) > 0
    heat = np.sum(s.mass * (d1.dudt - d0.dudt))
    assert heat > 0
    assert abs(heat + np.sum(f * s.vel)) < 1e-12 * heat
    assert np.all(np.abs(f.sum(axis=0)) < 1e-13 * np.abs(f).sum())
    # per-edge force is parallel to the edge: reconstruct the forces from q and compare
    r = np.linalg.norm(dx, axis=1)
    from dtfehydro.kernels.viscosity import edge_volume_sum
    sv = np.empty(ed.n_edges)
    edge_volume_sum(ed.tet_edge, d1.vol, sv)
    fe = (d1.q_edge * sv / (2 * r * r))[:, None] * dx
    torque = np.cross(dx, fe)
    assert np.max(np.abs(torque)) <= 1e-14 * np.max(np.abs(fe) * r[:, None])
    f2 = np.zeros((s.n, 3))
    np.add.at(f2, ed.pi, fe)
    np.add.at(f2, ed.pj, -fe)
    np.testing.assert_allclose(f, f2, rtol=1e-9, atol=1e-12 * np.abs(f).max())


def test_edge_viscosity_uniform_compression_is_isotropic(bcc_state):
    """A homologous compression v = -x (relative to a particle) on a BCC lattice: every edge
    approaches with mu = r_ij, and the pair forces on a particle cancel (cubic symmetry)."""
    s = bcc_state
    s.vel = -(s.pos - 0.5)
    s.extra["alpha"] = np.ones(s.n)
    d = scheme(viscosity="edge").evaluate(s)
    d0 = scheme(viscosity="none").evaluate(s)
    # interior particles (far from the velocity jump at the box edge) feel no net force
    inner = np.all(np.abs(s.pos - 0.5) < 0.2, axis=1)
    assert inner.sum() > 10
    da = d.acc - d0.acc
    assert np.max(np.abs(da[inner])) < 1e-10 * np.max(np.abs(da))


def test_flip_remap_keeps_pressure_and_energy():
    rng = np.random.default_rng(4)
    n = 400
    s = ParticleState(rng.random((n, 3)), 0.0, 1.0 / n, rng.uniform(1, 1.01, n), np.arange(n), 1.0)
    p = scheme(viscosity="none", flip_remap="pressure")
    d_old = p.evaluate(s)
    s.u[:] = (1.0 + 0.01 * rng.random(n)) / d_old.rho     # nearly uniform pressure
    d_old = p.evaluate(s)
    s.pos += 0.02 * rng.normal(size=(n, 3)) * d_old.spacing.mean()   # enough motion to flip
    vstar_old = np.empty(n)
    from dtfehydro.geometry.volumes import star_volumes, tet_volumes
    vstar_old = star_volumes(d_old.tess, tet_volumes(d_old.tess, s.pos)[0])
    p_before = 4 * (p.gamma - 1) * s.mass * s.u / vstar_old
    e_before = np.sum(s.mass * s.u)
    s.wrap()
    d_new = p.evaluate(s, carry=DriftCarry(vstar_old))
    assert d_new.n_remapped > 0
    np.testing.assert_allclose(np.sum(s.mass * s.u), e_before, rtol=1e-13)
    # pressures continuous up to the tiny energy correction
    rel = np.abs(d_new.P / p_before - 1)
    assert np.max(rel) < 1e-3


def test_mass_remap_in_the_scheme_keeps_density_and_conserves():
    """flip_remap = "mass" through the scheme: gas of uniform density (masses rho0 V_i / 4)
    keeps its DTFE density through flips, and mass, momentum and energy are conserved."""
    rng = np.random.default_rng(4)
    n = 400
    s = ParticleState(rng.random((n, 3)), 0.0, 1.0 / n, 1.0, np.arange(n), 1.0)
    s.vel[:] = 0.1 * rng.normal(size=(n, 3))
    p = scheme(viscosity="none", flip_remap="mass", consistent_mass=0.0)   # the lumped mass
    d_old = p.evaluate(s)
    s.pos += 0.02 * rng.normal(size=(n, 3)) * d_old.spacing.mean()   # enough motion to flip
    from dtfehydro.geometry.volumes import star_volumes, tet_volumes
    vstar_old = star_volumes(d_old.tess, tet_volumes(d_old.tess, s.pos)[0])
    s.mass[:] = 2.0 * vstar_old / 4.0                  # uniform density 2 before the flips
    m0, p0 = s.mass.sum(), (s.mass[:, None] * s.vel).sum(axis=0)
    e0 = np.sum(s.mass * (s.u + 0.5 * np.sum(s.vel ** 2, axis=1)))
    s.wrap()
    d_new = p.evaluate(s, carry=DriftCarry(vstar_old, d_old.tess.tets))
    assert d_new.n_remapped > 0
    np.testing.assert_allclose(d_new.rho, 2.0, rtol=1e-12)
    assert abs(s.mass.sum() - m0) < 1e-14 * m0
    np.testing.assert_allclose((s.mass[:, None] * s.vel).sum(axis=0), p0, atol=1e-15)
    e1 = np.sum(s.mass * (s.u + 0.5 * np.sum(s.vel ** 2, axis=1)))
    assert abs(e1 - e0) < 1e-14 * e0


def test_bcc_star_centroids_are_the_particles(bcc_state):
    """On a BCC lattice every star is centred on its particle: regularisation does nothing."""
    from dtfehydro.kernels.geometry import star_centroid_offset
    s = bcc_state
    d = scheme(viscosity="none").evaluate(s)
    off = np.empty((s.n, 3))
    star_centroid_offset(s.pos, s.box, d.tess.tets, d.tess.shifts, d.vol, d.vstar, off)
    assert np.max(np.abs(off)) < 1e-12


def _jittered_moving_lattice():
    """250 particles of a jittered BCC lattice with random velocities of 0.05 c_s (no net
    momentum): flips every few steps."""
    rng = np.random.default_rng(8)
    pos = bcc_lattice((5, 5, 5), 1.0)
    n = pos.shape[0]
    pos = (pos + 0.03 * rng.normal(size=pos.shape)) % 1.0
    s = ParticleState(pos, 0.05 * rng.normal(size=(n, 3)), 1.0 / n, 1.0, np.arange(n), 1.0)
    s.vel -= s.vel.mean(axis=0)
    return s


@pytest.mark.parametrize("reg,remap,visc", [(0.5, "pressure", "tess"), (0.0, "pressure", "tess"),
                                            (0.0, "none", "tess"), (0.5, "pressure", "edge")])
def test_kdk_step_conserves_momentum_and_energy(reg, remap, visc):
    """A few steps on a jittered lattice with motion: momentum to round-off; energy to the
    integrator's O(dt^2) error (remap and regularisation move no energy)."""
    from dtfehydro.driver.integrator import kdk_step, timestep
    s = _jittered_moving_lattice()
    p = scheme(regularise=reg, flip_remap=remap, viscosity=visc, consistent_mass=0.0)
    d = p.evaluate(s)
    p.viscosity.begin(s, d)
    e0 = s.kinetic_energy() + s.thermal_energy()
    for _ in range(10):
        dt, _ = timestep(s, d, p, 0.3)
        d = kdk_step(s, d, p, dt)
    assert np.all(np.abs(s.momentum()) < 1e-15)
    e1 = s.kinetic_energy() + s.thermal_energy()
    assert abs(e1 / e0 - 1) < 1e-4


@pytest.mark.parametrize("remap", ["none", "pressure", "mass"])
def test_kdk_step_with_the_consistent_mass_conserves_momentum_and_energy_to_second_order(remap):
    """The same jittered lattice with the Hamiltonian consistent mass (the default): momentum
    to round-off, the energy p . v / 2 + U to the integrator's O(dt^2) error through the flips
    (restored per cluster): halving dt divides the error by ~4 (measured 2.0e-4, 4.8e-5,
    1.2e-5 at cfl 0.3, 0.15, 0.075 without remap)."""
    from dtfehydro.driver.integrator import kdk_step, timestep
    errs = []
    for cfl, steps in ((0.3, 10), (0.15, 20)):
        s = _jittered_moving_lattice()
        p = scheme(flip_remap=remap, viscosity="tess", consistent_mass=2.0)
        d = p.evaluate(s)
        p.viscosity.begin(s, d)
        e0 = s.kinetic_energy() + s.thermal_energy()
        for _ in range(steps):
            dt, _ = timestep(s, d, p, cfl)
            d = kdk_step(s, d, p, dt)
        assert np.all(np.abs(s.momentum()) < 1e-15)
        assert p.cm_stats.clusters > 0                   # the flips were restored
        errs.append(abs((s.kinetic_energy() + s.thermal_energy()) / e0 - 1))
    assert errs[0] < 5e-4 and errs[0] / errs[1] > 3.0, errs


def test_energy_error_is_second_order_in_dt_without_flips():
    """Smooth adiabatic flow on a BCC lattice (a sound wave: no flips): the energy error of a
    fixed time interval falls ~4x when dt halves."""
    from dtfehydro.driver.integrator import kdk_step
    from dtfehydro.problems import REGISTRY
    mod = REGISTRY["soundwave"]
    par = dict(mod.PARAMS, n_x=8, n_yz=2, amplitude=0.05)
    p = scheme(viscosity="none")
    errs = []
    for nsteps in (10, 20, 40):
        s = mod.make_ic(par, p.gamma)
        d = p.evaluate(s)
        e0 = s.kinetic_energy() + s.thermal_energy()
        for _ in range(nsteps):
            d = kdk_step(s, d, p, 0.2 / nsteps)
        errs.append(abs(s.kinetic_energy() + s.thermal_energy() - e0) / e0)
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0


def test_tessellation_is_canonical_whatever_the_margin_and_order():
    """Canonical vertex and tetrahedron order: a thicker margin (more images, another Qhull
    input) or a permuted particle set gives bitwise the same tets and shifts, hence the same
    volumes; this is what lets a run start each step from the last margin that passed."""
    rng = np.random.default_rng(21)
    pos = rng.random((800, 3))
    ids = np.arange(800)
    a = periodic_delaunay(pos, 1.0, ids=ids, margin=3.0)
    b = periodic_delaunay(pos, 1.0, ids=ids, margin=6.0)
    assert np.array_equal(a.tets, b.tets) and np.array_equal(a.shifts, b.shifts)
    perm = rng.permutation(800)
    c = periodic_delaunay(pos[perm], 1.0, ids=ids[perm], margin=3.0)
    assert np.array_equal(perm[c.tets], a.tets) and np.array_equal(c.shifts, a.shifts)
    # and the evaluation remembers the margin that passed
    from dtfehydro.core.state import ParticleState
    st = ParticleState(pos, 0.0, 1.0 / 800, 1.0, ids, np.ones(3))
    t1 = scheme(margin=1.0).tessellate(st)        # too thin: retried and enlarged
    assert st.margin_hint > 1.0 and t1.retries >= 1
    t2 = scheme(margin=1.0).tessellate(st)        # starts from the hint: no retry
    assert t2.retries == 0 and np.array_equal(t1.tets, t2.tets)


def test_balsara_factor_of_the_edge_limited_viscosity():
    """viscosity.limiter_balsara: the factor is 1 in pure compression, 0 in pure rotation and
    shear's vorticity half, and it only scales the limited viscosity down (momentum and
    energy exact as without it)."""
    from dtfehydro.hydro.viscosity.edge_limited import balsara_factor
    g = np.zeros((4, 3, 3))
    g[0] = -np.eye(3)                                      # uniform compression
    g[1] = [[0, -1, 0], [1, 0, 0], [0, 0, 0]]              # rigid rotation
    g[2] = [[0, 1, 0], [0, 0, 0], [0, 0, 0]]               # simple shear: |curl| = 1
    g[3] = [[-1, 0, 0], [0, 0, 0], [0, 0, 0]]              # 1D compression
    f = balsara_factor(g, np.ones(4))
    np.testing.assert_allclose(f, [1.0, 0.0, 0.0, 1.0], atol=1e-3)
    assert f[1] == 0.0 and 0.999 < f[0] <= 1.0


@pytest.mark.parametrize("flag", [False, True])
def test_balsara_limited_viscosity_conserves_and_is_weaker(random_state, flag):
    from tests.helpers import scheme as mk
    s = random_state
    d0 = mk(viscosity="none").evaluate(s)
    d1 = mk(viscosity="edge_limited", limiter_balsara=flag).evaluate(s)
    f = s.mass[:, None] * (d1.acc - d0.acc)
    fs = np.sum(np.abs(f))
    assert fs > 0 and np.all(np.abs(f.sum(axis=0)) < 1e-13 * fs)
    heat = np.sum(s.mass * (d1.dudt - d0.dudt))
    assert heat > 0 and abs(heat + np.sum(f * s.vel)) < 1e-12 * heat
    if flag:
        dref = mk(viscosity="edge_limited", limiter_balsara=False).evaluate(s)
        assert heat < np.sum(s.mass * (dref.dudt - d0.dudt))
        assert np.all(np.abs(d1.q_edge) <= np.abs(dref.q_edge) * (1 + 1e-12) + 1e-300)
