"""problems/ism_small.toml in both modes (slow): the thermally unstable gas cools onto the
unstable equilibrium (fi cooling + pe_fi heating: 3162 K at n_H = 0.3) and separates into a
warm and a cold phase by 15 Myr; energy is accounted for."""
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


# minima at 15 Myr (mass below 1000 K, volume above 5000 K, rho_max/rho_min), under the
# measured values (docs/ism.md): the instability's growth from glass noise is not bitwise
# portable across tessellation backends and thread counts, and rho_max/rho_min (a few densest
# particles) depends on the output schedule, which cuts the time steps: with the default
# edge_limited viscosity the DTFE main job ends at 2.3e3 with the deck's 0.5 Myr outputs
# (docs/ism.md) and at 0.93e3 with this test's 5 Myr outputs
LIMITS = {"dtfe": (0.4, 0.5, 300.0), "sph": (0.3, 0.35, 10.0)}


@pytest.mark.parametrize("mode_id,mode", [("dtfe", []),
                                          ("sph", ["hydro.method=sph", "viscosity.model=sph"])],
                         ids=["dtfe", "sph"])
def test_ism_small_separates_into_two_phases(mode_id, mode, tmp_path):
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
    # cooled from 1e4 K onto the unstable branch within 5 Myr (fi + pe_fi: T_eq(0.3 cm^-3) =
    # 3162 K; measured medians at 8k: 3187 K DTFE, 3005 K SPH) ...
    assert 2500 < s5["T_median"] < 3600 and s5["mass_below_1000"] < 0.3
    # ... and then the instability spreads temperatures and densities apart
    assert _spread(snaps[15.0]) > 1.5 * _spread(snaps[5.0])
    assert s15["rho_max"] > s5["rho_max"] and s15["rho_min"] < s5["rho_min"]
    # two phases by 15 Myr (docs/ism.md), measured at 8k: DTFE 0.48 of the mass below 1000 K,
    # 0.69 of the volume above 5000 K, contrast 0.9e3-2.3e3; SPH (slower to condense) 0.39,
    # 0.46, 23
    lim = LIMITS[mode_id]
    assert s15["mass_below_1000"] >= lim[0] and s15["volume_warm"] >= lim[1]
    assert s15["contrast"] >= lim[2]
    assert 6000 < s15["T_median_warm"] < 9000
    with open(out / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    err = np.array([float(r["rel_e_err"]) for r in rows])
    assert np.all(np.isfinite(err)) and np.max(np.abs(err)) < 1e-3
    # most of the initial heat radiated (measured 0.67 DTFE at 15 Myr: the warm phase keeps
    # ~7600 K, the cold ~20-100 K)
    assert 0.5 * float(rows[0]["e_th"]) < float(rows[-1]["e_rad"]) < float(rows[0]["e_th"])
