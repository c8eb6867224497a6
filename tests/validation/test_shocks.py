"""Noh and Sod shock capturing of the edge_limited viscosity against SPH (slow)."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies" / "shocks"))
M = pytest.importorskip("measure")

pytestmark = pytest.mark.slow


def _noh(tmp_path, name, *sets):
    out = tmp_path / name
    args = [sys.executable, "-m", "dtfehydro.cli", "-q", "run", str(ROOT / "problems/noh.toml"),
            "--output", str(out), "--set", "problem.n=15", "--set", "output.snapshot_dt=0.6"]
    for s in sets:
        args += ["--set", s]
    subprocess.run(args, check=True)
    return M.noh(str(out))


def test_noh_edge_limited_beats_sph(tmp_path):
    """N = 6750 (n = 15 in the deck's box of side 2.5: the spacing of n = 12 in the former box
    of side 2): the limited edge viscosity forms the rho = 64 shock better than SPH mode and
    keeps the inflow moving at the exact speed (docs/shocks.md)."""
    el = _noh(tmp_path, "el", "viscosity.model=edge_limited")
    sph = _noh(tmp_path, "sph", "hydro.method=sph")
    assert el["plateau_rho"] > 30 and el["plateau_rho"] > 2 * sph["plateau_rho"]
    assert el["preshock_vr"] < -0.9
    assert abs(el["preshock_rho_over_exact"] - 1) < 0.2
