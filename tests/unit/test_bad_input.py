"""Every bad input of issue 4 item 5: exit code 2, no traceback, and a message naming the file,
the key or the particle.  Run-time failures (NaN, collapsed time step): exit code 1, a
diagnostic snapshot and a message naming the particle and the quantity."""
from pathlib import Path

import h5py
import numpy as np
import pytest

from dtfehydro.cli import main
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.io.snapshot import read_snapshot, write_snapshot
from dtfehydro.core.state import ParticleState

DECK = Path(__file__).resolve().parents[2] / "problems" / "sod.toml"
SMALL = ["problem.n_x=16", "problem.n_yz=2", "run.t_end=0.06"]


def cli(capsys, *args):
    rc = main(list(args))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def run_deck(capsys, out, *settings, deck=DECK, ic=None, steps=0):
    args = ["-q", "run", str(deck), "--output", str(out), "--set", f"run.max_steps={steps}"]
    for s in (*SMALL, *settings):
        args += ["--set", s]
    if ic is not None:
        args += ["--ic", str(ic)]
    return cli(capsys, *args)


# ----------------------------------------------------------------------------- the deck

@pytest.mark.parametrize("setting, message", [
    ("run.cfll=0.2", "[run] unknown key 'cfll' (did you mean 'cfl'?)"),
    ("checkpoint.kep=2", "[checkpoint] unknown key 'kep' (did you mean 'keep'?)"),
    ("run.max_steps='many'", "[run] max_steps: expected an integer, got 'many'"),
    ("hydro.gamma=-1.4", "[hydro] gamma = -1.4: must be > 1"),
    ("run.cfl=1.5", "[run] cfl = 1.5: must be in (0, 1]"),
    ("checkpoint.keep=0", "[checkpoint] keep = 0: must be >= 1"),
    ("run.t_end='0.2 parsek'", "[run] t_end: bad unit 'parsek'"),
    ("run.t_end='1 kpc'", "[run] t_end: expected a time value, got '1 kpc'"),
    ("run.wall_limit='2 kpc'", "[run] wall_limit: expected a wall-clock time like '12 h'"),
    ("problem.n_x=0", "[problem] sod: n_x"),
])
def test_bad_setting(setting, message, tmp_path, capsys):
    rc, err = run_deck(capsys, tmp_path / "r", setting)
    assert rc == 2
    assert f"{DECK} (--set {setting.split('=')[0]}=" in err or str(DECK) in err
    assert message in err


def test_unknown_section_in_deck(tmp_path, capsys):
    deck = tmp_path / "d.toml"
    deck.write_text(DECK.read_text() + "\n[checkpionts]\nkeep = 2\n")
    rc, err = run_deck(capsys, tmp_path / "r", deck=deck)
    assert rc == 2 and f"{deck}: unknown section [checkpionts] (did you mean [checkpoint]?)" in err


# ----------------------------------------------------------------------------- the IC file

def lattice_state(n=4, box=(1.0, 1.0, 1.0)):
    pos = bcc_lattice((n, n, n), box)
    k = pos.shape[0]
    return ParticleState(pos, 0.0, 1.0 / k, 1.5, np.arange(k), box)


def ic_file(tmp_path, state, name="ic.h5"):
    return write_snapshot(tmp_path / name, state, {}, None, None)


def test_missing_and_unreadable_ic_file(tmp_path, capsys):
    rc, err = run_deck(capsys, tmp_path / "r", ic=tmp_path / "nothere.h5")
    assert rc == 2 and f"{tmp_path / 'nothere.h5'}: no such snapshot file" in err
    bad = tmp_path / "text.h5"
    bad.write_text("not hdf5")
    rc, err = run_deck(capsys, tmp_path / "r", ic=bad)
    assert rc == 2 and f"{bad}: not a readable HDF5 file" in err


def test_ic_arrays_of_mismatched_lengths(tmp_path, capsys):
    path = ic_file(tmp_path, lattice_state())
    with h5py.File(path, "r+") as f:
        v = f["PartType0/Velocities"][()]
        del f["PartType0/Velocities"]
        f["PartType0/Velocities"] = v[:-1]
    rc, err = run_deck(capsys, tmp_path / "r", ic=path)
    assert rc == 2 and f"{path}: /PartType0/Velocities has 127 rows, expected 128" in err


def _damaged(tmp_path, what):
    s = lattice_state()
    if what == "zero":
        s = ParticleState(np.zeros((0, 3)), 0.0, 1.0, 1.0, np.zeros(0), 1.0)
    elif what == "nan_u":
        s.u[7] = np.nan
    elif what == "inf_vel":
        s.vel[9, 1] = np.inf
    elif what == "mass":
        s.mass[11] = 0.0
    elif what == "u":
        s.u[12] = -1.0
    elif what == "duplicate":
        s.pos[20] = s.pos[3]
    elif what == "ids":
        s.ids[5] = 2
    elif what == "thin_box":
        rng = np.random.default_rng(1)
        box = np.array([10.0, 10.0, 0.05])
        s = ParticleState(rng.random((200, 3)) * box, 0.0, 1.0, 1.0, np.arange(200), box)
    return ic_file(tmp_path, s)


@pytest.mark.parametrize("what, message", [
    ("zero", "zero particles"),
    ("nan_u", "particle id 7 (index 7) has a non-finite internal energy nan"),
    ("inf_vel", "particle id 9 (index 9) has a non-finite velocity [0.0, inf, 0.0]"),
    ("mass", "particle id 11 (index 11) has mass 0.0 <= 0"),
    ("u", "particle id 12 (index 12) has internal energy -1.0 <= 0"),
    ("duplicate", "particle id 3 (index 3) and particle id 20 (index 20) have the same position"),
    ("ids", "share the id 2"),
    ("thin_box", "200 particles in the box [10.0, 10.0, 0.05] cannot be tessellated"),
])
def test_bad_initial_conditions(what, message, tmp_path, capsys):
    path = _damaged(tmp_path, what)
    rc, err = run_deck(capsys, tmp_path / "r", ic=path)
    assert rc == 2
    assert f"dtfehydro: error: {path}: " in err and message in err, err


def test_positions_outside_the_box_are_wrapped_with_a_warning(tmp_path, capsys):
    s = lattice_state()
    s.pos[4] += [1.0, 0.0, 0.0]
    s.pos[6] -= [0.0, 0.0, 1.0]
    path = ic_file(tmp_path, s)
    rc, err = cli(capsys, "run", str(DECK), "--output", str(tmp_path / "r"), "--ic", str(path),
                  "--set", "run.max_steps=0")
    assert rc == 0
    assert f"{path}: 2 particles outside the box [0, [1.0, 1.0, 1.0]) were wrapped into it " \
           "(first: particle id 4 (index 4)" in err
    snap = read_snapshot(tmp_path / "r" / "snapshot_0000.h5")
    assert np.all((snap["pos"] >= 0) & (snap["pos"] < 1))


# ----------------------------------------------------------------------------- run time

def test_nan_at_run_time_exit_1_with_diagnostic_snapshot(tmp_path, capsys, monkeypatch):
    from dtfehydro.driver.simulation import Simulation
    step = Simulation.step

    def poisoned(self, dt):
        step(self, dt)
        if self.state.step == 2:
            self.state.vel[17, 2] = np.nan

    monkeypatch.setattr(Simulation, "step", poisoned)
    rc, err = run_deck(capsys, tmp_path / "r", steps=10)
    assert rc == 1
    diag = tmp_path / "r" / "failure_step000002.h5"
    assert "step 2, t = " in err and "particle id 17 (index 17) has velocity" in err
    assert f"diagnostic snapshot {diag}" in err and diag.exists()
    assert np.isnan(read_snapshot(diag)["vel"][17, 2])


def test_collapsed_time_step_exit_1(tmp_path, capsys, monkeypatch):
    import dtfehydro.driver.simulation as simulation
    real = simulation.timestep

    def collapsing(state, d, *args):
        dt, crit = real(state, d, *args)
        return (1e-14, "accel") if state.step == 3 else (dt, crit)

    monkeypatch.setattr(simulation, "timestep", collapsing)
    rc, err = run_deck(capsys, tmp_path / "r", steps=10)
    assert rc == 1
    assert "step 3, t = " in err and "the time step collapsed to 1e-14" in err
    assert "limited by particle id" in err
    assert (tmp_path / "r" / "failure_step000003.h5").exists()
