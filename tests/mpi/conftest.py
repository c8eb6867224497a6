"""The MPI tests spawn ``mpiexec -n P python -m dtfehydro ...``; without mpi4py or an mpiexec
that starts two ranks they are skipped, saying why (``pip install -e '.[mpi]'`` installs
both: docs/parallel.md)."""
from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def mpiexec_path() -> str | None:
    """mpiexec next to this Python first (the mpich wheel of the [mpi] extra), then PATH."""
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else shutil.which("mpiexec")


@functools.lru_cache(maxsize=1)
def mpi_unavailable() -> str | None:
    """None when ``mpiexec -n 2`` runs mpi4py on two ranks here, else the reason it does not."""
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        return "mpi4py is not installed (pip install -e '.[mpi]')"
    exe = mpiexec_path()
    if exe is None:
        return "no mpiexec (pip install -e '.[mpi]' brings MPICH's)"
    try:
        out = subprocess.run([exe, "-n", "2", sys.executable, "-c",
                              "from mpi4py import MPI; c = MPI.COMM_WORLD; c.rank or print(c.size)"],
                             capture_output=True, text=True, timeout=120, env=mpi_env())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{exe} -n 2 does not run: {exc}"
    if out.returncode != 0 or out.stdout.split() != ["2"]:
        return f"{exe} -n 2 does not start two mpi4py ranks: {out.stderr.strip()[:200]}"
    return None


def mpi_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("DTFEHYDRO_MPI", None)
    env.pop("DTFEHYDRO_HALO", None)        # each test says which form it runs
    return env


def mpirun(nranks: int, args: list[str], timeout: float = 600, env_extra=None,
           python_args=("-m", "dtfehydro")) -> subprocess.CompletedProcess:
    """``mpiexec -n nranks python -m dtfehydro ARGS`` (oversubscribing this machine's cores
    where nranks exceeds them)."""
    env = mpi_env()
    env.update(env_extra or {})
    cmd = [mpiexec_path(), "-n", str(nranks), sys.executable, *python_args, *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=str(ROOT))


@pytest.fixture
def mpi():
    why = mpi_unavailable()
    if why is not None:
        pytest.skip(f"MPI tests need mpi4py and mpiexec: {why}")
    return mpirun
