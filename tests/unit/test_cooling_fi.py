"""The fi cooling model (Fi's per-element tables, dtfehydro/cooling/fi.py) and the pe_fi
heating, checked against an independent evaluation made here straight from the text files."""
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from dtfehydro import cli
from dtfehydro.analysis import thermo
from dtfehydro.config import ConfigError, config_from_dict
from dtfehydro.cooling import RadiativeModel
from dtfehydro.cooling import fi
from dtfehydro.core.registry import RegistryError

DATA = Path(str(resources.files("dtfehydro.cooling").joinpath("data", "fi")))
# Fi's 'solar' abundances by number relative to H (README of the tables, elements.f90)
SOLAR = {"H": 1.0, "He": 0.085, "C": 3.31e-4, "N": 8.3e-5, "O": 6.76e-4, "Ne": 1.2e-4,
         "Si": 3.55e-5, "Fe": 3.2e-5}


def _read(path, file_nodes=True):
    """(T nodes, L) of one file, via numpy.loadtxt; the full 160-row grid with missing rows
    as 10^-50, nodes taken from the file's own log T column where it has one (or, with
    ``file_nodes=False``, the nominal grid 1.00, 1.05, ...)."""
    with open(path) as f:
        n = int(f.readline())
    grid = 1.0 + 0.05 * np.arange(160)
    logL = np.full(160, -50.0)
    if n:
        a = np.loadtxt(path, skiprows=1, max_rows=n, ndmin=2)
        if file_nodes:
            grid[:n] = a[:, 0]
        logL[:n] = a[:, 1]
    return 10.0 ** grid, 10.0 ** logL


def independent_lambda(T, x_e=0.1, ab=SOLAR, file_nodes=False):
    out = np.zeros(np.shape(T))
    for e, a in ab.items():
        Te, Le = _read(DATA / f"{e}.cool", file_nodes)
        Th, Lh = _read(DATA / f"{e}.Hcool", file_nodes)
        out += a * (x_e * np.interp(T, Te, Le) + np.interp(T, Th, Lh))
    return out


def test_tables_ship_with_the_package():
    names = sorted(p.name for p in DATA.iterdir())
    assert len([n for n in names if n.endswith((".cool", ".Hcool"))]) == 16
    readme = (DATA / "README.md").read_text()
    assert "Apache License" in readme and "amusecode/amuse" in readme


@pytest.mark.parametrize("x_e", [0.1, 0.01, 0.5])
def test_rate_against_the_table_files(x_e):
    m = RadiativeModel(cooling="fi", x_e=x_e)
    rng = np.random.default_rng(5)
    T = np.concatenate([10 ** rng.uniform(0.5, 9.5, 4000), 10 ** (1.0 + 0.05 * np.arange(160)),
                        [3427.0, 1e4, 7932.0]])
    # on the nominal grid (log10 T = 1 + 0.05 k, the model's nodes) the two paths are the
    # same arithmetic in another order: round-off only
    np.testing.assert_allclose(m.lambda_cool(T), independent_lambda(T, x_e), rtol=1e-12, atol=0)
    # with the nodes read from the files' log T column, stored rounded (8.94999981574052 for
    # 8.95: up to 2e-7 in log T), the interpolant moves by slope x node shift: measured at most
    # 4.4e-6 relative on the steep hot-gas rows; 2e-5 bounds that and still catches any slip
    # of an index, an abundance or x_e (>= 1e-4 effects)
    np.testing.assert_allclose(m.lambda_cool(T), independent_lambda(T, x_e, file_nodes=True),
                               rtol=2e-5, atol=0)
    # and the module's own numpy reference (element by element) agrees with the kernel
    np.testing.assert_allclose(m.lambda_cool(T), fi.reference_lambda(T, x_e), rtol=1e-12)


def test_x_e_and_abundances_enter_as_in_the_formula():
    T = np.geomspace(20.0, 1e8, 300)
    l1 = RadiativeModel(cooling="fi", x_e=0.1).lambda_cool(T)
    l2 = RadiativeModel(cooling="fi", x_e=0.2).lambda_cool(T)
    electron = independent_lambda(T, 1.0) - independent_lambda(T, 0.0)
    np.testing.assert_allclose(l2 - l1, 0.1 * electron, rtol=1e-9, atol=1e-40)
    hhe = RadiativeModel(cooling="fi", abundances="h_he").lambda_cool(T)
    ab = {"H": 1.0, "He": 0.085}
    np.testing.assert_allclose(hhe, independent_lambda(T, 0.1, ab), rtol=1e-12, atol=0)
    assert np.all(hhe <= l1)
    with pytest.raises(RegistryError, match="abundance set"):
        RadiativeModel(cooling="fi", abundances="sun")


def test_fi_heating_law():
    m = RadiativeModel(cooling="fi")
    assert m.heating == "pe_fi"
    for T in (10.0, 2e4, 1e5):
        assert m.gamma_heat(0.3, T) == pytest.approx(1e-24 * 0.05 * 1.7 * math.exp(-(T / 2e4) ** 2),
                                                     rel=1e-14)
    assert m.gamma_heat(1.0, 2e4) == pytest.approx(8.5e-26 / math.e, rel=1e-14)


def test_equilibrium_at_the_seeds_density():
    """The issue's number: x_e = 0.1, eps = 0.05 (constant), G0 = 1.7 -> T_eq(0.3) ~ 3430 K.

    Measured: 3427.03 K.  T_eq solves Lambda(T) = Gamma / n_H, which involves only the tables
    and the heating constant (no unit conversion), so the independent evaluation above must
    give the same root to the root finder's precision (1e-14 in ln T); 1e-6 relative is
    far above that and far below any change of physics.  The issue's "~3430" is that value rounded to 3 digits (0.1%)."""
    m = RadiativeModel(cooling="fi", heating="pe_const")
    roots, floor = thermo.equilibrium_temperatures(m, 0.3)
    assert len(roots) == 1 and not floor
    g = 1e-24 * 0.05 * 1.7
    ref = math.exp(brentq(lambda lt: g - 0.3 * independent_lambda(math.exp(lt)),
                          math.log(1e3), math.log(6e3), xtol=1e-14))
    assert roots[0] == pytest.approx(ref, rel=1e-6)
    assert roots[0] == pytest.approx(3427.0, rel=1e-4)
    assert roots[0] == pytest.approx(3430.0, rel=2e-3)
    s = thermo.stability(m, 0.3, roots[0])
    assert s["unstable"] and s["dlnP_dlnn"] == pytest.approx(-2.14, abs=0.01)
    # the warm branch ends at n_H ~ 0.2 (T ~ 7900 K, P/k ~ 1700), the cold one starts near
    # 70 K (P/k ~ 85): the README of the tables
    r = [r for r in thermo.unstable_ranges(m, 1e-2, 1e3) if r["n_min"] < 0.3 < r["n_max"]][0]
    assert r["n_min"] == pytest.approx(0.200, abs=0.002)
    assert r["T_max"] == pytest.approx(7932, rel=2e-3)
    assert r["P_k_max"] == pytest.approx(1723, rel=2e-3)
    assert r["T_min"] == pytest.approx(70.7, rel=2e-3)
    assert r["P_k_min"] == pytest.approx(84.8, rel=2e-3)
    # with Fi's own heating law (exp(-(T/2e4)^2) in the efficiency): 3161.7 K, still unstable
    mf = RadiativeModel(cooling="fi")
    (rf,), _ = thermo.equilibrium_temperatures(mf, 0.3)
    assert rf == pytest.approx(3161.7, rel=1e-4)
    assert thermo.stability(mf, 0.3, rf)["unstable"]


def test_thermo_section_and_cli(tmp_path, capsys):
    cfg = config_from_dict({"run": {"t_end": 1.0}, "problem": {"type": "sod"},
                            "thermo": {"cooling": "fi", "x_e": 0.2, "abundances": "h_he"}})
    m = cfg.thermo.model(5.0 / 3.0)
    assert (m.cooling, m.heating, m.x_e, m.abundances) == ("fi", "pe_fi", 0.2, "h_he")
    with pytest.raises(ConfigError, match="abundances"):
        config_from_dict({"run": {"t_end": 1.0}, "problem": {"type": "sod"},
                          "thermo": {"cooling": "fi", "abundances": "sun"}})
    assert cli.main(["thermo", "--cooling", "fi", "--rows", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "T_eq = 3161.7 K" in out and "UNSTABLE" in out
    png = tmp_path / "thermo_fi.png"
    assert png.stat().st_size > 10_000
    assert cli.main(["thermo", "--cooling", "fi", "--heating", "pe_const", "--rows", "3"]) == 0
    assert "T_eq = 3427 K" in capsys.readouterr().out
