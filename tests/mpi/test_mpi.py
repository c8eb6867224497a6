"""MPI runs are bitwise the serial run (issue 14, docs/parallel.md): every snapshot (every
field) and every diagnostics column but the wall time, on 2, 3 and 4 ranks (4 oversubscribes a
two-core machine), in DTFE and SPH mode and with cooling; a restart on another number of ranks
continues bitwise; a rank that dies takes the job down and leaves the last checkpoint valid.
Each case is a serial run in this process against ``mpiexec -n P python -m dtfehydro``."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from dtfehydro.cli import main
from dtfehydro.io.snapshot import read_snapshot

pytestmark = pytest.mark.mpi

DECKS = Path(__file__).resolve().parents[2] / "problems"
STEPS = 8

SOD = ["problem.n_x=32", "problem.n_yz=4"]                      # 4,608 particles, box 2 x 0.25^2
ISM = ["problem.n=1000", "problem.glass_steps=30", "thermo.cooling=gi97",
       "thermo.heating=pe_const", "thermo.G0=1.7", "output.snapshot_dt=0"]
HALO_SETS = ["hydro.consistent_mass=0"]
CASES = {
    "sod-dtfe": ("sod", SOD),
    # the DTFE options with owned work on P ranks (parallel/owned.py), and a viscosity model
    # without (tess: on the full arrays on every rank)
    "sod-dtfe-edge-pressure": ("sod", SOD + ["viscosity.model=edge", "hydro.flip_remap=pressure",
                                             "hydro.regularise=0.5", "hydro.conduction=0.1"]),
    "sod-dtfe-tess": ("sod", SOD + ["viscosity.model=tess"]),
    # the consistent-mass inertia: the Hamiltonian form (count weights: the canonical
    # momentum and the flip restore on the full arrays on every rank), the explicit form's
    # owned rows over the local tetrahedra (volume weights) and on the full arrays (dual)
    "sod-dtfe-cmass": ("sod", SOD + ["hydro.consistent_mass=2"]),
    "sod-dtfe-cmass-volume": ("sod", SOD + ["hydro.consistent_mass=2",
                                            "hydro.consistent_mass_weights=volume"]),
    "sod-dtfe-cmass-dual": ("sod", SOD + ["hydro.consistent_mass=2",
                                          "hydro.consistent_mass_weights=dual"]),
    "sod-sph": ("sod", SOD + ["hydro.method=sph", "viscosity.model=sph"]),
    "sod-sph-tessvisc": ("sod", SOD + ["hydro.method=sph", "viscosity.model=tess"]),
    "ism-dtfe-cooling": ("ism_small", ISM),
    "ism-sph-cooling": ("ism_small", ISM + ["hydro.method=sph", "viscosity.model=sph"]),
    # the halo form's options (parallel/halo_run.py; run with DTFEHYDRO_HALO=1): the lumped
    # mass, the pressure remap with the regularisation; the ISM deck's own options (the
    # Hamiltonian consistent mass, the pressure remap, the regularisation, Fi's cooling)
    "sod-dtfe-halo": ("sod", SOD + HALO_SETS + ["hydro.flip_remap=pressure",
                                                "hydro.regularise=0.5"]),
    "ism-dtfe-halo": ("ism_small", ["problem.n=1000", "problem.glass_steps=30",
                                    "output.snapshot_dt=0.2 Myr"]),
    "ism-dtfe-halo-lumped": ("ism_small", ["problem.n=1000", "problem.glass_steps=30",
                                           "output.snapshot_dt=0.2 Myr"] + HALO_SETS),
    # the code's defaults (the mass remap, the consistent mass, edge_limited) in the halo form
    "sod-dtfe-halo-defaults": ("sod", SOD),
    # SPH mode in the halo form (parallel/halo_sph.py): the ISM deck's SPH twin
    "ism-sph-halo": ("ism_small", ["problem.n=1000", "problem.glass_steps=30",
                                   "output.snapshot_dt=0.2 Myr", "hydro.method=sph",
                                   "viscosity.model=sph"]),
}


def run_args(case: str, out, steps: int = STEPS, extra=()) -> list[str]:
    deck, sets = CASES[case]
    args = ["-q", "run", str(DECKS / f"{deck}.toml"), "--output", str(out),
            "--set", f"run.max_steps={steps}"]
    for s in list(sets) + list(extra):
        args += ["--set", s]
    return args


def read_run(out) -> dict:
    """Every array of every snapshot, and every diagnostics column but wall_s."""
    out = Path(out)
    res = {}
    snaps = sorted(out.glob("snapshot_*.h5"))
    assert snaps, f"no snapshots in {out}"
    for p in snaps:
        for k, v in read_snapshot(p).items():
            if isinstance(v, np.ndarray):
                res[f"{p.name}/{k}"] = v
    with open(out / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for col in rows[0]:
        if col != "wall_s":
            res[f"diag/{col}"] = np.array([r[col] for r in rows])
    return res


def assert_bitwise(ref: dict, got: dict, what: str) -> None:
    assert sorted(ref) == sorted(got), f"{what}: different outputs"
    for k, a in ref.items():
        b = got[k]
        assert a.shape == b.shape and a.dtype == b.dtype, f"{what}: {k}"
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), \
            f"{what}: {k} differs from the serial run"


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The serial runs of the cases (made once, in this process)."""
    cache = {}

    def get(case):
        if case not in cache:
            out = tmp_path_factory.mktemp(f"serial-{case}") / "run"
            assert main(run_args(case, out)) == 0
            cache[case] = read_run(out)
        return cache[case]
    return get


def _check(mpi, serial, case, nranks, tmp_path):
    out = tmp_path / f"p{nranks}"
    r = mpi(nranks, run_args(case, out), env_extra={"DTFEHYDRO_HALO": "0"})   # replicated
    assert r.returncode == 0, r.stderr[-2000:]
    assert_bitwise(serial(case), read_run(out), f"{case} on {nranks} ranks")
    assert f"({nranks} MPI ranks)" in (out / "run.log").read_text()


@pytest.mark.parametrize("case,nranks", [("sod-dtfe", 2), ("sod-dtfe", 3), ("sod-dtfe", 4),
                                         ("sod-dtfe-edge-pressure", 3), ("sod-dtfe-tess", 2),
                                         ("sod-dtfe-cmass", 3), ("sod-dtfe-cmass-volume", 2),
                                         ("sod-dtfe-cmass-dual", 2),
                                         ("sod-sph", 2), ("sod-sph", 3), ("sod-sph-tessvisc", 3),
                                         ("ism-dtfe-cooling", 2), ("ism-dtfe-cooling", 3),
                                         ("ism-sph-cooling", 3)])
def test_bitwise_serial(mpi, serial, case, nranks, tmp_path):
    _check(mpi, serial, case, nranks, tmp_path)


_SLOW = pytest.mark.slow        # covered otherwise in the default suite; kept for -m slow


@pytest.mark.parametrize("case,nranks", [("sod-dtfe-halo", 2),
                                         pytest.param("ism-dtfe-halo-lumped", 2, marks=_SLOW),
                                         ("ism-dtfe-halo", 2), ("ism-dtfe-halo", 3),
                                         ("sod-dtfe-halo-defaults", 2),
                                         pytest.param("sod-dtfe-halo-defaults", 3, marks=_SLOW),
                                         ("ism-sph-halo", 2),
                                         pytest.param("ism-sph-halo", 3, marks=_SLOW)])
def test_halo_form_run_is_bitwise_serial(mpi, serial, case, nranks, tmp_path):
    """``DTFEHYDRO_HALO=1 mpiexec -n P dtfehydro run``: every rank holds its own particles
    only (parallel/halo_run.py, driven by driver/simulation.py); every snapshot (gathered to
    rank 0) and every diagnostics row is the serial run's, bitwise (the ISM deck with Fi's
    cooling, the pressure remap and the regularisation, with its default consistent mass and
    with the lumped mass; output times that cut the steps; sod with the code's defaults: the
    mass remap and the consistent mass)."""
    out = tmp_path / f"p{nranks}"
    r = mpi(nranks, run_args(case, out), env_extra={"DTFEHYDRO_HALO": "1"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert_bitwise(serial(case), read_run(out), f"{case} in the halo form on {nranks} ranks")
    assert "halo form (DTFEHYDRO_HALO=1)" in (out / "run.log").read_text()


@pytest.mark.parametrize("case,form", [("sod-dtfe-halo-defaults", "halo form"),
                                       pytest.param("sod-sph", "the replicated form",
                                                    marks=pytest.mark.slow)])
def test_auto_form_on_four_ranks(mpi, serial, case, form, tmp_path):
    """DTFEHYDRO_HALO unset (auto) on 4 ranks (more than the replicated repair serves): the
    halo form where it runs the options (sod with the code's defaults), else the replicated
    form (SPH in the Sod tube needs the periodic images); bitwise the serial run either
    way."""
    out = tmp_path / "p4"
    r = mpi(4, run_args(case, out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert_bitwise(serial(case), read_run(out), f"{case} on 4 ranks, auto")
    assert form in (out / "run.log").read_text()


def test_halo_form_checkpoint_is_the_serial_checkpoint(mpi, tmp_path):
    """The checkpoint of a halo-form run (the state and the derivative arrays gathered to rank
    0 in the serial layout: the tetrahedron rates in the serial tetrahedron order, the edge
    pressures in the serial edge order, the consistent mass's weights and factors in the
    serial tetrahedron order, the canonical momenta) is the serial run's, array for array."""
    extra = ["checkpoint.every_steps=4"]
    a, b = tmp_path / "p1", tmp_path / "p2"
    assert main(run_args("ism-dtfe-halo", a, steps=4, extra=extra)) == 0
    r = mpi(2, run_args("ism-dtfe-halo", b, steps=4, extra=extra),
            env_extra={"DTFEHYDRO_HALO": "1"})
    assert r.returncode == 0, r.stderr[-2000:]
    ca, cb = assert_same_checkpoint(*(p / "checkpoints" / "checkpoint_000004.h5"
                                      for p in (a, b)))
    assert np.array_equal(ca.state.extra["e_rad"], cb.state.extra["e_rad"])
    assert np.array_equal(ca.state.extra["cm_w"], cb.state.extra["cm_w"])
    assert "cm_c" in cb.deriv and "cm_f" in cb.deriv
    assert ca.run["changed_tets"] == cb.run["changed_tets"]


def test_halo_form_restarts_across_forms_and_rank_counts(mpi, serial, tmp_path):
    """Halo form on 2 ranks to step 4, restarted in the halo form on 3 ranks to step 6, then
    serially to the end: bitwise the uninterrupted serial run; and a serial checkpoint
    restarted in the halo form on 2 ranks: the same."""
    halo = {"DTFEHYDRO_HALO": "1"}
    ref = serial("ism-dtfe-halo")

    def check(out, what):
        got = read_run(out)
        # the snapshots written (the provisional end-state ones are overwritten by a restart)
        assert_bitwise({k: v for k, v in ref.items() if k in got}, got, what)
        assert got.keys() == ref.keys()

    out = tmp_path / "a"
    r = mpi(2, run_args("ism-dtfe-halo", out, steps=4), env_extra=halo)
    assert r.returncode == 0, r.stderr[-2000:]
    r = mpi(3, ["-q", "restart", out, "--set", "run.max_steps=6"], env_extra=halo)
    assert r.returncode == 0, r.stderr[-2000:]
    assert main(["-q", "restart", str(out), "--set", f"run.max_steps={STEPS}"]) == 0
    check(out, "halo 2 -> halo 3 -> serial")
    out = tmp_path / "b"
    assert main(run_args("ism-dtfe-halo", out, steps=4)) == 0
    r = mpi(2, ["-q", "restart", out, "--set", f"run.max_steps={STEPS}"], env_extra=halo)
    assert r.returncode == 0, r.stderr[-2000:]
    check(out, "serial -> halo 2")
    # SPH mode: halo 2 -> halo 3, against the serial run
    ref = serial("ism-sph-halo")
    out = tmp_path / "c"
    r = mpi(2, run_args("ism-sph-halo", out, steps=4), env_extra=halo)
    assert r.returncode == 0, r.stderr[-2000:]
    r = mpi(3, ["-q", "restart", out, "--set", f"run.max_steps={STEPS}"], env_extra=halo)
    assert r.returncode == 0, r.stderr[-2000:]
    check(out, "SPH: halo 2 -> halo 3")


def test_halo_form_failure_writes_the_failure_snapshot(mpi, tmp_path):
    """A bad particle in the halo form (u = NaN at step 2 by the test hook
    DTFEHYDRO_TEST_POISON): every rank sees it, rank 0 writes failure_step000002.h5 with the
    whole state gathered (the particle's NaN at its index), the job exits 1 naming it."""
    out = tmp_path / "p2"
    r = mpi(2, run_args("sod-dtfe-halo", out, steps=5),
            env_extra={"DTFEHYDRO_HALO": "1", "DTFEHYDRO_TEST_POISON": "2:17"})
    assert r.returncode == 1, r.stderr[-2000:]
    diag = out / "failure_step000002.h5"
    assert "step 2, t = " in r.stderr and "(index 17) has internal energy nan" in r.stderr
    assert f"diagnostic snapshot {diag}" in r.stderr and diag.exists()
    snap = read_snapshot(diag)
    assert np.isnan(snap["u"][17]) and np.count_nonzero(np.isnan(snap["u"])) == 1
    assert "Traceback" not in r.stderr


def test_halo_form_refuses_what_it_cannot_do(mpi, tmp_path):
    """The halo form names the keys it does not run (the explicit consistent mass, another
    viscosity, the Cullen & Dehnen switch) and exits 2 without a traceback."""
    deck, sets = CASES["sod-dtfe"]
    base = ["-q", "run", str(DECKS / f"{deck}.toml"), "--set", "run.max_steps=2"]
    for extra, key in ((["hydro.consistent_mass=0", "hydro.flip_remap=pressure",
                         "viscosity.model=tess"], "viscosity.model"),
                       (["viscosity.limiter_switch=cd"], "viscosity.limiter_switch"),
                       (["hydro.consistent_mass_weights=volume"],
                        "hydro.consistent_mass_weights")):
        args = base + ["--output", str(tmp_path / key)]
        for x in sets + extra:
            args += ["--set", x]
        r = mpi(2, args, env_extra={"DTFEHYDRO_HALO": "1"})
        assert r.returncode == 2, r.stderr[-2000:]
        assert "DTFEHYDRO_HALO=1" in r.stderr and key in r.stderr
        assert "Traceback" not in r.stderr
    # SPH mode in sod's thin box: the serial search needs the periodic images
    r = mpi(2, run_args("sod-sph", tmp_path / "sph", steps=2), env_extra={"DTFEHYDRO_HALO": "1"})
    assert r.returncode == 2, r.stderr[-2000:]
    assert "periodic images" in r.stderr and "Traceback" not in r.stderr


def test_step1_path_is_bitwise_too(mpi, serial, tmp_path):
    """DTFEHYDRO_OWNED=0 (the benchmark's knob): everything after the tessellation replicated
    on every rank, as in step 1; also bitwise the serial run."""
    out = tmp_path / "p2"
    r = mpi(2, run_args("sod-dtfe", out), env_extra={"DTFEHYDRO_OWNED": "0"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert_bitwise(serial("sod-dtfe"), read_run(out), "sod-dtfe on 2 ranks, step-1 path")


def test_checkpoint_is_the_serial_checkpoint(mpi, tmp_path):
    """The checkpoint rank 0 writes on 2 ranks holds the serial checkpoint's state and
    derivative arrays, bit for bit (the edge viscosity's per-edge pressures are gathered to
    rank 0 in the serial edge order, the tetrahedron rates computed there)."""
    extra = ["checkpoint.every_steps=4"]
    a, b = tmp_path / "p1", tmp_path / "p2"
    assert main(run_args("sod-dtfe", a, steps=4, extra=extra)) == 0
    r = mpi(2, run_args("sod-dtfe", b, steps=4, extra=extra))
    assert r.returncode == 0, r.stderr[-2000:]
    assert_same_checkpoint(*(p / "checkpoints" / "checkpoint_000004.h5" for p in (a, b)))


def assert_same_checkpoint(path_a, path_b, need=("q_edge",)):
    """Two checkpoints hold the same state (its extra arrays too) and derivative arrays, bit
    for bit, ``need`` among them (DTFE: the edge pressures; SPH: pass ("h",))."""
    from dtfehydro.io.checkpoint import read_checkpoint
    ca, cb = read_checkpoint(path_a), read_checkpoint(path_b)
    assert sorted(ca.deriv) == sorted(cb.deriv) and all(k in ca.deriv for k in need)
    assert sorted(ca.state.extra) == sorted(cb.state.extra)
    for k, v in ca.state.extra.items():
        assert np.array_equal(v, cb.state.extra[k]), k
    for k, v in ca.deriv.items():
        assert np.array_equal(v, cb.deriv[k], equal_nan=True), k
    assert ca.deriv_scalars == cb.deriv_scalars
    for k in ("pos", "vel", "u", "mass", "ids"):
        assert np.array_equal(getattr(ca.state, k), getattr(cb.state, k)), k
    return ca, cb


def test_restart_on_other_rank_counts(mpi, serial, tmp_path):
    """A run stopped at step 4 on 2 ranks, restarted on 3 ranks, then (stopped at 6) serially:
    bitwise the uninterrupted serial run."""
    out = tmp_path / "run"
    r = mpi(2, run_args("ism-dtfe-cooling", out, steps=4))
    assert r.returncode == 0, r.stderr[-2000:]
    r = mpi(3, ["-q", "restart", out, "--set", "run.max_steps=6"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert main(["-q", "restart", str(out), "--set", f"run.max_steps={STEPS}"]) == 0
    got = read_run(out)
    ref = serial("ism-dtfe-cooling")
    # the snapshots written (the provisional end-state ones are overwritten by the restart)
    assert_bitwise({k: v for k, v in ref.items() if k in got}, got, "restarted 2 -> 3 -> 1")
    assert got.keys() == ref.keys()


DIE = """
import os, sys
from dtfehydro.parallel import world
from dtfehydro.driver import simulation
_step = simulation.Simulation.step
def step(self, dt):
    if self.state.step == 5 and world().rank == 1:
        if os.environ["HOW"] == "exit":
            os._exit(9)                     # a rank killed outright
        raise MemoryError("simulated failure on one rank")
    _step(self, dt)
simulation.Simulation.step = step
from dtfehydro.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _wait_for_lock_holder(run, limit=30.0):
    """mpiexec may return while the killed rank 0 is still being reaped; its lock is stale
    (and replaced by the restart) once it is gone."""
    import json
    import os
    import time
    lock = run / "lock"
    if not lock.exists():
        return
    pid = json.loads(lock.read_text())["pid"]
    t0 = time.time()
    while time.time() - t0 < limit:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)


@pytest.mark.parametrize("how", ["raise", "exit"])
def test_dead_rank_takes_the_job_down(mpi, serial, tmp_path, how):
    """Rank 1 fails in step 6 (an exception it alone sees, or a hard exit): the job ends with a
    non-zero code within the timeout (no rank left waiting), a raised error is reported with
    the rank's number, and the checkpoint of step 4 is valid: a serial restart from it reaches
    the serial run bitwise."""
    script = tmp_path / "die.py"
    script.write_text(DIE)
    out = tmp_path / "run"
    r = mpi(2, run_args("sod-dtfe", out, extra=["checkpoint.every_steps=4"]), timeout=300,
            env_extra={"HOW": how}, python_args=(str(script),))
    assert r.returncode != 0
    if how == "raise":
        assert "rank 1 of 2" in r.stderr and "simulated failure" in r.stderr, r.stderr[-2000:]
    ckpts = sorted((out / "checkpoints").glob("checkpoint_*.h5"))
    assert [p.name for p in ckpts] == ["checkpoint_000004.h5"]
    _wait_for_lock_holder(out)
    assert main(["-q", "restart", str(out)]) == 0
    got = read_run(out)
    ref = serial("sod-dtfe")
    assert_bitwise({k: v for k, v in ref.items() if k in got}, got, "restart after a dead rank")


TERM = """
import os, signal, sys, time
from dtfehydro.parallel import world
from dtfehydro.driver import simulation
_step, _snap = simulation.Simulation.step, simulation.Simulation.write_snapshot
def step(self, dt):
    if self.state.step == 5:
        os.kill(os.getpid(), signal.SIGTERM)    # what scancel does: every task gets it
    _step(self, dt)
def write_snapshot(self, path=None):
    if self.stop_reason is not None and world().rank == 0:
        time.sleep(4.0)                       # a slow end snapshot (a large run)
    return _snap(self, path)
simulation.Simulation.step = step
simulation.Simulation.write_snapshot = write_snapshot
from dtfehydro.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_on_every_rank_stops_cleanly(mpi, serial, tmp_path):
    """SIGTERM to every rank in step 5 (a batch system's cancel): the ranks agree to stop, the
    checkpoint of step 6 and the end snapshot are written (rank 0 is made slow at the
    snapshot, longer than a failing rank waits before it aborts), and the job exits with
    128 + 15 without an MPI abort; a restart continues to the serial run bitwise."""
    script = tmp_path / "term.py"
    script.write_text(TERM)
    out = tmp_path / "run"
    r = mpi(2, run_args("sod-dtfe", out), timeout=300, python_args=(str(script),))
    assert r.returncode == 143, r.stderr[-2000:]
    assert "abort" not in r.stderr.lower(), r.stderr[-2000:]
    assert [p.name for p in (out / "checkpoints").glob("checkpoint_*.h5")] == \
        ["checkpoint_000006.h5"]
    assert not list(out.glob("*.tmp")), list(out.glob("*.tmp"))
    assert read_snapshot(sorted(out.glob("snapshot_*.h5"))[-1])["step"] == 6
    assert main(["-q", "restart", str(out)]) == 0
    got = read_run(out)
    ref = serial("sod-dtfe")
    assert_bitwise({k: v for k, v in ref.items() if k in got}, got, "restart after SIGTERM")
    assert got.keys() == ref.keys()

TESS = """
import sys
import numpy as np
from dtfehydro.geometry.tessellation import periodic_delaunay as serial
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.parallel import world
from dtfehydro.parallel.tessellate import periodic_delaunay, reset
rng = np.random.default_rng(5)
sets = {"uniform": rng.random((6000, 3)),
        "clumpy": np.mod(np.concatenate([rng.random((1500, 3)),
                                         0.4 + 0.03 * rng.standard_normal((4500, 3))]), 1.0),
        "lattice": bcc_lattice((12, 12, 12), 1.0)}
bad = []
for name, pos in sets.items():
    ids = rng.permutation(pos.shape[0]) * 3 + 7      # ids that are not the indices
    reset()
    t = periodic_delaunay(pos, np.ones(3), ids=ids)
    r = serial(pos, np.ones(3), ids=ids, threads=1)
    if not (np.array_equal(t.tets, r.tets) and np.array_equal(t.shifts, r.shifts)
            and (t.margin, t.n_images, t.retries) == (r.margin, r.n_images, r.retries)):
        bad.append(name)
if world().rank == 0:
    print("DIFFERENT: " + ", ".join(bad) if bad else "bitwise")
sys.exit(1 if bad else 0)
"""


@pytest.mark.parametrize("nranks", [2, 3])
def test_tessellation_is_the_serial_one(mpi, tmp_path, nranks):
    """The distributed tessellation (every rank ordering its own buckets, the buckets placed
    after the gather) is the serial one-thread tessellation: tetrahedra, shifts, margin, image
    and retry counts, on uniform, clumpy (a margin retry) and lattice (cospherical) points with
    ids that are not the indices."""
    script = tmp_path / "tess.py"
    script.write_text(TESS)
    r = mpi(nranks, [], python_args=(str(script),))
    assert r.returncode == 0 and "bitwise" in r.stdout, (r.stdout + r.stderr)[-2000:]


HALO = """
import sys
import numpy as np
from dtfehydro.geometry.tessellation import periodic_delaunay as serial
from dtfehydro.parallel import decomposition as dec, world
from dtfehydro.parallel.halo import Halo, migrate
from dtfehydro.parallel.halo_tess import local_tessellation
comm = world()
rng = np.random.default_rng(5)
box = np.ones(3)
pos = np.mod(np.concatenate([rng.random((1500, 3)),
                             0.4 + 0.03 * rng.standard_normal((3000, 3))]), 1.0)
n = pos.shape[0]
ids = rng.permutation(n) * 3 + 7
ref = serial(pos, box, ids=ids, threads=1)
domains = dec.rcb(pos, box, comm.size)
owner = dec.owners(pos, domains, box)
mine = np.nonzero(owner == comm.rank)[0]
bad = []
h = Halo(comm, box, domains, 0.1, mine, pos[mine])
u, = h.local(ids[mine].astype(np.float64))
if not np.array_equal(u, ids[h.gidx]):
    bad.append("refresh")
part = local_tessellation(comm, box, domains, mine, pos[mine], ids[mine], n)
want = np.any(owner[ref.tets] == comm.rank, axis=1)
if not (np.array_equal(part.halo.gidx[part.tets], ref.tets[want])
        and np.array_equal(part.shifts, ref.shifts[want])):
    bad.append("local tetrahedra")
pos2 = np.mod(pos + 0.05 * rng.standard_normal(pos.shape), 1.0)
owner2 = dec.owners(pos2, domains, box)
g, (p2,) = migrate(comm, mine, [pos2[mine]], owner2[mine])
if not (np.array_equal(g, np.nonzero(owner2 == comm.rank)[0]) and np.array_equal(p2, pos2[g])):
    bad.append("migration")
# the halo-form run against the serial run, 4 steps with a bulk flow (edge_limited viscosity)
from dtfehydro.config import config_from_dict
from dtfehydro.driver.bench import make_state
from dtfehydro.driver.integrator import kdk_step, timestep
from dtfehydro.hydro.base import make_scheme
from dtfehydro.parallel.comm import serial_section
from dtfehydro.parallel.halo_run import HaloRun
cfg = config_from_dict({"run": {"t_end": 1.0, "name": "t"}, "problem": {"type": "noise"}},
                       source="<t>", overrides=["hydro.flip_remap=none",
                                                "hydro.consistent_mass=0"])
st = make_state(3000, seed=6)
st.vel = 0.5 * rng.standard_normal((st.n, 3))
st.vel[:, 0] += 3.0
ic = st.copy()
scheme = make_scheme(cfg)
from dtfehydro.driver.diagnostics import diagnostics_row, total_energy
with serial_section():
    d = scheme.evaluate(st)
    e0 = total_energy(st)
    steps = []
    for _ in range(4):
        dt, name = timestep(st, d, scheme, 0.3)
        steps.append(dt)
        d = kdk_step(st, d, scheme, dt)
        scheme.observe(d)
    row = diagnostics_row(st, d, scheme, e0, 0.0, dt, name)
domains = dec.rcb(ic.pos, ic.box, comm.size)
mine = np.nonzero(dec.owners(ic.pos, domains, ic.box) == comm.rank)[0]
hr = HaloRun(comm, cfg, ic.box, domains, ic.n, mine, ic.pos[mine], ic.vel[mine], ic.u[mine],
             ic.mass[mine], ic.ids[mine], scheme.gamma, scheme.viscosity)
got = []
for _ in range(4):
    dt, name = hr.timestep(0.3)
    got.append(dt)
    hr.step(dt)
row.pop("wall_s")
if hr.diagnostics(e0, dt, name) != row:
    bad.append("diagnostics row")
full = hr.gather()
if comm.rank == 0 and not (np.array_equal(full["pos"], st.pos)
                           and np.array_equal(full["u"], st.u)):
    bad.append("gathered state")
if not (got == steps and np.array_equal(hr.pos, st.pos[hr.gidx])
        and np.array_equal(hr.vel, st.vel[hr.gidx]) and np.array_equal(hr.u, st.u[hr.gidx])
        and hr.sums()["e_kin"] == st.kinetic_energy()):
    bad.append("halo run")
bad = sorted(set(sum(comm.allgather(bad), [])))
if comm.rank == 0:
    print("DIFFERENT: " + ", ".join(bad) if bad else "bitwise")
sys.exit(1 if bad else 0)
"""


@pytest.mark.parametrize("nranks", [2, 3])
def test_halo_layout_and_local_tetrahedra(mpi, tmp_path, nranks):
    """The halo form's pieces under mpiexec (MPIComm.alltoallv): the halo exchange, every
    rank's local tetrahedra from its owned particles and ghosts only (the serial rows with an
    owned vertex, in the serial order), the migration of the owned rows after a drift, and 4
    steps of the halo-form run (parallel/halo_run.py, with the edge_limited viscosity) against
    the serial run (one process's scheme in a serial section): the state, the last
    diagnostics row (the flip count included) and the state gathered to rank 0, bitwise."""
    script = tmp_path / "halo.py"
    script.write_text(HALO)
    r = mpi(nranks, [], python_args=(str(script),))
    assert r.returncode == 0 and "bitwise" in r.stdout, (r.stdout + r.stderr)[-2000:]


REPAIR = """
import sys
import numpy as np
from dtfehydro.geometry.tessellation import periodic_delaunay as serial
from dtfehydro.parallel import world
from dtfehydro.parallel.tessellate import STATS, periodic_delaunay, reset
rng = np.random.default_rng(9)
box = np.array([1.0, 0.8, 1.2])
n = 4000
pos = rng.random((n, 3)) * box
vel = rng.standard_normal((n, 3)) * 0.0012
ids = rng.permutation(n) * 3 + 7
reset()
a = b = None
bad = []
for k, f in enumerate([0.0, 1, 1, 1, 1, 50, 1, 1]):     # step 5: a jump the repair gives up on
    pos = np.mod(pos + f * vel, box)
    a = periodic_delaunay(pos, box, ids=ids, previous=a, rebuild_every=4)
    b = serial(pos, box, ids=ids, threads=1, previous=b, rebuild_every=4)
    if not (np.array_equal(a.tets, b.tets) and np.array_equal(a.shifts, b.shifts)
            and (a.margin, a.n_images, a.retries, a.repaired, a.age, a.flips)
            == (b.margin, b.n_images, b.retries, b.repaired, b.age, b.flips)):
        bad.append(k)
if world().rank == 0:
    print(f"repairs {STATS.repairs} fallbacks {STATS.repair_fallbacks}")
    print(f"DIFFERENT at steps {bad}" if bad else "bitwise")
sys.exit(1 if bad else 0)
"""


@pytest.mark.parametrize("nranks", [2, 3])
def test_repaired_tessellations_are_the_serial_ones(mpi, tmp_path, nranks):
    """Every rank repairs the last tessellation (parallel/tessellate.py): a sequence of moving
    points, with the rebuild on age and a repair that gives up, is the serial sequence step by
    step (tetrahedra, shifts, margin, counts, repaired or not, age, flips)."""
    script = tmp_path / "repair.py"
    script.write_text(REPAIR)
    r = mpi(nranks, [], python_args=(str(script),))
    assert r.returncode == 0 and "bitwise" in r.stdout, (r.stdout + r.stderr)[-2000:]
    assert "repairs 5 fallbacks 1" in r.stdout, r.stdout


def test_repair_path_is_checked_in_a_run(mpi, tmp_path):
    """A run on 3 ranks with a rebuild every 3 steps and DTFEHYDRO_REPAIR_CHECK=1 (every
    repair compared with the distributed rebuild, an error where they differ) is bitwise the
    serial run; DTFEHYDRO_MPI_REPAIR=0 (every step rebuilt on the domains) too."""
    extra = ["tessellation.rebuild_every=3"]
    ref_out = tmp_path / "serial"
    assert main(run_args("sod-dtfe", ref_out, extra=extra)) == 0
    ref = read_run(ref_out)
    for env, p in (({"DTFEHYDRO_REPAIR_CHECK": "1"}, 3), ({"DTFEHYDRO_MPI_REPAIR": "0"}, 2)):
        out = tmp_path / f"p{p}"
        r = mpi(p, run_args("sod-dtfe", out, extra=extra), env_extra=env)
        assert r.returncode == 0, r.stderr[-2000:]
        assert_bitwise(ref, read_run(out), f"sod-dtfe on {p} ranks, {env}")


@pytest.mark.parametrize("nranks", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_glass_on_ranks_is_the_serial_glass(mpi, tmp_path, monkeypatch, nranks):
    """The glass relaxed on P ranks from an empty cache (every rank relaxes, rank 0 alone
    writes the cache: two writers of one file raced before 2026-12-22) is the serial glass."""
    a, b = tmp_path / "g1.h5", tmp_path / "g2.h5"
    r = mpi(nranks, ["glass", "--n", "2000", "--box", "1.0", "--steps", "8", "--out", b],
            env_extra={"DTFEHYDRO_CACHE": str(tmp_path / "cache_mpi")})
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("wrote") == 1          # rank 0 alone writes and prints
    assert len(list((tmp_path / "cache_mpi").glob("glass_*.npz"))) == 1
    monkeypatch.setenv("DTFEHYDRO_CACHE", str(tmp_path / "cache_serial"))
    assert main(["glass", "--n", "2000", "--box", "1.0", "--steps", "8", "--out", str(a)]) == 0
    sa, sb = read_snapshot(a), read_snapshot(b)
    for k in ("pos", "vel", "mass", "ids"):
        assert np.array_equal(sa[k], sb[k]), k


@pytest.mark.parametrize("nranks", [2, 4])
def test_bench_runs_on_ranks(mpi, nranks):
    """``dtfehydro bench`` under mpiexec, also past 3 ranks (where runs take the halo form
    by default and the bench keeps the replicated form it times)."""
    r = mpi(nranks, ["bench", "--n", "4096", "--reps", "1", "--no-qhull"])
    assert r.returncode == 0, r.stderr[-2000:]
