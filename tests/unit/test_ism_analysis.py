"""dtfehydro.analysis.ism on constructed inputs with known answers."""
import numpy as np
import pytest

from dtfehydro.analysis.ism import T_COLD, T_WARM, cold_clumps, density_pdf, phase_fractions


def test_phase_fractions_of_a_known_mix():
    T = np.array([50.0, 100.0, 1000.0, 8000.0, 1e4])
    m = np.array([1.0, 1.0, 2.0, 3.0, 3.0])
    v = np.array([0.1, 0.1, 0.8, 4.0, 5.0])
    f = phase_fractions(T, m, v)
    assert f["mass_cold"] == pytest.approx(0.2) and f["mass_unstable"] == pytest.approx(0.2)
    assert f["mass_warm"] == pytest.approx(0.6)
    assert f["volume_cold"] == pytest.approx(0.02) and f["volume_warm"] == pytest.approx(0.9)
    assert T_COLD < T_WARM


def test_cold_clumps_are_found_across_the_periodic_boundary():
    rng = np.random.default_rng(3)
    box = np.array([1.0, 1.0, 1.0])
    n_bg = 4000
    bg = rng.random((n_bg, 3))
    # two tight cold groups: one in the middle (30 particles), one straddling the x = 0 face
    a = 0.5 + 0.004 * rng.standard_normal((30, 3))
    b = np.mod(np.array([0.0, 0.3, 0.7]) + 0.004 * rng.standard_normal((50, 3)), 1.0)
    pos = np.concatenate([bg, a, b])
    T = np.concatenate([np.full(n_bg, 8000.0), np.full(80, 50.0)])
    m = np.concatenate([np.ones(n_bg), np.full(30, 2.0), np.full(50, 3.0)])
    masses = cold_clumps(pos, box, T, m)
    assert masses.tolist() == [150.0, 60.0]
    # warm particles never join, and a group below min_members is not a clump
    assert cold_clumps(pos, box, T, m, min_members=40).tolist() == [150.0]
    assert cold_clumps(pos, box, np.full(pos.shape[0], 8000.0), m).size == 0


def test_density_pdf_is_normalised():
    rng = np.random.default_rng(1)
    n = 10 ** rng.uniform(-1, 2, 5000)
    x, y = density_pdf(n, np.ones(n.size))
    assert np.sum(y * np.diff(np.linspace(-3, 4, 57))) == pytest.approx(1.0)
    # uniform in log n between -1 and 2: 1/3 per dex inside, 0 outside
    inside = (x > -0.9) & (x < 1.9)
    assert np.allclose(y[inside], 1 / 3, rtol=0.2) and np.all(y[(x < -1.2) | (x > 2.2)] == 0)


def test_two_phase_test_of_the_reference_problem():
    from dtfehydro.analysis.ism import TWO_PHASE, two_phase
    row = {"mass_below_1000": 0.3, "volume_warm": 0.5, "contrast": 1e3}
    assert two_phase(row)
    for k in TWO_PHASE:
        assert not two_phase({**row, k: 0.99 * row[k]})
