"""The communicator: mpi4py's COMM_WORLD when the process was started by ``mpiexec`` on more
than one rank, else a serial stand-in with the same methods that does nothing (P = 1).

mpi4py is imported only when the launcher's environment says there are several ranks
(PMI_SIZE, OMPI_COMM_WORLD_SIZE), so a plain ``dtfehydro run``
never initialises MPI, with or without mpi4py installed.  Started by mpiexec on several ranks
without mpi4py the run stops with a clear message instead of running P independent copies.

A rank that dies takes the job down (:func:`install_abort_hook`): an uncaught exception on
any rank prints ``dtfehydro: rank R: ...`` and calls ``MPI_Abort``, so the others do not wait
forever in a collective; the checkpoints, written atomically by rank 0, stay valid.
"""
from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager

import numpy as np

# environment variables by which MPI launchers announce the number of ranks
# (MPICH/Hydra and Slurm's PMI: PMI_SIZE; Open MPI: OMPI_COMM_WORLD_SIZE)
_SIZE_VARS = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")


class ParallelError(RuntimeError):
    """MPI was asked for (several ranks) but cannot be used."""


def launched_size() -> int:
    """The number of ranks the launcher started (1 when not started by an MPI launcher)."""
    for v in _SIZE_VARS:
        val = os.environ.get(v)
        if val:
            try:
                return max(1, int(val))
            except ValueError:
                continue
    return 1


class SerialComm:
    """P = 1: every collective is the identity."""

    rank = 0
    size = 1
    is_mpi = False

    def bcast(self, obj, root: int = 0):
        return obj

    def allgather(self, obj) -> list:
        return [obj]

    def allreduce_min(self, x: float) -> float:
        return x

    def allreduce_sum(self, x):
        return x

    def allreduce_array(self, arr: np.ndarray, op: str) -> np.ndarray:
        return np.array(arr, dtype=np.float64)

    def alltoallv(self, blocks: list) -> list:
        return [np.array(blocks[0], dtype=np.float64)]

    def allgatherv(self, arr: np.ndarray) -> tuple[np.ndarray, list[int]]:
        return arr, [arr.shape[0]]

    def gatherv(self, arr: np.ndarray, root: int = 0) -> tuple[np.ndarray, list[int]]:
        return arr, [arr.shape[0]]

    def barrier(self) -> None:
        pass

    def idle_bcast(self, obj, root: int = 0):
        return obj

    def abort(self, code: int = 1) -> None:
        os._exit(code)


class MPIComm:
    """COMM_WORLD through mpi4py (pickled objects for small things, buffers for arrays)."""

    is_mpi = True

    def __init__(self, comm):
        from mpi4py.util import pkl5
        self.comm = comm
        # the objects of bcast (the initial state, a checkpoint) travel by pickle protocol 5
        # with out-of-band buffers: no 2 GiB limit on an MPI-3 library either (on MPI-4,
        # plain pickles pass it too: a 2.3 GiB bcast and an Allgatherv past 2^31 elements
        # measured, docs/parallel.md)
        self._pkl5 = pkl5.Intracomm(comm)
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.bytes_sent = 0          # array payload this rank sent (allgatherv, gatherv), total

    def bcast(self, obj, root: int = 0):
        return self._pkl5.bcast(obj, root=root)

    def allgather(self, obj) -> list:
        return self.comm.allgather(obj)

    def allreduce_min(self, x: float) -> float:
        from mpi4py import MPI
        return self.comm.allreduce(x, op=MPI.MIN)

    def allreduce_sum(self, x):
        from mpi4py import MPI
        return self.comm.allreduce(x, op=MPI.SUM)

    def allreduce_array(self, arr: np.ndarray, op: str) -> np.ndarray:
        """The elementwise ``op`` ("sum" or "max") of every rank's float64 ``arr`` (same
        shape), on every rank (the reproducible sums' reductions, core/reprosum.py: their
        maxima and their exact level sums do not depend on the reduction's order)."""
        from mpi4py import MPI
        a = np.ascontiguousarray(arr, dtype=np.float64)
        out = np.empty_like(a)
        self.comm.Allreduce([a, MPI.DOUBLE], [out, MPI.DOUBLE],
                            op={"sum": MPI.SUM, "max": MPI.MAX}[op])
        return out

    def alltoallv(self, blocks: list) -> list:
        """Point-to-point rows: ``blocks[q]`` (rows, k) float64 goes to rank q; returns the
        blocks every rank sent to this one, in rank order (each (rows, k); the halo
        exchanges of parallel/halo.py).  One Alltoall of the counts, one Alltoallv."""
        from mpi4py import MPI
        k = int(blocks[0].shape[1]) if blocks[0].ndim > 1 else 1
        send = np.ascontiguousarray(np.concatenate([np.asarray(b, dtype=np.float64).reshape(-1, k)
                                                    for b in blocks]))
        scounts = [int(np.asarray(b).shape[0]) * k for b in blocks]
        rcounts = self.comm.alltoall(scounts)
        sdispl = np.concatenate([[0], np.cumsum(scounts)[:-1]]).astype(np.int64).tolist()
        rdispl = np.concatenate([[0], np.cumsum(rcounts)[:-1]]).astype(np.int64).tolist()
        recv = np.empty(int(sum(rcounts)), dtype=np.float64)
        self.comm.Alltoallv([send, (scounts, sdispl), MPI.DOUBLE],
                            [recv, (rcounts, rdispl), MPI.DOUBLE])
        self.bytes_sent += 8 * (sum(scounts) - scounts[self.rank])
        return [recv[rdispl[q]:rdispl[q] + rcounts[q]].reshape(-1, k) for q in range(self.size)]

    def allgatherv(self, arr: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """Concatenate every rank's ``arr`` (same dtype and trailing shape) in rank order;
        returns the result and the row count of every rank."""
        from mpi4py import MPI
        arr = np.ascontiguousarray(arr)
        rows = self.comm.allgather(int(arr.shape[0]))
        per_row = int(np.prod(arr.shape[1:], dtype=np.int64)) if arr.ndim > 1 else 1
        out = np.empty((sum(rows),) + arr.shape[1:], dtype=arr.dtype)
        counts = [r * per_row for r in rows]
        displ = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64).tolist()
        mtype = MPI._typedict[arr.dtype.char]
        self.comm.Allgatherv([arr, mtype], [out, (counts, displ), mtype])
        self.bytes_sent += arr.nbytes * (self.size - 1)
        return out, rows

    def gatherv(self, arr: np.ndarray, root: int = 0):
        """Every rank's 1-D ``arr`` concatenated in rank order on ``root`` (result and row
        counts); (None, None) on the other ranks."""
        from mpi4py import MPI
        arr = np.ascontiguousarray(arr)
        if arr.ndim != 1:
            raise ValueError("gatherv: 1-D arrays only")
        rows = self.comm.gather(int(arr.shape[0]), root=root)
        mtype = MPI._typedict[arr.dtype.char]
        if self.rank != root:
            self.comm.Gatherv([arr, mtype], None, root=root)
            self.bytes_sent += arr.nbytes
            return None, None
        out = np.empty(sum(rows), dtype=arr.dtype)
        displ = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64).tolist()
        self.comm.Gatherv([arr, mtype], [out, (rows, displ), mtype], root=root)
        return out, rows

    def barrier(self) -> None:
        self.comm.Barrier()

    def idle_bcast(self, obj, root: int = 0):
        """A bcast for which the other ranks may wait long (rank 0 making the initial
        conditions or reading a checkpoint): they wait in a non-blocking barrier, sleeping, so
        they do not spin a core that rank 0 needs."""
        req = self.comm.Ibarrier()
        if self.rank != root:
            while not req.Test():
                time.sleep(0.005)
        else:
            req.Wait()
        return self._pkl5.bcast(obj, root=root)

    def abort(self, code: int = 1) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        self.comm.Abort(code)


_WORLD = None


def world():
    """The run's communicator (cached): MPIComm under mpiexec with several ranks, else
    SerialComm.  ``DTFEHYDRO_MPI=0`` forces the serial one, ``DTFEHYDRO_MPI=1`` asks mpi4py
    even where no known launcher variable is set."""
    global _WORLD
    if _WORLD is not None:
        return _WORLD
    force = os.environ.get("DTFEHYDRO_MPI")
    if force == "0" or (launched_size() <= 1 and force != "1"):
        _WORLD = SerialComm()
        return _WORLD
    try:
        from mpi4py import MPI
    except ImportError:
        raise ParallelError(f"started by an MPI launcher on {launched_size()} ranks, but "
                            "mpi4py is not installed: pip install -e '.[mpi]' (or run "
                            "without mpiexec)") from None
    comm = MPI.COMM_WORLD
    _WORLD = MPIComm(comm) if comm.Get_size() > 1 else SerialComm()
    return _WORLD


def set_world(comm) -> None:
    """Replace the cached communicator (tests: a sub-communicator, or SerialComm)."""
    global _WORLD
    _WORLD = comm


@contextmanager
def serial_section():
    """Work one rank does alone while the others wait (rank 0 making the initial conditions,
    e.g. relaxing a glass): inside, :func:`world` is the serial communicator, so that the
    tessellations of that work do not wait for the other ranks in a collective."""
    global _WORLD
    saved = _WORLD
    _WORLD = SerialComm()
    try:
        yield
    finally:
        _WORLD = saved


def install_abort_hook(comm=None) -> None:
    """Under MPI (P > 1): an uncaught exception on any rank prints one line naming the rank and
    aborts the whole job (MPI_Abort) instead of leaving the other ranks waiting."""
    comm = comm or world()
    if comm.size == 1:
        return
    previous = sys.excepthook

    def hook(etype, value, tb):
        if os.environ.get("DTFEHYDRO_DEBUG") == "1":
            previous(etype, value, tb)
        print(f"dtfehydro: rank {comm.rank} of {comm.size}: {etype.__name__}: {value}; "
              "aborting the job (the last checkpoint is intact)", file=sys.stderr, flush=True)
        comm.abort(1)

    sys.excepthook = hook
