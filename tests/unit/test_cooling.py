"""Radiative cooling / heating (dtfehydro/cooling/, kernels/cooling.py, analysis/thermo.py)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from dtfehydro import cli
from dtfehydro.analysis import thermo
from dtfehydro.cooling import (K_B, M_H, SEC_PER_MYR, RadiativeError, RadiativeModel,
                               X_DEFAULT, MU_DEFAULT)
from dtfehydro.kernels import cooling as KC
from dtfehydro.core.registry import RegistryError
from dtfehydro.core.units import UnitSystem

from . import twins

GI97 = RadiativeModel(cooling="gi97", heating="pe_const")
KI02 = RadiativeModel(cooling="ki02")
FI = RadiativeModel(cooling="fi")                           # with its pairing, pe_fi
FI_CONST = RadiativeModel(cooling="fi", heating="pe_const")
MODELS = {"gi97+pe_const": GI97, "ki02": KI02, "fi+pe_fi": FI}


def _args(m):
    return (m.icool, m.iheat, float(m.gi97_exponent), m.table, m.G0, m.x_e, m.nH_per_rho, m.T_per_u,
            m.u_floor, m.dl_max, m.dl_min, m.eta, m.max_evals)


# -- composition, conversions, rates -----------------------------------------------------------

def test_composition_and_conversions():
    y = 0.085
    assert X_DEFAULT == pytest.approx(1 / (1 + 4 * y)) and X_DEFAULT == pytest.approx(0.7463, abs=1e-4)
    assert MU_DEFAULT == pytest.approx((1 + 4 * y) / (1 + y)) and MU_DEFAULT == pytest.approx(1.2350, abs=1e-4)
    m = GI97
    assert m.heating == "pe_const" and KI02.heating == "ki02"
    # P/k = rho T / (mu m_H) = n_tot T = (1 + y) n_H T for this composition
    n, T = 0.3, 1e4
    assert m.pressure_over_k(n, T) == pytest.approx((1 + y) * n * T, rel=1e-12)
    assert m.pressure_over_k(n, T) == pytest.approx(m.rho_of_nH(n) * T / (m.mu * M_H), rel=1e-12)
    u = m.u_of_T(T)
    assert u == pytest.approx(K_B * T / ((m.gamma - 1) * m.mu * M_H), rel=1e-12)
    assert m.temperature(u) == pytest.approx(T, rel=1e-14)
    assert m.n_H(m.rho_of_nH(n)) == pytest.approx(n, rel=1e-14)


def test_rates_known_values():
    lt = 4.0
    expect = 1e-21 * (10 ** (-0.1 - 1.88 * (5.23 - lt) ** 4) + 10 ** -3.24)
    assert GI97.lambda_cool(1e4) == pytest.approx(expect, rel=1e-13)
    assert GI97.lambda_cool(1e7) == pytest.approx(10 ** -22.7, rel=1e-14)
    T = 300.0
    assert KI02.lambda_cool(T) == pytest.approx(
        2e-26 * (1e7 * math.exp(-1.184e5 / 1300) + 1.4e-2 * math.sqrt(T) * math.exp(-92 / T)),
        rel=1e-13)
    assert GI97.gamma_heat(1.0, 100.0) == pytest.approx(8.5e-26, rel=1e-14)   # 1e-24*0.05*1.7
    assert KI02.gamma_heat(1.0, 100.0) == 2e-26
    bt = RadiativeModel(cooling="gi97", heating="pe_bt94")
    x = 1.7 * math.sqrt(100.0) / (0.1 * 1.0)
    eps = 4.87e-2 / (1 + 4e-3 * x ** 0.73) + 3.65e-2 * (1e-2) ** 0.7 / (1 + 2e-4 * x)
    assert bt.gamma_heat(1.0, 100.0) == pytest.approx(1e-24 * eps * 1.7, rel=1e-13)
    p3 = RadiativeModel(cooling="gi97", gi97_exponent=3)
    assert p3.lambda_cool(1e4) == pytest.approx(GI97.lambda_cool(1e4), rel=1e-14)
    assert p3.lambda_cool(300.0) < GI97.lambda_cool(300.0) * 0.9 or \
        p3.lambda_cool(300.0) > GI97.lambda_cool(300.0) * 1.1
    assert RadiativeModel(cooling="none").lambda_cool(1e4) == 0.0


def test_rate_kernels_match_twins():
    rng = np.random.default_rng(1)
    T = 10 ** rng.uniform(0.5, 8.0, 500)
    n = 10 ** rng.uniform(-3, 4, 500)
    out = np.empty_like(T)
    for icool in (0, 1, 2):
        for p in (2.0, 3.0):
            KC.lambda_cool(T, icool, p, FI.table, out)
            np.testing.assert_allclose(out, twins.lambda_cool(T, icool, p), rtol=1e-13, atol=0)
    KC.lambda_cool(T, 3, 2.0, FI.table, out)
    np.testing.assert_allclose(out, twins.lambda_cool(T, 3, 2.0, FI.table), rtol=1e-12, atol=0)
    for iheat in (0, 1, 2, 3, 4):
        KC.gamma_heat(n, T, iheat, 1.7, 0.1, out)
        np.testing.assert_allclose(out, twins.gamma_heat(n, T, iheat, 1.7, 0.1), rtol=1e-13,
                                   atol=0)


def test_dudt_rad_and_cooling_time():
    m = GI97
    n, T = 0.3, 1e4
    rho, u = m.rho_of_nH(n), m.u_of_T(T)
    lam, gam = m.lambda_cool(T), m.gamma_heat(n, T)
    assert m.dudt_rad(rho, u) == pytest.approx((n * gam - n * n * lam) / rho, rel=1e-13)
    # rho u = 3/2 n_tot k T; t_cool (cooling alone) at n_H = 0.3, T = 1e4 K is ~0.39 Myr
    assert m.t_cool(n, T) == pytest.approx(1.5 * 1.085 * n * K_B * T / (n * n * lam), rel=1e-12)
    assert m.t_cool(n, T) / SEC_PER_MYR == pytest.approx(0.386, abs=0.002)
    assert m.t_net(n, T) > m.t_cool(n, T)
    assert math.isinf(RadiativeModel(cooling="none").t_cool(n, T))


def test_model_errors():
    with pytest.raises(RegistryError, match="did you mean 'gi97'"):
        RadiativeModel(cooling="gi79")
    with pytest.raises(RegistryError, match="heating"):
        RadiativeModel(heating="pe")
    with pytest.raises(ValueError, match="G0"):
        RadiativeModel(G0=0.0)
    with pytest.raises(ValueError, match="T_floor"):
        RadiativeModel(T_floor=-1.0)
    with pytest.raises(ValueError, match="unknown cooling parameter"):
        RadiativeModel.from_mapping({"cooling": "gi97", "G_0": 1.7})
    assert RadiativeModel.from_mapping({"cooling": "ki02", "T_floor": 20.0}).T_floor == 20.0
    with pytest.raises(ValueError, match="rho"):
        GI97.update_u(np.ones(2), np.array([1.0, 0.0]), np.zeros(2), 1.0)


# -- the implicit update ---------------------------------------------------------------------

def _reference(m, rho, u0, h, dt):
    """solve_ivp (Radau, tight tolerances) of du/dt = h + du/dt|_rad, floor absorbing."""
    uf = m.u_floor

    def f(t, y):
        uu = y[0]
        if uu <= uf:
            r = h + float(m.dudt_rad(rho, uf))
            return [max(r, 0.0)]
        return [h + float(m.dudt_rad(rho, uu))]
    sol = solve_ivp(f, (0.0, dt), [u0], method="Radau", rtol=1e-10, atol=1e-8 * uf)
    assert sol.success
    return max(sol.y[0, -1], uf)


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("n", [0.3, 3.0, 30.0])
@pytest.mark.parametrize("T", [1e2, 1e4, 1e6])
def test_cooling_box_against_solve_ivp(name, n, T):
    m = MODELS[name]
    rho, u0 = float(m.rho_of_nH(n)), float(m.u_of_T(T))
    tc = float(m.t_net(n, T))
    for frac in (1e-2, 1.0, 1e2):           # dt << t_cool, ~, >>
        dt = frac * tc
        ref = _reference(m, rho, u0, 0.0, dt)
        got, rad = m.update_u(u0, rho, 0.0, dt)
        assert got == pytest.approx(ref, rel=3e-4), (frac, m.temperature(got), m.temperature(ref))
        assert rad == pytest.approx(u0 - got, rel=1e-12, abs=1e-12 * u0)
        # the change itself is accurate, not only u
        assert abs((got - u0) - (ref - u0)) <= 1e-3 * abs(ref - u0) + 1e-9 * u0


@pytest.mark.parametrize("name", list(MODELS))
def test_cooling_box_with_hydro_term(name):
    m = MODELS[name]
    for n, T, hfac in ((0.3, 1e4, 0.5), (3.0, 1e3, -0.3), (30.0, 100.0, 2.0)):
        rho, u0 = float(m.rho_of_nH(n)), float(m.u_of_T(T))
        tc = float(m.t_net(n, T))
        h = hfac * u0 / tc
        for frac in (0.1, 10.0):
            ref = _reference(m, rho, u0, h, frac * tc)
            got, rad = m.update_u(u0, rho, h, frac * tc)
            assert got == pytest.approx(ref, rel=3e-4)
            assert rad == pytest.approx(u0 + h * frac * tc - got, rel=1e-12, abs=1e-12 * u0)


def _equilibria(m, rho, h):
    """All roots in u of h + du/dt|_rad(u) above the floor (fine scan + brentq)."""
    u = m.u_of_T(np.geomspace(m.T_floor, 1e8, 20001))
    f = h + m.dudt_rad(np.full(u.shape, rho), u)
    idx = np.nonzero(f[:-1] * f[1:] < 0)[0]
    return [brentq(lambda x: h + float(m.dudt_rad(rho, x)), u[i], u[i + 1], xtol=1e-14 * u[i])
            for i in idx]


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("h_sign", [0.0, 1.0, -1.0])
def test_monotone_approach_without_overshoot(name, h_sign):
    m = MODELS[name]
    n = 0.3 if name == "ki02" else 3.0
    rho = float(m.rho_of_nH(n))
    T_eq0 = thermo.equilibrium_temperatures(m, n)[0][0]
    h = h_sign * 0.2 * float(m.u_of_T(T_eq0)) / float(m.t_cool(n, T_eq0))
    roots = _equilibria(m, rho, h)
    for T0 in (3e1, 1e6) if name == "gi97+pe_const" else (3e1, 3e4):
        u0 = float(m.u_of_T(T0))
        s = np.sign(h + float(m.dudt_rad(rho, u0)))
        # the first equilibrium in the direction of motion
        ahead = [r for r in roots if (r - u0) * s > 0]
        target = (min(ahead) if s > 0 else max(ahead)) if ahead else m.u_floor
        tc = float(m.t_net(n, m.temperature(target) * 1.5))
        for dt in (1e-3 * tc, 0.1 * tc, 10 * tc, 1e4 * tc):
            u, seq = u0, [u0]
            for _ in range(60):
                u, _ = m.update_u(u, rho, h, dt)
                seq.append(u)
            d = np.diff(seq) * s
            # monotone (to round-off: at the equilibrium the sign of the computed rate is
            # noise, and u may step back and forth by a few ulp)
            assert np.all(d >= -1e-13 * target), (T0, dt)
            assert np.all((np.array(seq) - target) * s <= 1e-12 * target), (T0, dt)  # no overshoot
            assert min(seq) >= m.u_floor
        u, _ = m.update_u(u0, rho, h, 1e6 * tc)
        assert u == pytest.approx(target, rel=1e-6)                   # reaches the equilibrium


def test_heating_only_is_exact():
    m = RadiativeModel(cooling="none", heating="pe_const")
    n = np.array([0.01, 0.3, 30.0])
    rho = m.rho_of_nH(n)
    u0 = m.u_of_T(np.array([20.0, 1e4, 1e6]))
    h = np.array([0.0, 1e-3, -1e-4])
    dt = 3e13
    got, rad = m.update_u(u0, rho, h, dt)
    rate = m.nH_per_rho * 8.5e-26 + h
    np.testing.assert_allclose(got, u0 + rate * dt, rtol=1e-9)
    np.testing.assert_allclose(rad, -(m.nH_per_rho * 8.5e-26) * dt, rtol=1e-6)
    # T-dependent heating alone (pe_bt94) against the ODE solver
    bt = RadiativeModel(cooling="none", heating="pe_bt94")
    for nn, T in ((0.3, 100.0), (30.0, 1e4)):
        r, u = float(bt.rho_of_nH(nn)), float(bt.u_of_T(T))
        dt = 10 * u / float(bt.dudt_rad(r, u))
        assert bt.update_u(u, r, 0.0, dt)[0] == pytest.approx(_reference(bt, r, u, 0.0, dt),
                                                               rel=3e-4)


def test_cooling_only_and_floor():
    m = RadiativeModel(cooling="gi97", heating="none", T_floor=10.0)
    n = 3.0
    rho, u0 = float(m.rho_of_nH(n)), float(m.u_of_T(1e4))
    tc = float(m.t_cool(n, 1e4))
    for dt in (0.03 * tc, 3 * tc):
        ref = _reference(m, rho, u0, 0.0, dt)
        assert m.update_u(u0, rho, 0.0, dt)[0] == pytest.approx(ref, rel=3e-4)
    # pure cooling ends at the floor, exactly, and stays there
    u, _ = m.update_u(u0, rho, 0.0, 1e6 * tc)
    assert u == m.u_floor
    assert m.update_u(u, rho, 0.0, 1e6 * tc)[0] == m.u_floor
    # strong adiabatic cooling from the hydro term: the floor holds, energy accounted
    u, rad = GI97.update_u(u0, rho, -100 * u0 / tc, tc)
    assert u == GI97.u_floor and rad == pytest.approx(u0 - 100 * u0 - u, rel=1e-12)
    # input below the floor is raised to it (and that counts as negative radiated energy)
    low = 0.1 * GI97.u_floor
    u, rad = GI97.update_u(low, GI97.rho_of_nH(100.0), 0.0, 1.0)
    assert u == GI97.u_floor and rad < 0
    # never below the floor, for any inputs
    rng = np.random.default_rng(3)
    N = 400
    uu = GI97.u_of_T(10 ** rng.uniform(0, 7, N))
    rr = GI97.rho_of_nH(10 ** rng.uniform(-2, 4, N))
    hh = rng.normal(0, 1, N) * uu / 1e12
    for dt in (1e9, 1e13, 1e16):
        out, _ = GI97.update_u(uu, rr, hh, dt)
        assert np.all(out >= GI97.u_floor) and np.all(np.isfinite(out))


def test_zero_dt_and_equilibrium_are_fixed_points():
    m = KI02
    n = 0.3
    T_eq = thermo.equilibrium_temperatures(m, n)[0][0]
    rho, u = float(m.rho_of_nH(n)), float(m.u_of_T(T_eq))
    assert m.update_u(u, rho, 0.0, 0.0)[0] == u
    got = m.update_u(u, rho, 0.0, 1e17)[0]
    assert got == pytest.approx(u, rel=1e-9)


def test_update_kernel_matches_twin_and_is_deterministic():
    rng = np.random.default_rng(7)
    N = 60
    for m in (GI97, KI02, RadiativeModel(cooling="gi97", heating="pe_bt94"), FI, FI_CONST):
        u = m.u_of_T(10 ** rng.uniform(0.5, 7, N))
        rho = m.rho_of_nH(10 ** rng.uniform(-2, 3, N))
        h = rng.normal(0, 1, N) * u / 1e13
        for dt in (1e10, 1e13, 1e15):
            out = np.empty(N)
            ev = np.empty(N, dtype=np.int64)
            bad = KC.update_u(u, rho, h, dt, *_args(m), out, ev)
            assert bad == 0
            u2, ev2 = twins.update_u(u, rho, h, dt, *_args(m))
            np.testing.assert_allclose(out, u2, rtol=1e-11, atol=0)
            assert np.mean(ev == ev2) > 0.95
            # bitwise: a second call, and a permuted order, give identical bits
            again, _ = m.update_u(u, rho, h, dt)
            assert np.array_equal(again, out)
            perm = rng.permutation(N)
            p_out, _ = m.update_u(u[perm], rho[perm], h[perm], dt)
            assert np.array_equal(p_out, out[perm])


def test_evaluation_limit_raises():
    m = RadiativeModel(cooling="gi97", max_evals=10)
    with pytest.raises(RadiativeError, match="rate evaluations"):
        m.update_u(m.u_of_T(1e6), m.rho_of_nH(1.0), 0.0, 1e16)


def test_update_in_code_units():
    units = UnitSystem(length="1 pc", mass="1 solMass", time="1 Myr")
    m = GI97
    rho_cgs, u_cgs = m.rho_of_nH(np.array([0.3, 30.0])), m.u_of_T(np.array([1e4, 200.0]))
    h_cgs = np.array([1e-3, -1e-4])
    dt_s = 0.5 * SEC_PER_MYR
    ref, rad = m.update_u(u_cgs, rho_cgs, h_cgs, dt_s)
    fu, fr = units.cgs_factor("specific energy"), units.cgs_factor("density")
    fh, ft = units.cgs_factor("specific energy rate"), units.cgs_factor("time")
    got, rad_code = m.update_u_code(u_cgs / fu, rho_cgs / fr, h_cgs / fh, dt_s / ft, units)
    np.testing.assert_allclose(got * fu, ref, rtol=1e-9)
    np.testing.assert_allclose(rad_code * fu, rad, rtol=1e-6, atol=1e-9 * u_cgs.max())


# -- the equilibrium tool --------------------------------------------------------------------

def test_equilibrium_ki02():
    roots, floor = thermo.equilibrium_temperatures(KI02, 0.3)
    assert len(roots) == 1 and not floor
    assert roots[0] == pytest.approx(6724, rel=2e-3)
    s = thermo.stability(KI02, 0.3, roots[0])
    assert not s["unstable"] and s["dlnP_dlnn"] > 0.5
    (r,) = thermo.unstable_ranges(KI02, 1e-2, 1e3)
    assert 0.9 < r["n_min"] < 1.1 and 8.0 < r["n_max"] < 9.5      # ~1 < n_H < ~9
    assert 1.5e3 < r["P_k_min"] < 2e3 and 5e3 < r["P_k_max"] < 6e3
    # the root really is an equilibrium
    assert abs(float(KI02.net_volume_rate(0.3, roots[0]))) < 1e-9 * 0.3 * 2e-26


def test_equilibrium_gi97():
    roots, floor = thermo.equilibrium_temperatures(GI97, 0.3)
    assert len(roots) == 1 and not floor
    # hand: 10^(-3.24 - 0.17 (4 - log T)^2) = 8.5e-26 / (0.3 1e-21) -> T = 451.5 K
    d = math.sqrt((-3.24 - math.log10(8.5e-26 / 0.3 / 1e-21)) / 0.17)
    assert roots[0] == pytest.approx(10 ** (4 - d), rel=1e-6)
    assert roots[0] == pytest.approx(451.5, rel=1e-3)
    s = thermo.stability(GI97, 0.3, roots[0])
    assert s["unstable"] and s["dlnP_dlnn"] == pytest.approx(1 - 1 / (0.34 * d), rel=1e-3)
    assert s["dlnP_dlnn"] == pytest.approx(-1.19, abs=0.01)
    warm, _ = thermo.equilibrium_temperatures(GI97, 0.01)
    assert 1e4 < warm[0] < 1.7e4 and not thermo.stability(GI97, 0.01, warm[0])["unstable"]
    assert thermo.equilibrium_temperatures(GI97, 30.0) == ([], True)    # the floor holds it
    (r,) = thermo.unstable_ranges(GI97, 1e-2, 1e3)
    assert r["n_min"] < 0.3 < r["n_max"] and r["T_min"] < 12.0        # stable only near 10 K


def test_thermo_cli(tmp_path, capsys):
    assert cli.main(["thermo", "--cooling", "ki02", "--rows", "4", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "T_eq = 6723" in out and "t_cool" in out and "unstable" in out
    png = tmp_path / "thermo_ki02.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert cli.main(["thermo", "--cooling", "gi97", "--rows", "3", "--n", "0.3", "--T",
                     "1e4"]) == 0
    out = capsys.readouterr().out
    assert "T_eq = 451.47 K" in out and "UNSTABLE" in out
    assert cli.main(["thermo", "--cooling", "gi79"]) == 2
    assert cli.main(["thermo", "--n-min", "10", "--n-max", "1"]) == 2


def test_threaded_update_is_bitwise_the_serial_one(monkeypatch):
    """The radiative update runs in contiguous chunks on threads above PARALLEL_MIN particles
    per thread; particles are independent, so the result is bitwise the one-thread result."""
    import dtfehydro.cooling.models as C
    model = C.RadiativeModel("gi97")
    rng = np.random.default_rng(3)
    T = 10 ** rng.uniform(np.log10(50.0), np.log10(2e4), 5001)
    u, rho = model.u_of_T(T), np.full(T.size, float(model.rho_of_nH(0.3)))
    monkeypatch.setattr(C, "PARALLEL_MIN", 10 ** 9)
    ref = model.update_u(u, rho, 0.0, 3e12, return_evals=True)
    monkeypatch.setattr(C, "PARALLEL_MIN", 100)
    monkeypatch.setattr(C, "usable_cores", lambda: 3)
    par = model.update_u(u, rho, 0.0, 3e12, return_evals=True)
    for a, b in zip(ref, par):
        assert np.array_equal(a, b)
