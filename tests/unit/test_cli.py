"""CLI: exit codes, messages without tracebacks, and the wiring of each subcommand."""
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from dtfehydro import cli
import dtfehydro.config.core as config_mod
from dtfehydro.io.snapshot import read_snapshot, write_snapshot
from dtfehydro.core.state import ParticleState


def _make_ic(params, gamma, config=None):
    n = params["n"]
    return ParticleState(np.zeros((n, 3)), 0.0, 1.0, 1.0 / (gamma - 1), np.arange(n), 1.0)


FAKE = types.SimpleNamespace(__doc__="Fake.", PARAMS={"n": 4, "rho": 1.0}, make_ic=_make_ic)


@pytest.fixture
def fake(monkeypatch):
    monkeypatch.setattr(config_mod, "problem_registry", lambda: {"fake": FAKE})
    import dtfehydro.ics.deck as deck
    monkeypatch.setattr(deck, "problem_registry", lambda: {"fake": FAKE})
    calls = []

    class FakeSimulation:
        def __init__(self, config, state, outdir):
            calls.append((config, state, outdir))

        def run(self):
            calls.append("run")

    import dtfehydro.driver.simulation as simulation
    monkeypatch.setattr(simulation, "Simulation", FakeSimulation)
    return calls


GOOD = "[run]\nt_end = 1.0\n[problem]\ntype = 'fake'\n"


def run_module(args, cwd):
    env = dict(os.environ)
    env.pop("DTFEHYDRO_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "dtfehydro", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_bad_deck_exit_2_without_traceback(tmp_path):
    (tmp_path / "bad.toml").write_text(GOOD + "[hydr]\ngamma = 1.4\n")
    r = run_module(["check", "bad.toml"], tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("dtfehydro: error: bad.toml: unknown section [hydr] "
                               "(did you mean [hydro]?)")
    (tmp_path / "syntax.toml").write_text("[run\n")
    r = run_module(["check", "syntax.toml"], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "syntax.toml: TOML syntax error" in r.stderr
    r = run_module(["check", "missing.toml"], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "missing.toml" in r.stderr


def test_check_prints_resolved_toml(tmp_path, fake, capsys):
    (tmp_path / "d.toml").write_text(GOOD)
    assert cli.main(["check", str(tmp_path / "d.toml"), "--set", "problem.n=8"]) == 0
    out = capsys.readouterr().out
    import tomllib
    d = tomllib.loads(out)
    assert d["problem"] == {"type": "fake", "n": 8, "rho": 1.0}
    assert d["run"]["name"] == "d" and d["viscosity"]["model"] == "edge_limited"


def test_check_error_exit_2(tmp_path, fake, capsys):
    (tmp_path / "d.toml").write_text(GOOD)
    assert cli.main(["check", str(tmp_path / "d.toml"), "--set", "hydro.gama=1.4"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dtfehydro: error: ") and "did you mean 'gamma'" in err


def test_init(fake, capsys, tmp_path):
    assert cli.main(["init", "fake"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "fake.toml").write_text(text)
    cfg = config_mod.load_config(tmp_path / "fake.toml")
    assert cfg.problem.params == {"n": 4, "rho": 1.0}
    assert cli.main(["init", "fak"]) == 2
    assert "unknown problem 'fak' (did you mean 'fake'?)" in capsys.readouterr().err


def test_run_wiring(tmp_path, fake, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.toml").write_text(GOOD)
    assert cli.main(["run", "d.toml", "--set", "problem.n=6"]) == 0
    cfg, state, outdir = fake[0]
    assert fake[1] == "run"
    assert state.n == 6 and outdir == tmp_path / "runs" / "d"
    fake.clear()
    # --ic and --output: relative to the current directory
    s = ParticleState(np.ones((3, 3)), 0.0, 1.0, 1.0, np.arange(3), [1.0, 2.0, 3.0])
    write_snapshot(tmp_path / "ic.h5", s, {}, None, None)
    assert cli.main(["run", "d.toml", "--ic", "ic.h5", "--output", "out"]) == 0
    cfg, state, outdir = fake[0]
    assert cfg.ic.file == str(tmp_path / "ic.h5") and state.n == 3
    assert outdir == tmp_path / "out" and cfg.output.dir == str(tmp_path / "out")
    np.testing.assert_array_equal(state.box, [1.0, 2.0, 3.0])
    assert cli.main(["run", "d.toml", "--ic", "nothere.h5"]) == 2


def test_runtime_error_exit_1(tmp_path, fake, monkeypatch, capsys):
    class Boom:
        def __init__(self, *a):
            pass

        def run(self):
            raise RuntimeError("tessellation failed\nsecond line")

    monkeypatch.setitem(sys.modules, "dtfehydro.driver.simulation", types.SimpleNamespace(Simulation=Boom))
    monkeypatch.delenv("DTFEHYDRO_DEBUG", raising=False)
    (tmp_path / "d.toml").write_text(GOOD)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "d.toml"]) == 1
    err = capsys.readouterr().err
    assert "RuntimeError: tessellation failed" in err and "Traceback" not in err
    assert "second line" not in err
    monkeypatch.setenv("DTFEHYDRO_DEBUG", "1")
    assert cli.main(["run", "d.toml"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_info(tmp_path, capsys):
    s = ParticleState(np.random.default_rng(0).random((5, 3)), 0.0, 1.0, 2.0, np.arange(5), 1.0,
                      t=0.5, step=3)
    write_snapshot(tmp_path / "s.h5", s, {"Density": np.arange(5.0)},
                   {"run": {"name": "x", "t_end": 1.0}}, None)
    assert cli.main(["info", str(tmp_path / "s.h5")]) == 0
    out = capsys.readouterr().out
    assert "NumPart_Total" in out and "UnitLength_in_cm" in out and 't_end = 1.0' in out
    assert "rho" in out and "median" in out
    assert cli.main(["info", str(tmp_path / "none.h5")]) == 2


def test_glass_wiring(tmp_path, monkeypatch, capsys):
    seen = {}

    def make_glass(n, box, seed=0, steps=None):
        seen.update(n=n, box=box, seed=seed, steps=steps)
        s = ParticleState(np.random.default_rng(seed).random((n, 3)), 0.0, 1.0 / n, 1.0,
                          np.arange(n), box)
        return s, {"n": n, "scatter": 0.01, "power_lowk": {1: 0.1, 2: 0.2}}

    monkeypatch.setitem(sys.modules, "dtfehydro.ics.glass",
                        types.SimpleNamespace(make_glass=make_glass))
    out = tmp_path / "g.h5"
    assert cli.main(["glass", "--n", "16", "--box", "2", "--seed", "5", "--steps", "3",
                     "--out", str(out)]) == 0
    assert seen == {"n": 16, "box": 2.0, "seed": 5, "steps": 3}
    assert "scatter = 0.01" in capsys.readouterr().out
    d = read_snapshot(out)
    assert d["pos"].shape == (16, 3) and d["time"] == 0.0
    assert d["config"]["glass"]["seed"] == 5
    assert d["config"]["glass_stats"]["power_lowk"] == {"1": 0.1, "2": 0.2}


def test_bench_prints_the_table_and_writes_json(tmp_path, capsys):
    import json
    from dtfehydro.cli import main as cli_main
    out = tmp_path / "bench.json"
    assert cli_main(["bench", "--n", "500", "--reps", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tessellation" in text and "DTFE/SPH step" in text and "peak RSS" in text
    rows = json.loads(out.read_text())
    r = rows[0]
    for key in ("tessellation_s", "kernels_s", "density_s", "forces_s", "viscosity_s",
                "cooling_s", "snapshot_io_s",
                "step_s", "sph_step_s", "dtfe_over_sph", "peak_rss_mib",
                "tessellation_1thread_s", "tessellation_qhull_s"):
        assert r[key] > 0, key
    assert r["n_tets"] > 5 * r["N"]          # a 3D Delaunay has ~6.5 tetrahedra per point
