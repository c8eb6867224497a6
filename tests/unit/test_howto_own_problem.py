"""docs/howto-own-problem.md, followed at small N: the Kelvin-Helmholtz plugin module and the
IC-file route both run, `dtfehydro plot` makes the figures, and the physics is sane."""
import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dtfehydro.cli import main
from dtfehydro.problems import REGISTRY

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "kh"


@pytest.fixture
def kh_dir(tmp_path, monkeypatch):
    for f in ("kh.py", "kh.toml", "kh_file.toml", "make_kh_ic.py"):
        shutil.copy(EXAMPLE / f, tmp_path / f)
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    dict.pop(REGISTRY, "kh", None)


def _diag(run_dir):
    with open(run_dir / "diagnostics.csv", newline="") as f:
        return list(csv.DictReader(f))


def _check_physics(rows):
    p0 = np.array([float(rows[0][k]) for k in ("px", "py", "pz")])
    p1 = np.array([float(rows[-1][k]) for k in ("px", "py", "pz")])
    assert len(rows) == 7                               # the initial row and 6 steps
    # momentum to round-off (the scale: total |p| ~ 0.1, sum m|v| ~ 0.5)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-13)
    assert abs(float(rows[-1]["rel_e_err"])) < 1e-4
    # mean density (rho1 + rho2) / 2 = 1.5 in the box 1 x 1 x 2/12
    assert float(rows[-1]["mass"]) == pytest.approx(1.5 * 2 / 12, rel=1e-12)


def test_plugin_route_runs_and_plots(kh_dir, capsys):
    assert main(["init", "--problem", "kh.py"]) == 0
    deck = capsys.readouterr().out
    assert 't_end = 1.5' in deck and "# BCC cells across x and y" in deck
    rc = main(["-q", "run", "kh.toml", "--problem", "kh.py", "--set", "problem.n=12",
               "--set", "run.max_steps=6", "--output", "runs/kh"])
    assert rc == 0
    run = kh_dir / "runs" / "kh"
    _check_physics(_diag(run))
    snaps = sorted(run.glob("snapshot_*.h5"))
    assert main(["plot", str(snaps[-1]), str(run)]) == 0
    png = run / f"{snaps[-1].stem}_maps.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert (run / "diagnostics.png").stat().st_size > 10_000
    assert not (run / f"{snaps[-1].stem}_profile.png").exists()    # no exact solution
    # the deck's [problem] type resolves only with the module: a clear error without it
    dict.pop(REGISTRY, "kh", None)
    assert main(["check", "kh.toml"]) == 2
    assert "unknown problem 'kh'" in capsys.readouterr().err


def test_ic_file_route_runs(kh_dir):
    out = subprocess.run([sys.executable, "make_kh_ic.py", "--n", "12", "--out", "kh_ic.h5"],
                         capture_output=True, text=True, check=True)
    assert "wrote kh_ic.h5 (576 particles" in out.stdout
    assert main(["-q", "run", "kh_file.toml", "--set", "run.max_steps=6",
                 "--output", "runs/kh_file"]) == 0
    run = kh_dir / "runs" / "kh_file"
    _check_physics(_diag(run))
    assert 'type = "file"' in (run / "config.toml").read_text()
    assert main(["plot", str(sorted(run.glob("snapshot_*.h5"))[-1])]) == 0
    assert list(run.glob("*_maps.png"))


def test_bad_plugin_modules_are_bad_input(tmp_path, capsys):
    (tmp_path / "noparams.py").write_text("def make_ic(params, gamma):\n    pass\n")
    (tmp_path / "sod.py").write_text("PARAMS = {}\ndef make_ic(params, gamma):\n    pass\n")
    (tmp_path / "broken.py").write_text("import nonexistent_module_xyz\n")
    for name, msg in (("noparams.py", "needs PARAMS"), ("sod.py", "is a built-in problem"),
                      ("broken.py", "importing it failed"), ("missing.py", "no such problem")):
        assert main(["init", "--problem", str(tmp_path / name)]) == 2
        assert msg in capsys.readouterr().err


def test_entry_point_problems_are_found(monkeypatch, tmp_path):
    import importlib.metadata as md
    import types

    from dtfehydro.config import load_config
    from dtfehydro.problems.plugins import ProblemRegistry
    mod = types.ModuleType("fake_kh")
    mod.PARAMS = {"n": 4}
    mod.make_ic = lambda params, gamma: None

    class EP:
        name, value = "fake", "fake_kh"

        def load(self):
            return mod

    monkeypatch.setattr(md, "entry_points", lambda group: [EP()] if group ==
                        "dtfehydro.problems" else [])
    monkeypatch.setattr(ProblemRegistry, "_entry_points_loaded", False)
    monkeypatch.setattr(REGISTRY, "_entry_points_loaded", False, raising=False)
    try:
        (tmp_path / "d.toml").write_text('[run]\nt_end = 1.0\n[problem]\ntype = "fake"\nn = 6\n')
        cfg = load_config(tmp_path / "d.toml")
        assert cfg.problem.type == "fake" and cfg.problem.params == {"n": 6}
    finally:
        dict.pop(REGISTRY, "fake", None)
        REGISTRY._entry_points_loaded = False
