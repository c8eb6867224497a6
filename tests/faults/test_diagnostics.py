"""diagnostics.csv is only appended to, and rebuilt at a restart by a temporary file and an
atomic rename (issue 15, item 5): a kill -9 in the middle of the rebuild loses no row."""
import csv
import signal

from tests.restart.test_restart import assert_same_run

from .conftest import CLI, child, restart, run

KILL_IN_REBUILD = """
import os, signal
import dtfehydro.io.safewrite as sw
real = sw._write_all
def write_all(fd, data):
    if os.readlink(f"/proc/self/fd/{fd}").endswith("diagnostics.csv.tmp"):
        os.write(fd, bytes(data[: len(data) // 2]))      # half the rebuilt file, then kill -9
        os.kill(os.getpid(), signal.SIGKILL)
    return real(fd, data)
sw._write_all = write_all
""" + CLI


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_kill_during_the_rewrite_loses_nothing(tmp_path, reference):
    out = tmp_path / "run"
    assert run(out, "run.max_steps=6") == 0
    before = (out / "diagnostics.csv").read_bytes()
    assert len(rows(out / "diagnostics.csv")) == 7                  # steps 0..6
    r = child(KILL_IN_REBUILD, "-q", "restart", out, "--set", "run.max_steps=1000")
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert (out / "diagnostics.csv").read_bytes() == before           # untouched (main: empty)
    assert restart(out, "run.max_steps=1000") == 0                  # the stale .tmp is replaced
    assert not (out / "diagnostics.csv.tmp").exists()
    assert_same_run(reference, out)


def test_malformed_rows_are_dropped_at_the_rebuild(tmp_path, reference):
    """Rows mixed in by a crash or a second writer (NUL bytes, a torn last line, a wrong
    number of fields) do not survive a restart."""
    out = tmp_path / "run"
    assert run(out, "run.max_steps=6") == 0
    with open(out / "diagnostics.csv", "ab") as f:
        f.write(b"\x00\x00\x00\x00\r\n")
        f.write(b"3,0.01,1,2\r\n")
        f.write(b"7,0.05,0.004,courant,1.0,0")                    # torn: no newline
    assert restart(out, "run.max_steps=1000") == 0
    assert_same_run(reference, out)
    text = (out / "diagnostics.csv").read_bytes()
    assert b"\x00" not in text and text.count(b"\r\n") == len(rows(out / "diagnostics.csv")) + 1
