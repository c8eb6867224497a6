"""Radiative cooling and heating inside the hydro integrator ([thermo], the ism problem).

A uniform gas at rest on a BCC lattice has du/dt|_hydro = 0 exactly (DTFE and SPH), so every
particle must follow the one-zone solution du/dt = du/dt|_rad(u, rho): checked against an
independent scipy solve_ivp integration.  Total energy kinetic + thermal + radiated is
conserved; the [thermo] section is validated; the ism problem has the density and temperature
the deck asks for.
"""
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dtfehydro.config import ConfigError, load_config
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems import REGISTRY
from dtfehydro.problems._common import make_state
from dtfehydro.driver.simulation import Simulation

DECK = Path(__file__).resolve().parents[2] / "problems" / "ism_small.toml"
TINY = ["problem.n=512", "problem.glass_steps=20"]


def _uniform_lattice(cfg, n_cells=4):
    """BCC lattice with the ism problem's density and temperature (from its own make_ic)."""
    ref = REGISTRY["ism"].make_ic(cfg.problem.params, cfg.hydro.gamma, config=cfg)
    box = ref.box
    pos = bcc_lattice((n_cells,) * 3, box)
    n = pos.shape[0]
    rho = ref.mass.sum() / np.prod(box)
    return make_state(pos, np.zeros((n, 3)), np.full(n, rho * np.prod(box) / n),
                      np.full(n, ref.u[0]), box)


@pytest.mark.parametrize("method", ["dtfe", "sph"])
@pytest.mark.parametrize("cooling", ["gi97", "ki02"])
def test_uniform_gas_follows_the_one_zone_solution(method, cooling):
    over = TINY + [f"thermo.cooling={cooling}", "thermo.heating=auto", "run.t_end=6.0",
                   "run.dt_max=0.25", "output.snapshot_dt=0"]
    if method == "sph":
        over += ["hydro.method=sph", "viscosity.model=sph", "hydro.n_neighbours=40"]
    cfg = load_config(DECK, over)
    state = _uniform_lattice(cfg)
    sim = Simulation(cfg, state, None)
    model, units = sim.radiative, cfg.units
    fu, ft = units.cgs_factor("specific energy"), units.cgs_factor("time")
    u0 = float(state.u[0]) * fu
    times = []
    sim.on_step = lambda s: times.append((s.state.t, s.state.u.copy()))
    sim.run()
    # the scheme's own density (DTFE: exactly the mean on a BCC lattice; SPH: the kernel
    # estimate, uniform but a little off the mean)
    rho = sim.deriv.rho
    assert np.ptp(rho) <= 1e-12 * rho.max()
    if method == "dtfe":
        assert rho[0] == pytest.approx(state.mass.sum() / np.prod(state.box), rel=1e-12)
    rho_cgs = float(rho[0]) * units.cgs_factor("density")
    assert len(times) >= 20
    # the reference: one zone, stiff ODE solver, floor as in the model
    uf = float(model.u_floor)

    def f(t, y):
        return [float(model.dudt_rad(rho_cgs, max(y[0], uf))) if y[0] > uf else
                max(float(model.dudt_rad(rho_cgs, uf)), 0.0)]
    t_eval = [t * ft for t, _ in times]
    sol = solve_ivp(f, (0.0, t_eval[-1]), [u0], method="Radau", t_eval=t_eval, rtol=1e-10,
                    atol=1e-6 * uf)
    assert sol.success
    T_ref = model.temperature(sol.y[0])
    for (t, u), Tr in zip(times, T_ref):
        T = model.temperature(u * fu)
        assert np.ptp(T) <= 1e-9 * T.max(), "the lattice must stay uniform"
        assert T[0] == pytest.approx(Tr, rel=2e-3), (t, T[0], Tr)
    # the gas really cooled (gi97: to ~450 K; ki02 at n_H = 0.3: the warm branch ~ 7000 K)
    assert T_ref[-1] < 0.8e4
    # energy budget: kinetic + thermal + radiated is the initial thermal energy
    rad = sim.radiated_energy()
    assert rad > 0.2 * sim.e0
    assert abs(sim.diagnostics()["rel_e_err"]) < 1e-10


def test_energy_budget_of_a_cooling_glass_run():
    cfg = load_config(DECK, TINY + ["run.t_end='4 Myr'", "output.snapshot_dt=0"])
    state = REGISTRY["ism"].make_ic(cfg.problem.params, cfg.hydro.gamma, config=cfg)
    sim = Simulation(cfg, state, None)
    sim.run()
    d = sim.diagnostics()
    # most of the thermal energy has been radiated, and every erg is accounted for
    assert d["e_rad"] > 0.5 * sim.e0
    # (the KDK's own time-integration error, 1.3e-4 of E0 at this N = 512; 7e-6 at 8000)
    assert abs(d["rel_e_err"]) < 5e-4
    assert np.isclose(d["e_kin"] + d["e_th"] + d["e_rad"], sim.e0, rtol=5e-4)
    T = sim.radiative.temperature(sim.state.u * cfg.units.cgs_factor("specific energy"))
    assert T.min() >= cfg.thermo.T_floor


def test_ism_initial_conditions_have_the_asked_density_and_temperature():
    cfg = load_config(DECK, TINY)
    st = REGISTRY["ism"].make_ic(cfg.problem.params, cfg.hydro.gamma, config=cfg)
    model = cfg.thermo.model(cfg.hydro.gamma)
    u = cfg.units
    assert np.allclose(st.box, 300.0)                                       # 0.3 kpc in pc
    rho_cgs = st.mass.sum() / np.prod(st.box) * u.cgs_factor("density")
    assert model.n_H(rho_cgs) == pytest.approx(0.3, rel=1e-12)
    assert np.allclose(model.temperature(st.u * u.cgs_factor("specific energy")), 1e4,
                       rtol=1e-12)
    assert st.n == 512 and np.all(st.vel == 0)


@pytest.mark.parametrize("setting, words", [
    ("thermo.cooling=gi98", ["[thermo] cooling", "'gi97'"]),
    ("thermo.heatin=none", ["[thermo]", "unknown key 'heatin'", "'heating'"]),
    ("thermo.G0=-1", ["[thermo] G0", "positive"]),
    ("problem.n_H='0.3 km'", ["n_H", "number density"]),
    ("problem.T='1e4'", ["T", "temperature"]),
    ("thermo.T_floor='20 km'", ["[thermo] T_floor", "temperature"]),
])
def test_bad_thermo_and_ism_input(setting, words, tmp_path):
    from dtfehydro.cli import main
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["run", str(DECK), "--output", str(tmp_path / "r"), "--set", setting,
                   "--set", "problem.n=512", "--set", "problem.glass_steps=20"])
    assert rc == 2
    msg = err.getvalue()
    assert "Traceback" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_temperatures_with_units():
    assert load_config(DECK, ["thermo.T_floor='25 K'"]).thermo.T_floor == 25.0
    assert load_config(DECK, ["thermo.T_floor=25"]).thermo.T_floor == 25.0


def test_no_thermo_section_means_adiabatic():
    cfg = load_config(DECK, ["thermo.cooling=none", "thermo.heating=auto"])
    assert cfg.thermo.model(cfg.hydro.gamma) is None
    cfg = load_config(DECK, ["thermo.cooling=none"])          # heating only: a model
    assert cfg.thermo.model(cfg.hydro.gamma).heating == "pe_fi"
    from dtfehydro.config import config_from_dict
    assert config_from_dict({k: v for k, v in cfg.to_dict().items() if k != "thermo"}
                            ).thermo.model(5 / 3) is None        # no [thermo]: adiabatic
    cfg = load_config(DECK)
    m = cfg.thermo.model(cfg.hydro.gamma)
    assert (m.cooling, m.heating, m.x_e, m.abundances) == ("fi", "pe_fi", 0.1, "solar")
    with pytest.raises(ConfigError):
        load_config(DECK, ["thermo.X=1.5"])
