"""The limited Delaunay-edge viscosity (viscosity.model = "edge_limited"): its kernels against
their NumPy twins, exact conservation, and the limiter vanishing in linear (uniform,
self-similar) compression."""
import numpy as np
import pytest

from dtfehydro.geometry.stars import star_geometry
from dtfehydro.geometry.tessellation import delaunay_edges, periodic_delaunay
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.kernels import viscosity as KV
from tests.helpers import scheme

from . import twins


def _edges(s):
    d = scheme(viscosity="none").evaluate(s)
    ed = delaunay_edges(d.tess)
    sv = np.empty(ed.n_edges)
    KV.edge_volume_sum(ed.tet_edge, d.vol, sv)
    return d, ed, sv


@pytest.mark.parametrize("mode,eps,expand,kappa", [(0, 0.0, 0.0, 0.0), (1, 0.0, 0.0, 0.0),
                                                   (1, 0.2, 0.0, 0.0), (1, 0.1, 0.5, 0.0),
                                                   (1, 0.1, 3.0, 0.3), (1, 0.1, 3.0, 1.0)])
def test_limited_edge_kernels_match_twins(random_state, mode, eps, expand, kappa):
    s = random_state
    d, ed, sv = _edges(s)
    gv = np.empty((s.n, 3, 3))
    KV.star_velocity_gradient(d.tess.tets, d.grad, s.vel, d.vstar, gv)
    np.testing.assert_allclose(gv, twins.star_velocity_gradient(d.tess.tets, d.grad, s.vel,
                                                                d.vstar), rtol=1e-10, atol=1e-12)
    wq, mu = np.empty(ed.n_edges), np.empty(ed.n_edges)
    KV.edge_limiter(s.pos, s.box, ed.pi, ed.pj, ed.shift, s.vel, gv, mode, eps, expand > 0, wq,
                    mu)
    wq2, mu2 = twins.edge_limiter(s.pos, s.box, ed.pi, ed.pj, ed.shift, s.vel, gv, mode, eps,
                                  expand)
    np.testing.assert_allclose(wq, wq2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(mu, mu2, rtol=1e-10, atol=1e-12)
    assert np.all((wq >= 0) & (wq <= 1)) and (np.all(mu >= 0) or expand > 0)
    alpha = np.random.default_rng(5).random(s.n)
    acc, du, q = np.zeros((s.n, 3)), np.zeros(s.n), np.empty(ed.n_edges)
    KV.limited_edge_viscosity(s.pos, s.box, ed.pi, ed.pj, ed.shift, sv, s.vel, wq, mu, d.rho,
                              d.cs, alpha, 2.0, expand, kappa, s.mass, acc, du, q)
    a2, du2, q2 = twins.limited_edge_viscosity(s.pos, s.box, ed.pi, ed.pj, ed.shift, sv, s.vel,
                                               wq, mu, d.rho, d.cs, alpha, 2.0, s.mass, expand,
                                               kappa)
    if kappa > 0:                # the taper is exercised: some receding edges below kappa c
        c_ij = 0.5 * (d.cs[ed.pi] + d.cs[ed.pj])
        assert np.count_nonzero((mu < 0) & (-mu < kappa * c_ij)) > 10
    assert np.count_nonzero(q) > 0.1 * ed.n_edges     # a random field is not smooth
    np.testing.assert_allclose(q, q2, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(acc, a2, rtol=1e-10, atol=1e-12 * np.abs(acc).max())
    np.testing.assert_allclose(du, du2, rtol=1e-10, atol=1e-12 * np.abs(du).max())
    assert np.all(du >= 0)
    # conservation to round-off: momentum, and energy (heating = minus the forces' power)
    f = acc * s.mass[:, None]
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).sum()
    power = np.sum(f * s.vel)
    heat = np.sum(s.mass * du)
    assert power < 0
    assert abs(power + heat) < 1e-12 * heat


@pytest.mark.parametrize("kappa", [0.0, 0.005])
def test_expansion_term_is_quadratic_in_small_residuals(kappa):
    """limiter_expansion_scale: below kappa c the expansion term goes with the square of the
    residual, so a wave of half the amplitude gets a quarter of its q (twice the relative
    damping's reduction); without the taper (kappa = 0) half.  Velocities (a 1e-4 c sound
    wave on a perturbed lattice) and so every residual scale with the amplitude."""
    box = np.ones(3)
    pos = bcc_lattice((6, 6, 6), box)
    pos = (pos + 0.03 * np.random.default_rng(1).standard_normal(pos.shape)) % 1.0
    n = len(pos)
    tess = periodic_delaunay(pos, box)
    ed = delaunay_edges(tess)
    out = []
    for amp in (1e-4, 0.5e-4):
        vel = np.zeros((n, 3))
        vel[:, 0] = amp * np.sin(2 * np.pi * pos[:, 0])
        m = star_geometry(tess, pos, vel)
        gv = np.empty((n, 3, 3))
        KV.star_velocity_gradient(tess.tets, m.grad, vel, m.vstar, gv)
        wq, mu = np.empty(ed.n_edges), np.empty(ed.n_edges)
        KV.edge_limiter(pos, box, ed.pi, ed.pj, ed.shift, vel, gv, 1, 0.1, True, wq, mu)
        sv = np.ones(ed.n_edges)
        acc, du, q = np.zeros((n, 3)), np.zeros(n), np.empty(ed.n_edges)
        KV.limited_edge_viscosity(pos, box, ed.pi, ed.pj, ed.shift, sv, vel, wq, mu,
                                  np.ones(n), np.ones(n), np.ones(n), 2.0, 3.0, kappa,
                                  np.ones(n), acc, du, q)
        out.append((mu, q))
    (mu1, q1), (mu2, q2) = out
    rec = mu1 < 0
    assert np.count_nonzero(rec) > 50 and np.all(-mu1[rec] < 0.005)
    np.testing.assert_allclose(mu2[rec], 0.5 * mu1[rec], rtol=1e-9)
    np.testing.assert_allclose(q2[rec], (0.25 if kappa > 0 else 0.5) * q1[rec], rtol=1e-9)


@pytest.mark.parametrize("mode", ["csw", "vanleer"])
def test_limiter_vanishes_in_linear_compression(mode):
    """v = A x (uniform, anisotropic compression with shear) on a perturbed lattice in the
    inner part of a periodic box: every edge between inner particles gets no viscosity."""
    box = np.ones(3)
    pos = bcc_lattice((8, 8, 8), box)
    pos = (pos + 0.02 * np.random.default_rng(0).standard_normal(pos.shape)) % 1.0
    A = np.array([[-1.0, 0.3, 0.0], [0.1, -0.5, 0.2], [0.0, 0.4, -2.0]])
    vel = (pos - 0.5) @ A.T
    tess = periodic_delaunay(pos, box)
    m = star_geometry(tess, pos, vel)
    gv = np.empty((len(pos), 3, 3))
    KV.star_velocity_gradient(tess.tets, m.grad, vel, m.vstar, gv)
    inner = np.max(np.abs(pos - 0.5), axis=1) < 0.3      # stars away from the periodic seam
    np.testing.assert_allclose(gv[inner], np.broadcast_to(A, gv[inner].shape), atol=1e-12)
    ed = delaunay_edges(tess)
    wq, mu = np.empty(ed.n_edges), np.empty(ed.n_edges)
    KV.edge_limiter(pos, box, ed.pi, ed.pj, ed.shift, vel, gv, {"csw": 0, "vanleer": 1}[mode],
                    0.0, mode == "vanleer", wq, mu)
    both = inner[ed.pi] & inner[ed.pj]
    dx = pos[ed.pi] - pos[ed.pj] - ed.shift * box
    approaching = np.einsum("ij,ij->i", vel[ed.pi] - vel[ed.pj], dx) < 0
    assert np.count_nonzero(both & approaching) > 100
    q = wq * mu
    assert np.abs(q[both]).max() < 1e-10 * np.abs(mu[~both]).max() + 1e-14
    # the unlimited edge viscosity would act on all of them
    assert np.all(np.abs(dx[both & approaching]).sum(axis=1) > 0)


@pytest.mark.parametrize("method", ["dtfe", "sph"])
def test_edge_limited_in_both_schemes_conserves(random_state, method):
    """Through a scheme's evaluate: the viscosity's forces sum to zero and its heating equals
    minus their power (the difference to the inviscid evaluation)."""
    s = random_state
    d0 = scheme(method=method, viscosity="none").evaluate(s.copy())
    d1 = scheme(method=method, viscosity="edge_limited").evaluate(s.copy())
    f = (d1.acc - d0.acc) * s.mass[:, None]
    heat = np.sum(s.mass * (d1.dudt - d0.dudt))
    assert heat > 0
    assert np.abs(f.sum(axis=0)).max() < 1e-11 * np.abs(f).sum()
    assert abs(np.sum(f * s.vel) + heat) < 1e-11 * heat

