"""A full disk during a snapshot or a checkpoint write (issue 15, item 4): one line naming
the file and "No space left on device", exit code 1, no traceback, no torn file, the earlier
checkpoints valid; once space is freed the restart ends bitwise as the uninterrupted run.

On a real (small tmpfs) disk where the machine allows mounting one, else skipped with the
reason; the same promises with ENOSPC injected at the write call run everywhere."""
import errno
import os
import subprocess

import pytest

import dtfehydro.io.safewrite as sw
from dtfehydro.io.checkpoint import latest_checkpoint
from dtfehydro.driver.simulation import Simulation
from tests.restart.test_restart import assert_same_run

from .conftest import restart, run

# every_steps = 2: checkpoints at steps 2, 4, 6, ...; outputs at steps 3 (t = 0.02), 6, 10
SETTINGS = ("checkpoint.every_steps=2",)
# where the disk fills: after the diagnostics row of this step, before its outputs
CASES = {"snapshot": (6, "snapshot_0002.h5", 4),       # the output at step 6 fails first
         "checkpoint": (4, "checkpoint_000004.h5", 2)}  # step 4 is a checkpoint, no output


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mnt)],
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here ({exc}); test_enospc_injected covers the logic")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}); "
                    f"test_enospc_injected covers the logic")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def fill(folder):
    """Fill the file system of ``folder`` to the last byte; returns the ballast file."""
    ballast = folder / "ballast"
    chunk = b"\0" * 65536
    with open(ballast, "wb", buffering=0) as f:
        for size in (65536, 4096, 512, 1):
            try:
                while True:
                    f.write(chunk[:size])
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    return ballast


def check_failure(out, capsys, rc, failed, last_ok):
    err = capsys.readouterr().err
    assert rc == 1
    assert "Traceback" not in err
    line = [l for l in err.splitlines() if l.startswith("dtfehydro: error:")]
    assert len(line) == 1, err
    assert f"cannot write {out / failed if failed.startswith('snap') else out / 'checkpoints' / failed}" \
           f": No space left on device (errno 28)" in line[0], line
    assert not list(out.rglob("*.tmp"))                          # no torn file left
    assert latest_checkpoint(out / "checkpoints").state.step == last_ok
    assert not (out / "lock").exists()


@pytest.mark.parametrize("case", sorted(CASES))
def test_disk_full_on_a_real_disk(case, small_disk, reference, monkeypatch, capsys):
    step, failed, last_ok = CASES[case]
    out = small_disk / "run"
    record = Simulation._record
    ballast = []

    def record_then_fill(self, row):
        record(self, row)
        if self.state.step == step and not ballast:
            ballast.append(fill(small_disk))

    monkeypatch.setattr(Simulation, "_record", record_then_fill)
    rc = run(out, *SETTINGS)
    check_failure(out, capsys, rc, failed, last_ok)
    monkeypatch.undo()
    ballast[0].unlink()                                          # space again
    assert restart(out) == 0
    assert_same_run(reference, out)


@pytest.mark.parametrize("case", sorted(CASES))
def test_enospc_injected(case, tmp_path, reference, monkeypatch, capsys):
    """ENOSPC from the write call itself (what a full disk gives), for any file system."""
    step, failed, last_ok = CASES[case]
    out = tmp_path / "run"
    real = sw._write_all

    def write_all(fd, data):
        if os.readlink(f"/proc/self/fd/{fd}").endswith(failed + ".tmp"):
            os.write(fd, bytes(data[:1000]))                      # part of it, then full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(sw, "_write_all", write_all)
    rc = run(out, *SETTINGS)
    check_failure(out, capsys, rc, failed, last_ok)
    monkeypatch.undo()
    assert restart(out) == 0
    assert_same_run(reference, out)


def test_a_run_without_interval_checkpoints_keeps_its_first_output(tmp_path, reference,
                                                                   monkeypatch, capsys):
    """A segment that has run FIRST_CHECKPOINT_WALL seconds checkpoints at its first output
    (0 here, so at step 3), so a full disk before the hourly checkpoint loses only the steps
    since then."""
    import dtfehydro.driver.schedule as schedule
    monkeypatch.setattr(schedule, "FIRST_CHECKPOINT_WALL", 0.0)
    out = tmp_path / "run"
    real = sw._write_all

    def write_all(fd, data):
        if os.readlink(f"/proc/self/fd/{fd}").endswith("snapshot_0002.h5.tmp"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(sw, "_write_all", write_all)
    rc = run(out)                                  # default checkpoints: hourly and at the end
    check_failure(out, capsys, rc, "snapshot_0002.h5", 3)
    monkeypatch.undo()
    assert restart(out) == 0
    assert_same_run(reference, out)
