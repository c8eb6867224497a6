"""dtfehydro: self-consistent DTFE particle hydrodynamics.

Public API: Tessellation (build once from positions, masses, box; density, volumes, gradients,
interpolation, neighbours), dtfe_density, dtfe_interpolate, interpolate_values, sph_density,
read_snapshot.
"""
__version__ = "0.1.0"

from .density import dtfe_density, dtfe_interpolate, interpolate_values  # noqa: E402,F401
from .mesh import Tessellation  # noqa: E402,F401
from .sph import sph_density  # noqa: E402,F401


def read_snapshot(path):
    """Read a snapshot written by dtfehydro (Gadget-HDF5 layout) into a dict of arrays."""
    from .io.snapshot import read_snapshot as _read
    return _read(path)
