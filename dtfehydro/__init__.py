"""dtfehydro: self-consistent DTFE particle hydrodynamics.

Public functions: dtfe_density, dtfe_interpolate, sph_density, read_snapshot.
"""
__version__ = "0.1.0"

from dtfehydro.geometry.volumes import dtfe_density, dtfe_interpolate  # noqa: E402,F401
from dtfehydro.hydro.sph.scheme import sph_density  # noqa: E402,F401


def read_snapshot(path):
    """Read a snapshot written by dtfehydro (Gadget-HDF5 layout) into a dict of arrays."""
    from dtfehydro.io.snapshot import read_snapshot as _read
    return _read(path)
