"""Hydrostatic square and Kelvin-Helmholtz growth at small N (marked slow: `python -m pytest
-m slow`), through the measurement functions of benchmarks/validation_sqkh.py, which writes
the numbers and figures of docs/validation_sqkh.md."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
V = pytest.importorskip("validation_sqkh")

pytestmark = pytest.mark.slow


def test_square_keeps_its_shape_in_dtfe_mode():
    """n = 8 (448 particles), t = 1 (two sound crossings of the square): the square keeps
    its particles and its corners, the density inside stays 4, nothing much moves."""
    r = V.square(8, t_end=1.0)
    assert r["frac_left"] < 0.02 and r["frac_intruders"] < 0.02
    assert r["corner_kept"] > 0.9
    assert abs(r["rho_core_median"] / 4 - 1) < 0.02 and r["rho_core_scatter"] < 0.05
    assert r["v_rms_final"] < 0.02                  # c_s = 1.02 inside, 2.04 outside
    assert abs(r["energy_drift"]) < 1e-4


def test_kh_mode_grows_in_dtfe_mode():
    """n = 24 (5376 particles, 4 cells thick), t = 1.5: the seeded mode grows at most of the
    reference's rate (measured M(1.5) = 0.078, half the reference's 0.148, and d ln M/dt = 1.88
    against 2.59 with the default, the Balsara factor on; 0.018 and 1.18 before it, 2 cells
    thick; docs/validation_sqkh.md)."""
    r = V.kh(24)
    assert r["M_1.5"] > 0.05
    assert r["growth_rate"] > 1.5
    assert abs(r["energy_drift"]) < 1e-4
