"""The tessellation repair on P ranks (parallel/tessellate.py, docs/parallel.md): P = 2 and 3
"ranks" as threads of this process (tests/unit/test_owned.py's thread communicator) tessellate
a moving point set step after step, each repairing its last tessellation, and every step's
tessellation (tetrahedra, shifts, margin, image and retry counts, whether it was repaired, its
age and flip counts) is bitwise the serial run's: repairs between rebuilds, the rebuild on age
(``rebuild_every``), a repair that gives up after a large jump (then every rank rebuilds its
domain), a repair that gives up on one rank only (the ranks agree to rebuild), and the rebuild
path DTFEHYDRO_MPI_REPAIR=0 selects.  The MPI runs are tests/mpi."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from dtfehydro.geometry import tessellation as serial_mod
from dtfehydro.parallel import tessellate as pt
from tests.unit.test_owned import _on_ranks

BOX = np.array([1.0, 0.8, 1.2])
REBUILD_EVERY = 4
# per step: the drift in units of dt (a jump of 0.6 spacings at step 5 makes the repair give up)
DRIFTS = [0.0, 1.0, 1.0, 1.0, 1.0, 40.0, 1.0, 1.0, 1.0]


def _positions(n=3000, seed=3):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * BOX
    s = serial_mod.mean_spacing(n, BOX)
    vel = rng.standard_normal((n, 3)) * 0.015 * s      # a dt moves 1.5% of a spacing
    ids = rng.permutation(n) * 2 + 5                    # ids that are not the indices
    out = []
    for f in DRIFTS:
        pos = np.mod(pos + f * vel, BOX)
        out.append(pos.copy())
    return out, ids


def _record(t):
    return (t.tets.copy(), t.shifts.copy(), t.margin, t.n_images, t.retries, t.repaired, t.age,
            t.flips)


def _serial_sequence(seq, ids):
    prev, out = None, []
    for pos in seq:
        prev = serial_mod.periodic_delaunay(pos, BOX, ids=ids, threads=1, previous=prev,
                                            rebuild_every=REBUILD_EVERY)
        out.append(_record(prev))
    return out


def _ranks_sequence(seq, ids, nranks):
    def work(comm):
        pt.reset()
        prev, out = None, []
        for pos in seq:
            prev = pt.periodic_delaunay(pos, BOX, ids=ids, comm=comm, previous=prev,
                                        rebuild_every=REBUILD_EVERY)
            out.append(_record(prev))
        return out
    return _on_ranks(nranks, work)


def _assert_same(ref, got, what):
    for k, (a, b) in enumerate(zip(ref, got)):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), f"{what}: step {k}"
        assert a[2:] == b[2:], f"{what}: step {k}: {a[2:]} != {b[2:]}"


@pytest.fixture(scope="module")
def sequence():
    seq, ids = _positions()
    ref = _serial_sequence(seq, ids)
    repaired = [r[5] for r in ref]
    # the reference takes every path: a rebuild at the start, repairs, the rebuild on age
    # (step 4), the repair giving up after the jump (step 5), repairs again
    assert repaired == [False, True, True, True, False, False, True, True, True], repaired
    return seq, ids, ref


@pytest.mark.parametrize("nranks", [2, 3])
def test_repair_on_ranks_is_the_serial_sequence(sequence, nranks, monkeypatch):
    monkeypatch.setattr(pt, "MPI_REPAIR", "auto")
    seq, ids, ref = sequence
    calls = []
    real = serial_mod.repair_tessellation

    def counted(*a, **k):
        calls.append(threading.current_thread().name)
        return real(*a, **k)
    monkeypatch.setattr(serial_mod, "repair_tessellation", counted)
    for r, got in enumerate(_ranks_sequence(seq, ids, nranks)):
        _assert_same(ref, got, f"rank {r} of {nranks}")
    # every rank tried the repair at steps 1-3 and 5-8 (not on age at step 4)
    assert len(calls) == 7 * nranks


def test_repair_giving_up_on_one_rank_rebuilds_on_all(sequence, monkeypatch):
    """A repair that fails on one rank only (forced here: the replicated repair fails on all
    or none) makes every rank rebuild; the sequence stays the serial one, but for the step that
    was rebuilt instead of repaired (its tetrahedra, shifts and margin are the same)."""
    monkeypatch.setattr(pt, "MPI_REPAIR", "auto")
    seq, ids, ref = sequence
    real = serial_mod.repair_tessellation
    done = {}
    names = {}

    def flaky(previous, pos, *a, **k):
        me = threading.current_thread().name
        names.setdefault(me, len(names))
        step = done[me] = done.get(me, 0) + 1
        if step == 2 and names[me] == 1:       # the second repair of one rank only
            return None
        return real(previous, pos, *a, **k)
    monkeypatch.setattr(serial_mod, "repair_tessellation", flaky)
    got = _ranks_sequence(seq, ids, 2)
    assert len(names) == 2
    for r, g in enumerate(got):
        assert not g[2][5] and g[2][6] == 0, f"rank {r}: step 2 not rebuilt"
        for k, (a, b) in enumerate(zip(ref, g)):
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), f"step {k}"
            assert a[2] == b[2], f"rank {r}, step {k}: margin"


def test_rebuild_path_is_the_serial_tessellation(sequence, monkeypatch):
    """DTFEHYDRO_MPI_REPAIR=0: every step rebuilds the domains; the tessellations are the
    serial run's (repaired or not there)."""
    monkeypatch.setattr(pt, "MPI_REPAIR", "0")
    seq, ids, ref = sequence
    for r, got in enumerate(_ranks_sequence(seq, ids, 2)):
        for k, (a, b) in enumerate(zip(ref, got)):
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), f"step {k}"
            assert a[2] == b[2] and not b[5], f"rank {r}, step {k}"


def test_repair_on_rule(monkeypatch):
    monkeypatch.setattr(pt, "MPI_REPAIR", "auto")
    assert pt.repair_on(2) and pt.repair_on(pt.REPAIR_MAX_RANKS)
    assert not pt.repair_on(pt.REPAIR_MAX_RANKS + 1)
    monkeypatch.setattr(pt, "MPI_REPAIR", "1")
    assert pt.repair_on(64)
    monkeypatch.setattr(pt, "MPI_REPAIR", "0")
    assert not pt.repair_on(2)
