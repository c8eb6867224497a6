"""Shared pieces of the fault-injection suite (docs/running.md, "What is promised and how it
is tested"): a small Sod run (576 particles, 13 steps, snapshots at t = 0, 0.02, 0.04, 0.06),
the CLI in-process and in a child process, and an uninterrupted reference run."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dtfehydro.cli import main

ROOT = Path(__file__).resolve().parents[2]
DECK = ROOT / "problems" / "sod.toml"
# the switched tess viscosity: its checkpoints carry per-particle switch state (State/extra),
# which the damage tests rename and flip
# (and the lumped mass, the default when these tests were written: their step numbers are its)
SMALL = ["problem.n_x=16", "problem.n_yz=2", "run.t_end=0.06", "output.snapshot_dt=0.02",
         "viscosity.model=tess", "hydro.flip_remap=pressure", "hydro.regularise=0.5",
         "hydro.consistent_mass=0"]


def sets(settings):
    out = []
    for s in settings:
        out += ["--set", s]
    return out


def run(out, *settings, extra=()) -> int:
    return main(["-q", "run", str(DECK), "--output", str(out), *sets(SMALL), *sets(settings),
                 *extra])


def restart(out, *settings, extra=()) -> int:
    return main(["-q", "restart", str(out), *sets(settings), *extra])


def child(code: str, *argv, timeout=120, env=None) -> subprocess.CompletedProcess:
    """Run ``code`` (which ends by calling the CLI with sys.argv[1:]) in a child process."""
    e = {k: v for k, v in os.environ.items() if k != "DTFEHYDRO_DEBUG"}
    e.update(env or {})
    return subprocess.run([sys.executable, "-c", code, *map(str, argv)], env=e,
                          capture_output=True, text=True, timeout=timeout)


CLI = "import sys\nfrom dtfehydro.cli import main\nsys.exit(main(sys.argv[1:]))\n"


def cli_args(*words, settings=()):
    return ["-q", *words, *sets(SMALL), *sets(settings)]


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """The uninterrupted small run (tessellation viscosity)."""
    out = tmp_path_factory.mktemp("faults_ref") / "ref"
    assert run(out) == 0
    return out
