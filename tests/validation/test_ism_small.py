"""problems/ism_small.toml in both modes (slow): the thermally unstable gas cools onto the
unstable equilibrium and starts to separate into phases; energy is accounted for."""
import contextlib
import csv
import io
from pathlib import Path

import numpy as np
import pytest

from dtfehydro.analysis.ism import snapshot_phases, summary
from dtfehydro.cli import main
from dtfehydro.io.snapshot import read_snapshot

pytestmark = pytest.mark.slow
DECK = Path(__file__).resolve().parents[2] / "problems" / "ism_small.toml"


def _spread(snap):
    T = snapshot_phases(snap)["T"]
    lo, hi = np.percentile(np.log10(T), [10, 90])
    return hi - lo


@pytest.mark.parametrize("mode", [[], ["hydro.method=sph", "viscosity.model=sph"]],
                         ids=["dtfe", "sph"])
def test_ism_small_moves_towards_two_phases(mode, tmp_path):
    out = tmp_path / "run"
    args = ["-q", "run", str(DECK), "--output", str(out), "--set", "output.snapshot_dt='5 Myr'"]
    for s in mode:
        args += ["--set", s]
    with contextlib.redirect_stderr(io.StringIO()):
        assert main(args) == 0
    snaps = {round(read_snapshot(p)["time"], 6): read_snapshot(p)
             for p in sorted(out.glob("snapshot_*.h5"))}
    assert sorted(snaps) == [0.0, 5.0, 10.0, 15.0]
    s5, s15 = summary(snaps[5.0]), summary(snaps[15.0])
    # cooled from 1e4 K onto the unstable branch within 5 Myr (T_eq(0.3 cm^-3) = 451 K) ...
    assert s5["mass_warm"] < 0.01 and 300 < s5["T_median"] < 600
    # ... and then the instability spreads temperatures and densities apart
    assert _spread(snaps[15.0]) > 1.5 * _spread(snaps[5.0])
    assert s15["rho_max"] > s5["rho_max"] and s15["rho_min"] < s5["rho_min"]
    assert s15["mass_cold"] >= s5["mass_cold"]
    with open(out / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    err = np.array([float(r["rel_e_err"]) for r in rows])
    assert np.all(np.isfinite(err)) and np.max(np.abs(err)) < 1e-3
    assert float(rows[-1]["e_rad"]) > 0.9 * float(rows[0]["e_th"])   # nearly all radiated
