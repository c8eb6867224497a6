"""Exact solutions: Riemann (Toro), Sedov-Taylor, Gresho."""
import numpy as np
import pytest

from dtfehydro.analysis.exact import (gresho, riemann_exact, sedov_radius, sedov_similarity,
                                      sedov_taylor, sedov_xi0, star_state)

SOD = (1.0, 0.0, 1.0, 0.125, 0.0, 0.1)


@pytest.mark.parametrize("gamma, p_star, u_star", [(5 / 3, 0.29395, 0.84119),
                                                    (1.4, 0.30313, 0.92745)])
def test_sod_star_state(gamma, p_star, u_star):
    p, u = star_state(*SOD, gamma)
    assert p == pytest.approx(p_star, abs=1e-5)
    assert u == pytest.approx(u_star, abs=1e-5)


@pytest.mark.parametrize("case, p_star, u_star", [
    # Toro table 4.3 (gamma = 1.4): tests 2-5
    ((1.0, -2.0, 0.4, 1.0, 2.0, 0.4), 0.00189, 0.0),            # 123 problem, two rarefactions
    ((1.0, 0.0, 1000.0, 1.0, 0.0, 0.01), 460.894, 19.5975),     # strong left blast
    ((1.0, 0.0, 0.01, 1.0, 0.0, 100.0), 46.0950, -6.19633),     # strong right blast
    ((5.99924, 19.5975, 460.894, 5.99242, -6.19633, 46.0950), 1691.64, 8.68975),  # two shocks
])
def test_toro_star_states(case, p_star, u_star):
    p, u = star_state(*case, 1.4)
    assert p == pytest.approx(p_star, rel=2e-4, abs=1e-5)
    assert u == pytest.approx(u_star, rel=2e-4, abs=1e-5)


def test_riemann_profile_satisfies_star_state_and_far_field():
    g = 5 / 3
    x = np.linspace(-1, 1, 2001)
    rho, u, p = riemann_exact(*SOD, g, x, 0.2)
    assert rho[0] == 1.0 and p[0] == 1.0 and u[0] == 0.0
    assert rho[-1] == 0.125 and p[-1] == 0.1 and u[-1] == 0.0
    p_s, u_s = star_state(*SOD, g)
    # the contact is at u* t; just left of it and just right of it, p = p*, u = u*
    for xc in (u_s * 0.2 - 0.02, u_s * 0.2 + 0.02):
        i = np.argmin(abs(x - xc))
        assert p[i] == pytest.approx(p_s, rel=1e-12)
        assert u[i] == pytest.approx(u_s, rel=1e-12)
    assert np.all(rho > 0) and np.all(p > 0)


def test_riemann_conserves_mass_momentum_energy():
    g = 1.4
    x = np.linspace(-1, 1, 400001)
    dx = x[1] - x[0]
    rho0, u0, p0 = riemann_exact(*SOD, g, x, 0.0)
    rho, u, p = riemann_exact(*SOD, g, x, 0.25)
    e0 = p0 / (g - 1) + 0.5 * rho0 * u0 ** 2
    e = p / (g - 1) + 0.5 * rho * u ** 2
    # no wave has reached the ends, so the integrals are conserved
    assert np.sum(rho) * dx == pytest.approx(np.sum(rho0) * dx, rel=1e-4)
    assert np.sum(e) * dx == pytest.approx(np.sum(e0) * dx, rel=1e-4)
    # momentum changes only by the pressure difference of the ends
    assert np.sum(rho * u) * dx == pytest.approx((1.0 - 0.1) * 0.25, rel=1e-3)


def test_riemann_mirror_symmetry():
    g = 5 / 3
    x = np.linspace(-0.7, 0.7, 301)
    rho, u, p = riemann_exact(*SOD, g, x, 0.2, x0=0.1)
    rho_m, u_m, p_m = riemann_exact(0.125, 0.0, 0.1, 1.0, 0.0, 1.0, g, 0.2 - x, 0.2, x0=0.1)
    np.testing.assert_allclose(rho_m, rho, rtol=1e-12)
    np.testing.assert_allclose(u_m, -u, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(p_m, p, rtol=1e-12)


def test_riemann_galilean_invariance():
    g = 1.4
    x = np.linspace(-1, 1, 501)
    w = 0.3
    rho, u, p = riemann_exact(*SOD, g, x, 0.2)
    rho2, u2, p2 = riemann_exact(1.0, w, 1.0, 0.125, w, 0.1, g, x + w * 0.2, 0.2)
    np.testing.assert_allclose(rho2, rho, rtol=1e-10)
    np.testing.assert_allclose(u2, u + w, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(p2, p, rtol=1e-10)


def test_riemann_vacuum():
    g = 1.4
    with pytest.raises(ValueError, match="vacuum"):
        star_state(1.0, -10.0, 0.4, 1.0, 10.0, 0.4, g)
    x = np.linspace(-1, 1, 201)
    rho, u, p = riemann_exact(1.0, -10.0, 0.4, 1.0, 10.0, 0.4, g, x, 0.05)
    assert rho[100] == 0.0 and p[100] == 0.0
    assert np.all(rho >= 0) and np.all(p >= 0)
    # gas expanding into an initial vacuum on the right: front at u + 2c/(g-1)
    rho, u, p = riemann_exact(1.0, 0.0, 1.0, 0.0, 0.0, 0.0, g, x, 0.1)
    c = np.sqrt(g)
    front = 2 * c / (g - 1) * 0.1
    assert np.all(rho[x > front + 1e-9] == 0) and np.all(rho[x < front - 0.02] > 0)


def test_riemann_rejects_bad_input():
    with pytest.raises(ValueError):
        star_state(-1.0, 0, 1, 1, 0, 1, 1.4)
    with pytest.raises(ValueError):
        star_state(1.0, 0, 1, 1, 0, 1, 1.0)


def test_sedov_xi0():
    assert sedov_xi0(5 / 3) == pytest.approx(1.15167, abs=1e-4)
    # Landau & Lifshitz 1.033; Kamm & Timmes alpha = 0.851072 -> (1/alpha)^(1/5) = 1.03278
    assert sedov_xi0(1.4) == pytest.approx(1.03278, abs=1e-4)


@pytest.mark.parametrize("gamma", [1.2, 1.4, 5 / 3, 3.0])
def test_sedov_profile_mass_energy_and_jump(gamma):
    g = gamma
    xi, v, rho, p = sedov_similarity(g)
    assert np.all(np.diff(xi) > 0) and xi[-1] == 1.0
    # swept-up mass = rho0 4 pi R^3 / 3
    assert 3 * np.trapezoid(rho * xi ** 2, xi) == pytest.approx(1.0, rel=1e-5)
    # energy integral reproduces xi0
    e = 16 * np.pi / 25 * sedov_xi0(g) ** 5 * np.trapezoid((0.5 * rho * v ** 2 + p / (g - 1))
                                                            * xi ** 2, xi)
    assert e == pytest.approx(1.0, rel=1e-5)
    # strong-shock jump conditions
    assert rho[-1] == pytest.approx((g + 1) / (g - 1))
    assert v[-1] == pytest.approx(2 / (g + 1))
    assert p[-1] == pytest.approx(2 / (g + 1))


def test_sedov_taylor_dimensional():
    E, rho0, g, t = 2.0, 3.0, 5 / 3, 0.1
    R = sedov_radius(E, rho0, g, t)
    assert R == pytest.approx(1.15167 * (E * t * t / rho0) ** 0.2, rel=1e-4)
    r = np.linspace(0, 1.5 * R, 30001)
    rho, v, p = sedov_taylor(E, rho0, g, t, r)
    assert np.all(rho[r > R] == rho0) and np.all(v[r > R] == 0) and np.all(p[r > R] == 0)
    e = np.trapezoid((0.5 * rho * v ** 2 + p / (g - 1)) * 4 * np.pi * r ** 2, r)
    assert e == pytest.approx(E, rel=2e-3)
    m = np.trapezoid(rho * 4 * np.pi * r ** 2, r)
    assert m == pytest.approx(rho0 * 4 * np.pi * (1.5 * R) ** 3 / 3, rel=2e-3)
    assert np.all(np.isfinite(rho)) and np.all(np.isfinite(p)) and p[0] > 0


def test_sedov_rejects_singular_gamma():
    with pytest.raises(ValueError):
        sedov_xi0(2.0)


def test_gresho_profile_continuous_and_balanced():
    eps = 1e-9
    for r0 in (0.2, 0.4):
        v_a, p_a = gresho(np.array([r0 - eps]))
        v_b, p_b = gresho(np.array([r0 + eps]))
        assert v_a[0] == pytest.approx(v_b[0], abs=1e-7)
        assert p_a[0] == pytest.approx(p_b[0], abs=1e-7)
    v, p = gresho(np.array([0.0, 0.1, 0.2, 0.3, 0.5]))
    np.testing.assert_allclose(v, [0.0, 0.5, 1.0, 0.5, 0.0])
    assert p[-1] == pytest.approx(3 + 4 * np.log(2))
    # radial balance dp/dr = rho v^2 / r
    r = np.linspace(0.01, 0.6, 5901)
    v, p = gresho(r)
    dpdr = np.gradient(p, r)
    inside = (np.abs(r - 0.2) > 0.002) & (np.abs(r - 0.4) > 0.002)
    np.testing.assert_allclose(dpdr[inside], (v ** 2 / r)[inside], atol=2e-3)
