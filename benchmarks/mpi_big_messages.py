"""Large messages through the project's MPIComm (docs/parallel.md): a pickled bcast of a
2.3 GiB array (mpi4py.util.pkl5) and an Allgatherv whose last displacement passes 2^31
elements.  Needs ~13 GiB of memory on 3 ranks:

    mpiexec -n 3 python benchmarks/mpi_big_messages.py
"""
import time
import numpy as np
from dtfehydro.parallel.comm import MPIComm
from mpi4py import MPI
c = MPIComm(MPI.COMM_WORLD)
t0 = time.perf_counter()
n = int(2.3 * 2**30) // 8
obj = {"pos": np.arange(n, dtype=np.float64)} if c.rank == 0 else None
got = c.idle_bcast(obj)
ok = got["pos"].shape[0] == n and got["pos"][-1] == n - 1 and got["pos"][12345] == 12345
print(f"rank {c.rank}: bcast of {got['pos'].nbytes / 2**30:.2f} GiB pickled: {'ok' if ok else 'WRONG'} ({time.perf_counter() - t0:.1f} s)", flush=True)
del got, obj
t0 = time.perf_counter()
m = 1_100_000_000
a = np.full(m, c.rank + 1, dtype=np.uint8)
a[-1] = 7
out, rows = c.allgatherv(a)
ok = out.shape[0] == m * c.size and all(out[r * m] == r + 1 and out[r * m + m - 1] == 7 for r in range(c.size))
print(f"rank {c.rank}: allgatherv of {out.shape[0] / 1e9:.2f}e9 elements (last displacement {(c.size - 1) * m:.3g} > 2^31 - 1 = {2**31 - 1}): {'ok' if ok else 'WRONG'} ({time.perf_counter() - t0:.1f} s)", flush=True)
