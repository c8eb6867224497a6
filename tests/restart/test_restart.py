"""Restarts are bitwise: a run interrupted at a checkpoint (max_steps, a stop file, SIGTERM,
SIGINT, a kill -9 in the middle of a checkpoint write, a damaged newest checkpoint) and
continued with `dtfehydro restart` ends with exactly the particles, time and snapshots of the
uninterrupted run."""
import csv
import logging
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from dtfehydro import config as config_mod
from dtfehydro.cli import main
from dtfehydro.io.checkpoint import (CheckpointError, latest_checkpoint, list_checkpoints,
                                     read_checkpoint)
from dtfehydro.io.snapshot import SnapshotError, read_snapshot

DECK = Path(__file__).resolve().parents[2] / "problems" / "sod.toml"
# 576 particles, 10 steps (the default edge_limited viscosity), snapshots at t = 0 ... 0.06
SMALL = ["problem.n_x=16", "problem.n_yz=2", "run.t_end=0.06", "output.snapshot_dt=0.02"]
VISCOSITY = {"tess": ["viscosity.model=tess"], "edge_limited": [], "none": ["viscosity.model=none"],
             "sph": ["hydro.method=sph", "viscosity.model=sph", "hydro.n_neighbours=32"],
             # the Hamiltonian consistent mass: the canonical momentum is state (extra)
             "cmass": ["hydro.consistent_mass=2"]}


def _args(settings):
    out = []
    for s in settings:
        out += ["--set", s]
    return out


def run(out, *settings) -> int:
    return main(["-q", "run", str(DECK), "--output", str(out), *_args(SMALL), *_args(settings)])


def restart(out, *settings) -> int:
    return main(["-q", "restart", str(out), *_args(settings)])


def assert_same_run(a: Path, b: Path):
    """Same final state (newest checkpoints), same snapshots, same diagnostics (but wall)."""
    ca, cb = read_checkpoint(list_checkpoints(a / "checkpoints")[-1]), \
        read_checkpoint(list_checkpoints(b / "checkpoints")[-1])
    sa, sb = ca.state, cb.state
    assert (sa.t, sa.step, sa.dt_last) == (sb.t, sb.step, sb.dt_last)
    for key in ("pos", "vel", "u", "mass", "ids"):
        assert np.array_equal(getattr(sa, key), getattr(sb, key)), key
    assert sorted(sa.extra) == sorted(sb.extra)
    for key in sa.extra:
        assert np.array_equal(sa.extra[key], sb.extra[key]), key
    for key in ca.deriv:
        assert np.array_equal(ca.deriv[key], cb.deriv[key]), key
    snaps = sorted(p.name for p in a.glob("snapshot_*.h5"))
    assert snaps == sorted(p.name for p in b.glob("snapshot_*.h5")) and len(snaps) == 4
    for name in snaps:
        x, y = read_snapshot(a / name), read_snapshot(b / name)
        assert x["time"] == y["time"] and x["step"] == y["step"], name
        for key in ("pos", "vel", "u", "rho", "Pressure", "ids"):
            if key in x:
                assert np.array_equal(x[key], y[key]), (name, key)
    rows = []
    for d in (a, b):
        with open(d / "diagnostics.csv", newline="") as f:
            rows.append([{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)])
    assert rows[0] == rows[1]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted runs, one per viscosity (made on first use)."""
    made = {}

    def get(visc):
        if visc not in made:
            out = tmp_path_factory.mktemp(f"ref_{visc}")
            assert run(out, *VISCOSITY[visc]) == 0
            made[visc] = out
        return made[visc]
    return get


@pytest.mark.parametrize("visc", ["tess", "none", "sph", "edge_limited", "cmass"])
def test_restart_is_bitwise(visc, tmp_path, reference, caplog):
    ref = reference(visc)
    out = tmp_path / "run"
    assert run(out, *VISCOSITY[visc], "run.max_steps=6") == 0
    ckpts = list_checkpoints(out / "checkpoints")
    assert [p.name for p in ckpts] == ["checkpoint_000006.h5"]
    # the stop at step 6 (not an output time) left a provisional snapshot at step 6, which the
    # restart overwrites with the next scheduled output
    assert read_snapshot(sorted(out.glob("snapshot_*.h5"))[-1])["step"] == 6
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        assert restart(out, "run.max_steps=1000") == 0
    assert "restart: run.max_steps changed from 6 to 1000" in caplog.text
    assert_same_run(ref, out)


def test_stop_file_checkpoints_and_restarts_bitwise(tmp_path, reference):
    from dtfehydro.config import load_config
    from dtfehydro.problems import REGISTRY
    from dtfehydro.driver.simulation import Simulation
    out = tmp_path / "run"
    cfg = load_config(DECK, SMALL)
    sim = Simulation(cfg, REGISTRY["sod"].make_ic(cfg.problem.params, cfg.hydro.gamma), out)
    sim.on_step = lambda s: (s.outdir / "stop").touch() if s.state.step == 5 else None
    sim.run()
    assert sim.stop_reason == "stop file" and sim.exit_code == 0
    assert not (out / "stop").exists()                       # consumed
    assert [p.name for p in list_checkpoints(out / "checkpoints")] == ["checkpoint_000005.h5"]
    assert restart(out) == 0
    assert_same_run(reference("edge_limited"), out)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_checkpoints_and_restarts_bitwise(sig, tmp_path, reference, monkeypatch):
    from dtfehydro.driver.simulation import Simulation
    record = Simulation._record

    def record_and_signal(self, row):
        record(self, row)
        if self.state.step == 4 and self._restored is None:
            os.kill(os.getpid(), sig)            # the handler sets a flag; the step finishes

    monkeypatch.setattr(Simulation, "_record", record_and_signal)
    out = tmp_path / "run"
    assert run(out) == 128 + sig                # 143 for SIGTERM, 130 for SIGINT
    assert [p.name for p in list_checkpoints(out / "checkpoints")] == ["checkpoint_000004.h5"]
    assert restart(out) == 0
    assert_same_run(reference("edge_limited"), out)


def test_wall_limit_checkpoints_and_exits_0(tmp_path):
    out = tmp_path / "run"
    assert run(out, "run.wall_limit=1e-9") == 0          # stops after the first step
    c = read_checkpoint(list_checkpoints(out / "checkpoints")[-1])
    assert c.state.step == 1


KILLER = textwrap.dedent("""
    import os, signal, sys
    import dtfehydro.io.checkpoint as ck
    real = ck._dataset
    def dataset(group, name, arr):
        if name == "u" and group.file.filename.endswith("checkpoint_000006.h5.tmp"):
            group.file.flush()
            os.kill(os.getpid(), signal.SIGKILL)        # kill -9 in the middle of the write
        return real(group, name, arr)
    ck._dataset = dataset
    from dtfehydro.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def test_kill_9_during_checkpoint_write_leaves_a_restartable_run(tmp_path, reference):
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "DTFEHYDRO_DEBUG"}
    r = subprocess.run([sys.executable, "-c", KILLER, "-q", "run", str(DECK), "--output",
                        str(out), *_args(SMALL), "--set", "checkpoint.every_steps=2"],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert [p.name for p in list_checkpoints(out / "checkpoints")] == \
        ["checkpoint_000002.h5", "checkpoint_000004.h5"]
    assert (out / "checkpoints" / "checkpoint_000006.h5.tmp").exists()   # the torn write
    assert restart(out) == 0
    assert not list((out / "checkpoints").glob("*.tmp"))
    assert_same_run(reference("edge_limited"), out)


def test_damaged_newest_checkpoint_falls_back(tmp_path, reference, caplog):
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=3", "run.max_steps=7") == 0
    names = [p.name for p in list_checkpoints(out / "checkpoints")]
    assert names == ["checkpoint_000003.h5", "checkpoint_000006.h5", "checkpoint_000007.h5"]
    newest = out / "checkpoints" / names[-1]
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])      # truncated
    with caplog.at_level(logging.WARNING, logger="dtfehydro"):
        assert restart(out, "run.max_steps=1000") == 0
    assert f"skipping damaged checkpoint: {newest}" in caplog.text
    assert "falling back to the previous good checkpoint" in caplog.text
    assert "checkpoint_000006.h5" in caplog.text
    assert_same_run(reference("edge_limited"), out)


def _flip_bytes(path, dataset):
    with h5py.File(path, "r") as f:
        offset = f[dataset].id.get_offset()
    with open(path, "r+b") as f:
        f.seek(offset + 8)
        b = f.read(8)
        f.seek(offset + 8)
        f.write(bytes(x ^ 0xFF for x in b))


def test_corrupted_checkpoint_and_snapshot_are_detected(tmp_path):
    out = tmp_path / "run"
    assert run(out, "run.max_steps=2") == 0
    ck = list_checkpoints(out / "checkpoints")[-1]
    _flip_bytes(ck, "/State/vel")
    with pytest.raises(CheckpointError, match=rf"{ck}: dataset /State/vel fails its checksum"):
        read_checkpoint(ck)
    with pytest.raises(CheckpointError, match="no valid checkpoint"):
        latest_checkpoint(out / "checkpoints")
    assert restart(out) == 2                               # bad input, clear message
    snap = out / "snapshot_0001.h5"
    _flip_bytes(snap, "/PartType0/Velocities")
    with pytest.raises(SnapshotError, match=rf"{snap}: dataset /PartType0/Velocities fails its "
                                            "checksum"):
        read_snapshot(snap)
    snap0 = out / "snapshot_0000.h5"
    snap0.write_bytes(snap0.read_bytes()[:2000])
    with pytest.raises(SnapshotError, match=str(snap0)):
        read_snapshot(snap0)


def test_info_reads_a_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(out, "run.max_steps=1") == 0
    capsys.readouterr()
    ck = list_checkpoints(out / "checkpoints")[-1]
    assert main(["info", str(ck)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"checkpoint {ck}") and "Step = 1" in text
    assert "deriv:acc[x]" in text and 'type = "sod"' in text


def test_snapshot_write_is_independent_of_checkpoint_settings(tmp_path, reference):
    """Checkpointing never changes the physics: every step checkpointed, same run."""
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=1", "checkpoint.keep=2") == 0
    assert len(list_checkpoints(out / "checkpoints")) == 2
    assert_same_run(reference("edge_limited"), out)



ISM = Path(__file__).resolve().parents[2] / "problems" / "ism_small.toml"
ISM_SMALL = ["problem.n=512", "problem.glass_steps=20", "run.t_end='3 Myr'",
             "output.snapshot_dt='1 Myr'"]


@pytest.mark.parametrize("method", ["dtfe", "sph"])
def test_restart_with_cooling_is_bitwise(method, tmp_path):
    """The radiative update (and the radiated energy it accumulates per particle) restarts
    bitwise too."""
    mode = ["hydro.method=sph", "viscosity.model=sph"] if method == "sph" else []

    def go(out, *extra):
        return main(["-q", "run", str(ISM), "--output", str(out), *_args(ISM_SMALL),
                     *_args(mode), *_args(extra)])
    assert go(tmp_path / "ref") == 0
    assert go(tmp_path / "run", "run.max_steps=3") == 0
    assert "e_rad" in read_checkpoint(list_checkpoints(tmp_path / "run" / "checkpoints")[-1]
                                      ).state.extra
    assert restart(tmp_path / "run", "run.max_steps=1000") == 0
    assert_same_run(tmp_path / "ref", tmp_path / "run")


@pytest.mark.parametrize("settings", [["tessellation.backend=qhull"],
                                      ["tessellation.threads=3"]])
def test_every_tessellation_backend_gives_bitwise_the_same_run(settings, tmp_path, reference,
                                                               monkeypatch):
    """The Qhull reference and the numba backend on parallel slabs (forced on this small tube:
    3 slabs along it) give bitwise the same run as the default (numba)."""
    import dtfehydro.geometry.tessellation as T
    monkeypatch.setattr(T, "PARALLEL_MIN", 10)
    ref = reference("edge_limited")
    out = tmp_path / "run"
    assert run(out, *settings) == 0
    assert_same_run(ref, out)
