"""Running on several MPI ranks (docs/parallel.md).

``comm``: the communicator (mpi4py's COMM_WORLD under mpiexec, a serial no-op otherwise);
``decomposition``: recursive coordinate bisection by measured cost; ``tessellate``: the
periodic Delaunay tessellation with one domain per rank, bitwise the serial one; ``owned``:
each rank's work on its own particles.  The halo form (a rank holds its own particles and
ghosts only; not yet used by the driver): ``halo`` (layout, halo exchange, migration),
``halo_tess`` (a rank's tetrahedra from its particles and ghosts), ``halo_run`` (a DTFE run on
owned rows, the scheme's core options).  This package file imports neither numba nor mpi4py.
"""
from dtfehydro.parallel.comm import (MPIComm, ParallelError, SerialComm,  # noqa: F401
                                     install_abort_hook, set_world, world)
