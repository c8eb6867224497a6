"""numba kernels against their NumPy twins (tests/unit/twins.py)."""
import numpy as np
import pytest

from tests.helpers import scheme
from dtfehydro.kernels import geometry as K
from dtfehydro.kernels import viscosity as KV
from dtfehydro.geometry.tessellation import periodic_delaunay

from . import twins


def _tess(state):
    return periodic_delaunay(state.pos, state.box, ids=state.ids)


def test_geometry_matches_twin(random_state):
    s = random_state
    t = _tess(s)
    vol = np.empty(t.n_tets)
    grad = np.empty((t.n_tets, 4, 3))
    K.tet_geometry(s.pos, s.box, t.tets, t.shifts, vol, grad)
    v2, g2 = twins.tet_geometry(s.pos, s.box, t.tets, t.shifts)
    np.testing.assert_allclose(vol, v2, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(grad, g2, rtol=1e-12, atol=1e-16)
    assert np.all(vol > 0)   # random set: positive orientation everywhere


def test_star_sum_rate_forces_match_twins(random_state):
    s = random_state
    t = _tess(s)
    vol, grad = twins.tet_geometry(s.pos, s.box, t.tets, t.shifts)
    out = np.empty(s.n)
    K.star_sum(t.tets, vol, out)
    np.testing.assert_allclose(out, twins.star_sum(t.tets, vol, s.n), rtol=1e-13)
    dvdt = np.empty(t.n_tets)
    K.tet_rate(t.tets, grad, s.vel, dvdt)
    np.testing.assert_allclose(dvdt, twins.tet_rate(t.tets, grad, s.vel), rtol=1e-12, atol=1e-15)
    coef = np.random.default_rng(0).random(t.n_tets)
    f = np.empty((s.n, 3))
    K.dtfe_forces(t.tets, grad, coef, f)
    np.testing.assert_allclose(f, twins.dtfe_forces(t.tets, grad, coef, s.n), rtol=1e-11,
                               atol=1e-14)


def test_viscosity_kernels_match_twins(random_state):
    s = random_state
    d = scheme(viscosity="none").evaluate(s)
    t = d.tess
    alpha = np.random.default_rng(1).random(s.n)
    q = np.empty(t.n_tets)
    KV.tet_viscous_pressure(t.tets, d.dvdt_tet, d.vstar, d.nstar.astype(float), d.rho, d.cs,
                            alpha, 2.0, q)
    q2 = twins.tet_viscous_pressure(t.tets, d.dvdt_tet, d.vstar, d.nstar.astype(float), d.rho,
                                    d.cs, alpha, 2.0)
    np.testing.assert_allclose(q, q2, rtol=1e-12, atol=1e-300)
    assert np.count_nonzero(q) > 0.2 * t.n_tets
    du = np.zeros(s.n)
    KV.viscous_heating(t.tets, q, d.dvdt_tet, s.mass, du)
    np.testing.assert_allclose(du, twins.viscous_heating(t.tets, q, d.dvdt_tet, s.mass, s.n),
                               rtol=1e-11, atol=1e-13)


def test_conduction_centroid_timestep_match_twins(random_state):
    from dtfehydro.kernels.geometry import star_centroid_offset, tet_signal_timestep
    from dtfehydro.kernels.viscosity import tet_conduction
    s = random_state
    d = scheme(viscosity="none").evaluate(s)
    t = d.tess
    du = np.zeros(s.n)
    tet_conduction(t.tets, s.u, s.mass, d.cs, d.vstar, 0.1, du)
    np.testing.assert_allclose(du, twins.tet_conduction(t.tets, s.u, s.mass, d.cs, d.vstar, 0.1),
                               rtol=1e-10, atol=1e-12 * np.abs(du).max())
    assert abs(np.sum(s.mass * du)) < 1e-13 * np.sum(s.mass * np.abs(du))   # energy exact
    off = np.empty((s.n, 3))
    star_centroid_offset(s.pos, s.box, t.tets, t.shifts, d.vol, d.vstar, off)
    np.testing.assert_allclose(off, twins.star_centroid_offset(s.pos, s.box, t.tets, t.shifts,
                                                               d.vol, d.vstar),
                               rtol=1e-10, atol=1e-14)
    ns = d.nstar.astype(float)
    alpha = np.random.default_rng(3).random(s.n)
    dt = tet_signal_timestep(t.tets, d.spacing, d.cs, d.dvdt_tet, d.vstar, ns, alpha, 2.0)
    assert dt == pytest.approx(twins.tet_signal_timestep(t.tets, d.spacing, d.cs, d.dvdt_tet,
                                                         d.vstar, ns, alpha, 2.0), rel=1e-13)


def test_work_weighted_heating_matches_twin_and_total(random_state):
    s = random_state
    s.extra["alpha"] = np.ones(s.n)
    d = scheme(viscosity="tess").evaluate(s)
    t = d.tess
    du = np.zeros(s.n)
    KV.viscous_heating_work(t.tets, d.q, d.dvdt_tet, d.grad, s.vel, s.mass, du)
    np.testing.assert_allclose(du, twins.viscous_heating_work(t.tets, d.q, d.dvdt_tet, d.grad,
                                                              s.vel, s.mass, s.n),
                               rtol=1e-10, atol=1e-12 * np.abs(du).max())
    assert np.all(du >= 0)
    np.testing.assert_allclose(np.sum(s.mass * du), -np.sum(d.q * d.dvdt_tet), rtol=1e-12)


def test_delaunay_edges_match_brute_force(random_state):
    from dtfehydro.geometry.tessellation import delaunay_edges
    s = random_state
    t = _tess(s)
    ed = delaunay_edges(t)
    assert delaunay_edges(t) is ed                       # cached on the tessellation
    ref = twins.delaunay_edges(t.tets, t.shifts)
    got = {(int(i), int(j), tuple(int(x) for x in sh)): e
           for e, (i, j, sh) in enumerate(zip(ed.pi, ed.pj, ed.shift))}
    assert set(got) == set(ref) and ed.n_edges == len(ref)
    assert np.all(ed.pi < ed.pj)
    for key, tl in ref.items():                          # every tetrahedron points at its edge
        for tt in tl:
            assert got[key] in ed.tet_edge[tt]
    # the edge vectors are the tetrahedra's edges: as short as the local spacing
    dx = s.pos[ed.pj] + ed.shift * s.box - s.pos[ed.pi]
    assert np.max(np.linalg.norm(dx, axis=1)) < 0.5 * np.min(s.box)


def test_edge_viscosity_kernels_match_twins(random_state):
    from dtfehydro.geometry.tessellation import delaunay_edges
    s = random_state
    d = scheme(viscosity="none").evaluate(s)
    t = d.tess
    ed = delaunay_edges(t)
    sv = np.empty(ed.n_edges)
    KV.edge_volume_sum(ed.tet_edge, d.vol, sv)
    np.testing.assert_allclose(sv, twins.edge_volume_sum(ed.tet_edge, d.vol, ed.n_edges),
                               rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(sv.sum(), 6 * np.prod(s.box), rtol=1e-12)
    # sum_j S_ij = 3 V_i
    per = np.zeros(s.n)
    np.add.at(per, ed.pi, sv)
    np.add.at(per, ed.pj, sv)
    np.testing.assert_allclose(per, 3 * d.vstar, rtol=1e-12)
    alpha = np.random.default_rng(5).random(s.n)
    acc = np.zeros((s.n, 3))
    du = np.zeros(s.n)
    q = np.empty(ed.n_edges)
    KV.edge_viscosity(s.pos, s.box, ed.pi, ed.pj, ed.shift, sv, s.vel, d.rho, d.cs, alpha, 2.0,
                      s.mass, acc, du, q)
    a2, du2, q2 = twins.edge_viscosity(s.pos, s.box, ed.pi, ed.pj, ed.shift, sv, s.vel, d.rho,
                                       d.cs, alpha, 2.0, s.mass)
    np.testing.assert_allclose(q, q2, rtol=1e-12, atol=1e-300)
    assert 0.3 * ed.n_edges < np.count_nonzero(q) < 0.7 * ed.n_edges
    np.testing.assert_allclose(acc, a2, rtol=1e-10, atol=1e-12 * np.abs(acc).max())
    np.testing.assert_allclose(du, du2, rtol=1e-10, atol=1e-12 * np.abs(du).max())
    assert np.all(du >= 0)
    dt = KV.edge_signal_timestep(s.pos, s.box, ed.pi, ed.pj, ed.shift, s.vel, d.spacing, d.cs,
                                 alpha, 2.0)
    assert dt == pytest.approx(twins.edge_signal_timestep(s.pos, s.box, ed.pi, ed.pj, ed.shift,
                                                          s.vel, d.spacing, d.cs, alpha, 2.0),
                               rel=1e-13)
