"""Radiative cooling and heating of the ISM (docs/thermodynamics.md).

* :mod:`dtfehydro.cooling.models`: the models by name (gi97, ki02, fi; pe_const, pe_bt94,
  pe_fi, ki02), :class:`RadiativeModel` (rates in cgs and the implicit per-particle update),
  the composition (X, mu) and constants;
* :mod:`dtfehydro.cooling.fi`: Fi's per-element cooling tables (shipped in
  ``dtfehydro/cooling/data/fi/``) and their plain NumPy evaluation.

The numba kernels are in :mod:`dtfehydro.kernels.cooling`.
The [thermo] keys are in :mod:`dtfehydro.cooling.keys`, light (the config reads them), so the
names below load on first use.
"""
_MODELS = "dtfehydro.cooling.models"

__all__ = ["ABUNDANCE_SETS", "COOLING", "DEFAULT_HEATING", "HEATING", "HE_PER_H", "K_B", "M_H",
           "MU_DEFAULT", "PARALLEL_MIN", "PARAMETERS", "SEC_PER_MYR", "X_DEFAULT",
           "RadiativeError", "RadiativeModel"]


def __getattr__(name):
    if name in __all__:
        import importlib
        return getattr(importlib.import_module(_MODELS), name)
    raise AttributeError(f"module 'dtfehydro.cooling' has no attribute {name!r}")
