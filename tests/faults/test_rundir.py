"""One process at a time in a run directory, and no fresh run silently replacing a run
(issue 15, items 3 and 8): the lock, --overwrite, the SPH twin's directory, bad paths."""
import json
import logging
import socket
import subprocess
import sys
import time

import pytest

from dtfehydro.cli import main
from dtfehydro.io.checkpoint import list_checkpoints
from dtfehydro.io.lock import LOCK_NAME, RunDirLock, RunDirLocked

from .conftest import CLI, DECK, SMALL, restart, run, sets


def test_two_processes_in_one_run_directory(tmp_path, capsys):
    """While a run holds the directory, a second run and a restart are refused (exit 2, one
    line naming the holder) and change nothing; the first run finishes unharmed."""
    out = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-c", CLI, "-q", "run", str(DECK), "--output",
                              str(out), *sets(SMALL), "--set", "run.t_end=2.0"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 90
        while not (out / "diagnostics.csv").exists() or not (out / LOCK_NAME).exists():
            assert first.poll() is None and time.time() < deadline, first.communicate()
            time.sleep(0.05)
        holder = json.loads((out / LOCK_NAME).read_text())
        assert holder["pid"] == first.pid and holder["host"] == socket.gethostname()
        config_before = (out / "config.toml").read_bytes()
        capsys.readouterr()
        assert run(out) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"in use by pid {first.pid} on host" in err, err
        assert restart(out) == 2
        assert f"in use by pid {first.pid}" in capsys.readouterr().err
        assert (out / "config.toml").read_bytes() == config_before
        (out / "stop").touch()                                    # end the first run
        rc = first.wait(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert rc == 0, first.stderr.read()
    assert not (out / LOCK_NAME).exists()                          # released
    ckpts = list_checkpoints(out / "checkpoints")
    assert len(ckpts) == 1                                          # the stop's checkpoint
    step = int(ckpts[0].name[11:17])
    assert restart(out, f"run.max_steps={step + 1}") == 0            # and it continues
    assert [p.name for p in list_checkpoints(out / "checkpoints")][-1] == \
        f"checkpoint_{step + 1:06d}.h5"


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.mark.parametrize("holder", ["dead pid", "reused pid", "unreadable"])
def test_a_stale_lock_is_replaced(tmp_path, holder, caplog):
    out = tmp_path / "run"
    out.mkdir()
    info = {"dead pid": {"pid": _dead_pid(), "host": socket.gethostname(), "proc_start": "1",
                         "started": time.time() - 60},
            "reused pid": {"pid": 1, "host": socket.gethostname(), "proc_start": "-5",
                           "started": time.time() - 60}}.get(holder)
    (out / LOCK_NAME).write_text(json.dumps(info) if info else "\x00\x00garbage")
    with caplog.at_level(logging.WARNING, logger="dtfehydro"):
        assert run(out, "run.max_steps=1") == 0
    assert "removing the stale lock" in caplog.text
    assert not (out / LOCK_NAME).exists()


def test_a_lock_from_another_host_or_a_live_process_refuses(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_NAME).write_text(json.dumps({"pid": 12345, "host": "elsewhere.example",
                                             "started": 0}))
    assert run(out, "run.max_steps=1") == 2
    err = capsys.readouterr().err
    assert "in use by pid 12345 on host elsewhere.example" in err and "Traceback" not in err
    assert (out / LOCK_NAME).exists() and not (out / "diagnostics.csv").exists()
    (out / LOCK_NAME).unlink()
    # a lock held by this process is re-entrant; another live process's is not
    with RunDirLock(out):
        with RunDirLock(out):
            pass
        assert (out / LOCK_NAME).exists()
    assert not (out / LOCK_NAME).exists()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_NAME).write_text(json.dumps({"pid": sleeper.pid,
                                                 "host": socket.gethostname()}))
        with pytest.raises(RunDirLocked, match=f"in use by pid {sleeper.pid}"):
            RunDirLock(out).acquire()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_fresh_run_into_a_used_directory_needs_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(out, "output.snapshot_dt=0.01") == 0                  # 7 snapshots
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert run(out) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already holds a run" in err and "--overwrite" in err
    assert sorted(p.name for p in out.iterdir()) == before
    assert run(out, extra=["--overwrite"]) == 0                      # 4 snapshots
    assert sorted(p.name for p in out.glob("snapshot_*.h5")) == \
        [f"snapshot_{i:04d}.h5" for i in range(4)]                  # none of the earlier 7 left
    assert "--overwrite: deleting the 11 files of the earlier run" in capsys.readouterr().err


def test_the_sph_twin_of_a_deck_gets_its_own_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = ["-q", "run", str(DECK), *sets(SMALL), "--set", "run.max_steps=1"]
    assert main(base) == 0
    assert main(base + ["--set", "hydro.method=sph", "--set", "viscosity.model=sph"]) == 0
    assert (tmp_path / "runs" / "sod" / "snapshot_0000.h5").exists()
    assert (tmp_path / "runs" / "sod_sph" / "snapshot_0000.h5").exists()
    # a chosen name is used as given
    assert main(base + ["--set", "hydro.method=sph", "--set", "viscosity.model=sph",
                        "--set", "run.name=mine"]) == 0
    assert (tmp_path / "runs" / "mine").is_dir()


def test_an_output_dir_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert run(f) == 2
    err = capsys.readouterr().err
    assert f"{f}: the output directory is a file" in err and "Traceback" not in err
    assert run(f / "sub") == 2
    assert "a parent of" in capsys.readouterr().err
