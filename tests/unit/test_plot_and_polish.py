"""`dtfehydro plot`, --version, restarting a finished run, `init` defaults, IC-only decks."""
from pathlib import Path

import numpy as np
import pytest

from dtfehydro.analysis import plot as P
from dtfehydro.cli import main
from dtfehydro.config import ConfigError, load_config
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.io.snapshot import write_snapshot
from dtfehydro.problems import REGISTRY
from dtfehydro.core.state import ParticleState

SOD = Path(__file__).resolve().parents[2] / "problems" / "sod.toml"


@pytest.fixture(scope="module")
def sod_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sod") / "sod"
    rc = main(["-q", "run", str(SOD), "--set", "problem.n_x=16", "--set", "run.t_end=0.02",
               "--set", "output.snapshot_dt=0.01", "--output", str(d)])
    assert rc == 0
    return d


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    from dtfehydro import __version__
    assert capsys.readouterr().out.strip() == f"dtfehydro {__version__}"


def test_restart_of_a_finished_run_says_so_and_extends(sod_run, capsys):
    n_rows = len((sod_run / "diagnostics.csv").read_text().splitlines())
    assert main(["restart", str(sod_run)]) == 0
    out = capsys.readouterr().out
    assert "is finished" in out and "--set run.t_end=0.04" in out
    assert len((sod_run / "diagnostics.csv").read_text().splitlines()) == n_rows   # no step


def test_init_uses_the_problem_t_end_and_comments_parameters(capsys, tmp_path):
    assert main(["init", "sod"]) == 0
    deck = capsys.readouterr().out
    assert "\nt_end = 0.2 " in deck and "\nsnapshot_dt = 0.02 " in deck
    assert "# left-state density" in deck and "# left-state BCC cells" in deck
    for name in REGISTRY:
        assert main(["init", name]) == 0
        path = tmp_path / f"{name}.toml"
        path.write_text(capsys.readouterr().out)
        cfg = load_config(path)            # every init deck is a valid deck
        assert cfg.run.t_end == pytest.approx(
            load_config(SOD.parent / f"{name}.toml").run.t_end)
    assert load_config(tmp_path / "sedov.toml").viscosity.model == "edge"


def test_ic_only_deck(tmp_path):
    (tmp_path / "ic.h5").write_bytes(b"")
    (tmp_path / "a.toml").write_text('[run]\nt_end = 1.0\n[ic]\nfile = "ic.h5"\n')
    cfg = load_config(tmp_path / "a.toml")
    assert cfg.problem.type == "file" and cfg.ic.file == str(tmp_path / "ic.h5")
    from dtfehydro.config import config_from_dict
    assert config_from_dict(cfg.to_dict()).problem.type == "file"    # snapshots, restarts
    (tmp_path / "b.toml").write_text('[run]\nt_end = 1.0\n')
    with pytest.raises(ConfigError, match=r"missing section \[problem\].*or an \[ic\] file"):
        load_config(tmp_path / "b.toml")


def test_plot_snapshot_and_diagnostics(sod_run, capsys):
    snap = sorted(sod_run.glob("snapshot_*.h5"))[-1]
    assert main(["plot", str(snap), str(sod_run), "--grid", "64"]) == 0
    out = capsys.readouterr().out
    import matplotlib.image as mpimg
    assert mpimg.imread(sod_run / f"{snap.stem}_maps.png").shape[1] > 800
    from dtfehydro.io.snapshot import read_snapshot
    s = read_snapshot(snap)
    imgs, ext, _, _ = P.maps(s, s["config"], grid=64)
    assert imgs["density"].shape == (8, 64) and ext == (0.0, 2.0, 0.0, 0.25)   # square pixels
    assert (sod_run / f"{snap.stem}_profile.png").is_file()
    assert (sod_run / "diagnostics.png").is_file()
    assert "wrote" in out
    assert main(["plot", str(snap), "--fields", "density,bogus"]) == 2
    assert main(["plot", str(sod_run / "nothing.h5")]) == 2


def test_maps_of_a_uniform_lattice(tmp_path):
    box = np.array([1.0, 1.0, 0.25])
    pos = bcc_lattice((8, 8, 2), box)
    n = len(pos)
    s = ParticleState(pos, 0.0, 2.0 * np.prod(box) / n, 1.0, np.arange(n), box)
    path = write_snapshot(tmp_path / "u.h5", s, {}, {"hydro": {"gamma": 5 / 3}}, None)
    from dtfehydro.io.snapshot import read_snapshot
    snap = read_snapshot(path)
    imgs, ext, nl, _ = P.maps(snap, snap["config"], grid=32)
    np.testing.assert_allclose(imgs["density"], 2.0, rtol=1e-10)
    np.testing.assert_allclose(imgs["pressure"], (2 / 3) * 2.0, rtol=1e-10)
    assert imgs["density"].shape == (32, 32) and ext == (0.0, 1.0, 0.0, 1.0)
    imgs, ext, nl, _ = P.maps(snap, snap["config"], axis="x", project=True, grid=32)
    assert imgs["density"].shape == (8, 32)             # y x z = 1 x 0.25: square pixels
    np.testing.assert_allclose(imgs["density"], 2.0 * 1.0, rtol=1e-10)   # Sigma = rho L_x
    np.testing.assert_allclose(imgs["pressure"], (2 / 3) * 2.0, rtol=1e-10)


def test_units_of_the_ism():
    u = P.Units({"units": {"length": "1 pc", "mass": "1 Msun", "time": "1 Myr"},
                 "thermo": {"cooling": "gi97", "X": 0.7462686567164178}})
    f, label = u.field("density")
    # 1 Msun/pc^3 = 6.768e-23 g/cm^3 -> n_H = X rho / m_H = 30.2 cm^-3
    assert f == pytest.approx(30.18, rel=1e-3) and "n_" in label and "cm$^{-3}$" in label
    f, label = u.field("velocity")
    assert f == pytest.approx(0.9778, rel=1e-3) and "km/s" in label   # 1 pc/Myr in km/s
    assert u.length == "pc" and u.fmt_time(15) == "t = 15 Myr"
    c = P.Units({})
    assert c.code and c.field("density")[1] == r"$\rho$ (code units)"
