"""dtfehydro: self-consistent DTFE particle hydrodynamics.

Public API: Tessellation (build once from positions, masses, box; density, volumes, gradients,
interpolation, neighbours), dtfe_density, dtfe_interpolate, interpolate_values, sph_density,
read_snapshot; the Simulation driver.  They are loaded on first use, so that importing a light
module (``dtfehydro.config``) does not load numba or scipy.
"""
__version__ = "0.1.0"

_PUBLIC = {
    "dtfe_density": "dtfehydro.geometry.volumes",
    "dtfe_interpolate": "dtfehydro.mesh",
    "interpolate_values": "dtfehydro.mesh",
    "sph_density": "dtfehydro.hydro.sph.kernel",
    "read_snapshot": "dtfehydro.io.snapshot",
    "Simulation": "dtfehydro.driver.simulation",
    "Tessellation": "dtfehydro.mesh",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        import importlib
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'dtfehydro' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
