"""The Python API of docs/python-api.md: the example script runs, and its calls behave."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_example_script_runs(tmp_path):
    out = subprocess.run([sys.executable, "docs/examples/python_api.py", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "sod (SPH): t = " in out.stdout and (tmp_path / "arrays.h5").exists()


def test_from_arrays_runs_conserves_and_checks_its_input():
    from dtfehydro import Simulation
    from dtfehydro.core.state import StateError
    rng = np.random.default_rng(3)
    pos = rng.random((300, 3))
    vel = 0.1 * rng.normal(size=(300, 3))
    sim = Simulation.from_arrays(pos, vel, 1.0 / 300, 1.0, 1.0, t_end=1.0,
                                 viscosity={"model": "edge"})
    p0 = sim.state.momentum().copy()
    rows = sim.advance(3)
    assert sim.state.step == 3 and len(rows) == 3
    assert np.allclose(sim.state.momentum(), p0, atol=1e-14)
    assert abs(rows[-1]["rel_e_err"]) < 1e-3
    assert sim.cfg.problem.type == "arrays" and sim.cfg.viscosity.model == "edge"
    bad = pos.copy()
    bad[7, 1] = np.nan
    with pytest.raises(StateError, match="index 7"):
        Simulation.from_arrays(bad, 0.0, 1.0 / 300, 1.0, 1.0, t_end=1.0).advance(1)


def test_from_deck_is_the_cli_path(tmp_path):
    from dtfehydro import Simulation, read_snapshot
    from dtfehydro.cli import main
    over = ["problem.n_x=16", "run.max_steps=4"]
    sim = Simulation.from_deck(ROOT / "problems" / "sod.toml", over, outdir=tmp_path / "py")
    sim.run()
    args = ["-q", "run", str(ROOT / "problems" / "sod.toml"), "--output", str(tmp_path / "cli")]
    for o in over:
        args += ["--set", o]
    assert main(args) == 0
    a = read_snapshot(sorted((tmp_path / "py").glob("snapshot_*.h5"))[-1])
    b = read_snapshot(sorted((tmp_path / "cli").glob("snapshot_*.h5"))[-1])
    for k in ("pos", "vel", "u", "rho"):
        assert np.array_equal(a[k], b[k]), k
